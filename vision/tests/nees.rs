//! Is the published trocar covariance honest? Normalised estimation error squared
//! e = Δᵀ Σ⁻¹ Δ (Δ = estimated − true trocar, Σ its 3 × 3 covariance from the pose, camera
//! frame: the base frame's rotation leaves e unchanged) over rendered views. For a consistent
//! covariance e ~ χ²₃: mean 3, 95 % of views ≤ 7.815. Each view is scored twice on the same
//! image: the corner pose (`estimate_pose`) and the published, edge-refined pose
//! (`estimate_refined_pose`, the service's default) with its own covariance.
//!
//! The sweep (ignored; the test profile is optimised):
//! `cargo test -p trocar-vision --test nees -- --ignored --nocapture`.

use nalgebra::{Matrix3, Point3};
use trocar_vision::board::{Board, BoardSpec};
use trocar_vision::dataset::{camera_720p, default_trocar_in_board, sweep_views, View};
use trocar_vision::detect::{Detector, DetectorConfig};
use trocar_vision::pose::{estimate_pose, estimate_refined_pose, BoardPose, PoseConfig};
use trocar_vision::refine::{Refinement, Refiner};
use trocar_vision::render::Renderer;
use trocar_vision::robustness::base_effects;

/// χ²₃ 95 % quantile.
const CHI2_3_95: f64 = 7.815;

struct ViewNees {
    nees: f64,
    error_mm: f64,
    std_mm: f64,
    reproj_px: f64,
}

fn view_nees(p: &BoardPose, truth: &nalgebra::Isometry3<f64>, trocar: &Point3<f64>) -> ViewNees {
    let delta = (p.t_cam_board * trocar) - (truth * trocar);
    let cov: Matrix3<f64> = p.point_covariance(trocar);
    ViewNees {
        nees: (delta.transpose() * cov.try_inverse().unwrap() * delta)[(0, 0)],
        error_mm: delta.norm() * 1e3,
        std_mm: cov.trace().sqrt() * 1e3,
        reproj_px: p.reprojection_rms_px,
    }
}

/// NEES of the trocar per view for the corner pose and the refined pose (views where either
/// found no pose, or the refinement fell back, are skipped and counted).
fn nees_over(views: &[View], cfg: &PoseConfig) -> (Vec<ViewNees>, Vec<ViewNees>, usize) {
    let intr = camera_720p();
    let board = Board::new(&BoardSpec::default_grid()).unwrap();
    let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), 4);
    let trocar: Point3<f64> = default_trocar_in_board(&board);
    let mut det = Detector::new(board.clone(), DetectorConfig::default()).unwrap();
    let mut refiner = Refiner::new(&board).unwrap();
    let (mut corner, mut refined, mut missed) = (Vec::new(), Vec::new(), 0);
    for (i, v) in views.iter().enumerate() {
        let truth = v.pose(&board);
        let img = renderer.render(&truth, &base_effects(i as u64)).unwrap();
        let d = det.detect(&img, Some(&intr)).unwrap();
        let (Ok(c), Ok(r)) = (
            estimate_pose(&d, &board, &intr, cfg),
            estimate_refined_pose(&img, &d, &board, &intr, cfg, &mut refiner),
        ) else {
            missed += 1;
            continue;
        };
        if !matches!(r.refinement, Refinement::Refined { .. }) {
            missed += 1;
            continue;
        }
        corner.push(view_nees(&c, &truth, &trocar));
        refined.push(view_nees(&r, &truth, &trocar));
    }
    (corner, refined, missed)
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    s / n.max(1) as f64
}

/// The published covariance is χ²-consistent: over N = 20 views (0.3 and 0.5 m, tilts to
/// 55°) the mean NEES is within 3 ± 3·√(6/N) = [1.36, 4.64] — the mean of N independent χ²₃
/// samples has standard deviation √(6/N), so a consistent covariance leaves this band with
/// probability ≈ 0.3 %. A covariance 10× too small would give a mean near 30, 10× too large
/// near 0.3; the uninflated σ̂²(JᵀJ)⁻¹ (κ = 1) gave ≈ 9. Both the corner pose's covariance
/// and the published (edge-refined) one must pass.
#[test]
fn trocar_covariance_is_chi2_consistent_over_rendered_views() {
    let views = sweep_views(&[0.3, 0.5], &[0.0, 20.0, 40.0, 55.0], &[30.0, 150.0, 270.0]);
    let (corner, refined, missed) = nees_over(&views, &PoseConfig::default());
    assert_eq!(missed, 0);
    for (name, v) in [("corner", corner), ("refined", refined)] {
        let n = v.len() as f64;
        let m = mean(v.iter().map(|x| x.nees));
        let half_width = 3.0 * (6.0 / n).sqrt();
        eprintln!("{name}: {n} views: mean NEES {m:.2}, band 3 ± {half_width:.2}");
        assert!(
            (m - 3.0).abs() <= half_width,
            "{name} pose: mean NEES {m:.2} outside 3 ± {half_width:.2} over {n} views"
        );
    }
}

#[test]
#[ignore = "the NEES sweep over 231 views: run with --ignored --nocapture"]
fn nees_sweep_table() {
    let tilts = [0.0, 15.0, 30.0, 45.0, 58.0];
    let axes = [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0];
    let mut all: [Vec<ViewNees>; 2] = Default::default();
    let mut rows: [Vec<String>; 2] = Default::default();
    for d in [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8] {
        let (corner, refined, missed) = nees_over(&sweep_views(&[d], &tilts, &axes), &PoseConfig::default());
        assert_eq!(missed, 0, "every clean view is posed and refined at {d} m");
        for (k, v) in [corner, refined].into_iter().enumerate() {
            rows[k].push(format!(
                "| {d:.1} | {} | {:.2} | {:.0} % | {:.3} | {:.3} | {:.3} |",
                v.len(),
                mean(v.iter().map(|x| x.nees)),
                100.0 * v.iter().filter(|x| x.nees <= CHI2_3_95).count() as f64 / v.len() as f64,
                mean(v.iter().map(|x| x.error_mm.powi(2))).sqrt(),
                mean(v.iter().map(|x| x.std_mm.powi(2))).sqrt(),
                mean(v.iter().map(|x| x.reproj_px)),
            ));
            all[k].extend(v);
        }
    }
    for (k, name) in ["corner pose (estimate_pose)", "refined pose (published)"]
        .iter()
        .enumerate()
    {
        println!("\n{name}\n");
        println!(
            "| distance m | views | mean NEES | ≤ χ²₃ 95 % | trocar error mm RMS | predicted σ mm RMS | reproj px mean |"
        );
        println!("|---|---|---|---|---|---|---|");
        for r in &rows[k] {
            println!("{r}");
        }
        println!(
            "\nall {} views: mean NEES {:.2}, {:.0} % ≤ {CHI2_3_95}",
            all[k].len(),
            mean(all[k].iter().map(|x| x.nees)),
            100.0 * all[k].iter().filter(|x| x.nees <= CHI2_3_95).count() as f64 / all[k].len() as f64
        );
    }
}
