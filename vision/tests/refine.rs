//! Dense edge refinement after PnP (refine.rs) on rendered images with real OpenCV detection:
//! accuracy against the corner pose and OpenCV's own pipeline on the same images, a perturbed
//! start converges, a wrong pose is rejected, partial occlusion never yields a wrong pose, and the
//! published covariance is χ²-consistent on views it was not calibrated on.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use trocar_vision::board::{Board, BoardSpec};
use trocar_vision::dataset::{camera_720p, default_trocar_in_board, percentile, View};
use trocar_vision::detect::{Detector, DetectorConfig};
use trocar_vision::pose::{estimate_pose, BoardPose, PoseConfig};
use trocar_vision::refine::{refine_pose, BoardEdges, RefineConfig, RefineError};
use trocar_vision::render::{Effects, Renderer};
use trocar_vision::sweep::{covered_fraction, instrument, OpencvPipeline};

struct Setup {
    board: Board,
    edges: BoardEdges,
    renderer: Renderer,
    det: Detector,
}

fn setup(spec: &BoardSpec, supersample: usize) -> Setup {
    let board = Board::new(spec).unwrap();
    Setup {
        edges: BoardEdges::new(&board).unwrap(),
        renderer: Renderer::new(camera_720p(), board.texture(None).unwrap(), supersample),
        det: Detector::new(board.clone(), DetectorConfig::default()).unwrap(),
        board,
    }
}

fn noisy(seed: u64) -> Effects {
    Effects {
        noise_sigma: 2.0,
        blur_sigma_px: 0.6,
        seed,
        ..Effects::default()
    }
}

fn corner_pose(s: &mut Setup, img: &opencv::core::Mat) -> Option<(BoardPose, Vec<i32>)> {
    let d = s.det.detect(img, Some(&camera_720p())).ok()?;
    let p = estimate_pose(&d, &s.board, &camera_720p(), &PoseConfig::default()).ok()?;
    Some((p, d.ids))
}

#[test]
fn edges_cover_every_bit_transition_and_skip_the_paper_rim() {
    let s = setup(&BoardSpec::default_grid(), 1);
    let tex = &s.edges.texture;
    let (w, h) = s.board.extent_m();
    for e in &s.edges.segments {
        assert_ne!(e.v_neg, e.v_pos);
        // Inside the printed area (the paper's rim is not an edge we align to).
        let (x, y) = if e.vertical {
            (e.fixed, 0.5 * (e.a + e.b))
        } else {
            (0.5 * (e.a + e.b), e.fixed)
        };
        assert!(x > -1e-9 && x < w + 1e-9 && y > -1e-9 && y < h + 1e-9, "{e:?}");
        let (dx, dy) = if e.vertical { (1e-6, 0.0) } else { (0.0, 1e-6) };
        assert_eq!(tex.value(x - dx, y - dy), e.v_neg, "{e:?}");
        assert_eq!(tex.value(x + dx, y + dy), e.v_pos, "{e:?}");
        assert!(e.marker >= 0, "a grid board's edges all belong to markers: {e:?}");
    }
    // Every marker's outer border is there: 4 sides of 30 mm each, per marker.
    for m in s.board.markers() {
        let len: f64 = s
            .edges
            .segments
            .iter()
            .filter(|e| e.marker == m.id)
            .map(|e| e.b - e.a)
            .sum();
        assert!(len >= 4.0 * 0.03 - 1e-9, "marker {}: {len} m of edges", m.id);
    }
}

/// Precondition: rendered 1280 × 720 (f = 900 px, distortion on), noise σ 2, blur σ 0.6 px,
/// 0.4 m, tilts 0–50°. Goal ≤ 0.1 mm median board-centre error; margin asserted: the refined
/// median ≤ 0.05 mm and ≤ half of both corner pipelines' (ours and OpenCV's own).
#[test]
fn refinement_beats_corner_pnp_and_opencv_at_0_4_m() {
    let intr = camera_720p();
    let ocv = OpencvPipeline::new().unwrap();
    for spec in [
        BoardSpec::default_grid(),
        BoardSpec::Grid {
            dictionary: "DICT_4X4_50".into(),
            markers_x: 4,
            markers_y: 3,
            marker_length_m: 0.04,
            separation_m: 0.008,
            first_id: 0,
            margin_m: 0.01,
        },
    ] {
        let mut s = setup(&spec, 4);
        let c = s.board.centre_m();
        let (mut eo, mut ec, mut ed) = (vec![], vec![], vec![]);
        for (i, (tilt, axis)) in [
            (0.0, 0.0),
            (20.0, 40.0),
            (35.0, 160.0),
            (50.0, 250.0),
            (30.0, 310.0),
            (45.0, 90.0),
        ]
        .into_iter()
        .enumerate()
        {
            let mut v = View::new(0.4, tilt, axis);
            v.roll_rad = (5.0 + 11.0 * i as f64).to_radians();
            let truth = v.pose(&s.board);
            let img = s.renderer.render(&truth, &noisy(77 + i as u64)).unwrap();
            let err = |t: &Isometry3<f64>| (t * c - truth * c).norm() * 1e3;
            let t_ocv = ocv
                .pose(&img, &s.board, &intr)
                .unwrap()
                .expect("OpenCV finds the board");
            eo.push(err(&t_ocv));
            let (p, ids) = corner_pose(&mut s, &img).expect("corner pose");
            ec.push(err(&p.t_cam_board));
            let r = refine_pose(&img, &p, &ids, &s.edges, &intr, &RefineConfig::default()).unwrap();
            assert!(r.samples_used > 500, "{} samples", r.samples_used);
            ed.push(err(&r.pose.t_cam_board));
        }
        let (o, cc, d) = (percentile(&eo, 50.0), percentile(&ec, 50.0), percentile(&ed, 50.0));
        eprintln!("{spec:?}: board-centre error median OpenCV {o:.4} mm, corner {cc:.4} mm, dense {d:.4} mm");
        assert!(d <= 0.05, "dense median {d} mm");
        assert!(d <= 0.5 * o && d <= 0.5 * cc, "dense {d} vs OpenCV {o}, corner {cc}");
    }
}

#[test]
fn a_start_one_pixel_off_converges_and_a_wrong_pose_is_rejected() {
    let intr = camera_720p();
    let mut s = setup(&BoardSpec::default_grid(), 4);
    let truth = View::new(0.45, 25.0, 60.0).pose(&s.board);
    let img = s.renderer.render(&truth, &noisy(5)).unwrap();
    let (p, ids) = corner_pose(&mut s, &img).unwrap();
    let c = s.board.centre_m();
    // A start ≈ 1–2 px off everywhere (PnP is normally within 0.3 px): 0.5 mm sideways, 1 mm
    // in depth, 0.06° turn (0.45 mm at 0.45 m).
    let kick = Isometry3::from_parts(
        Translation3::new(0.0005, -0.0003, 0.001),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.0008, -0.0006, 0.0005)),
    );
    let start = BoardPose {
        t_cam_board: kick * p.t_cam_board,
        ..p.clone()
    };
    // The default refuses a fit that moves the board > 1.5 px from its PnP start…
    match refine_pose(&img, &start, &ids, &s.edges, &intr, &RefineConfig::default()) {
        Err(RefineError::Moved { shift_px, .. }) => assert!(shift_px > 1.5),
        other => panic!("expected Moved, got {other:?}"),
    }
    // …with the limit raised, the same start converges onto the truth.
    let loose = RefineConfig {
        max_shift_px: 3.0,
        ..RefineConfig::default()
    };
    let r = refine_pose(&img, &start, &ids, &s.edges, &intr, &loose).unwrap();
    let e = (r.pose.t_cam_board * c - truth * c).norm() * 1e3;
    assert!(e < 0.05, "converged to {e} mm from a 1–2 px start");
    // A pose one bit cell (30 mm / 7) off along x does not line up with the bits: rejected.
    let wrong = BoardPose {
        t_cam_board: p.t_cam_board * Translation3::new(0.03 / 7.0, 0.0, 0.0),
        ..p
    };
    match refine_pose(&img, &wrong, &ids, &s.edges, &intr, &RefineConfig::default()) {
        Err(RefineError::EdgesDisagree { .. } | RefineError::Moved { .. } | RefineError::Residual { .. }) => {}
        Ok(r) => {
            // It may only be accepted if it pulled itself back onto the true pose.
            let e = (r.pose.t_cam_board * c - truth * c).norm() * 1e3;
            assert!(e < 0.1, "a wrong start accepted {e} mm off");
        }
        Err(e) => panic!("{e}"),
    }
    // Bad image: named error.
    let small = opencv::core::Mat::new_rows_cols_with_default(10, 10, opencv::core::CV_8UC1, 0.into()).unwrap();
    assert_eq!(
        refine_pose(&small, &start, &ids, &s.edges, &intr, &RefineConfig::default()).unwrap_err(),
        RefineError::BadImage
    );
}

/// Precondition: 40 views at 0.3–0.5 m, tilt 0–40°, instruments covering ≥ 30 % of the marker
/// area. Goal: a pose in ≥ 95 % of them, and none reported more than 1 mm off (trocar).
#[test]
fn thirty_percent_occlusion_by_instruments_detects_95_percent_and_never_a_wrong_pose() {
    let intr = camera_720p();
    let mut s = setup(&BoardSpec::default_grid(), 2);
    let trocar = default_trocar_in_board(&s.board);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(30);
    let n = 40;
    let (mut found, mut worst, mut covered) = (0, 0.0f64, 0.0);
    for i in 0..n {
        let mut v = View::new(
            rng.random_range(0.3..0.5),
            rng.random_range(0.0..40.0),
            rng.random_range(0.0..360.0),
        );
        v.roll_rad = rng.random_range(-0.3..0.3);
        let truth = v.pose(&s.board);
        let centre = intr.project(&(truth * s.board.centre_m()).coords).unwrap();
        let size = 900.0 * 0.2 / v.distance_m;
        let mut e = noisy(i);
        while covered_fraction(&s.board, &truth, &intr, &e.occluders) < 0.3 {
            let tip = [
                centre.x + rng.random_range(-0.3..0.3) * size,
                centre.y + rng.random_range(-0.4..0.4) * size,
            ];
            e.occluders.push(instrument(
                tip,
                rng.random_range(0.0..std::f64::consts::TAU),
                rng.random_range(0.06..0.1) * size,
                2.0 * size,
                rng.random_range(20..90),
            ));
        }
        covered += covered_fraction(&s.board, &truth, &intr, &e.occluders);
        let img = s.renderer.render(&truth, &e).unwrap();
        let d = s.det.detect(&img, Some(&intr)).unwrap();
        let p = match estimate_pose(&d, &s.board, &intr, &PoseConfig::default()) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("view {i}: {e} ({} markers detected)", d.ids.len());
                continue;
            }
        };
        let r = match refine_pose(&img, &p, &d.ids, &s.edges, &intr, &RefineConfig::default()) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("view {i}: {e}");
                continue;
            }
        };
        found += 1;
        worst = worst.max((r.pose.t_cam_board * trocar - truth * trocar).norm() * 1e3);
    }
    eprintln!(
        "30 % occlusion: {found}/{n} posed, mean covered {:.0} %, worst trocar error {worst:.3} mm",
        100.0 * covered / n as f64
    );
    assert!(found as f64 >= 0.95 * n as f64, "{found}/{n}");
    assert!(worst < 1.0, "a pose {worst} mm off was reported");
}

/// The refined covariance against the actual errors on views (seeds, poses) other than those of
/// the `dense` bench where κ was chosen: 3-DoF NEES at the trocar. A consistent estimator has
/// mean 3; asserted: mean within [1, 6] and ≥ 80 % below χ²₃(95 %) = 7.81.
#[test]
fn published_covariance_is_chi_square_consistent_on_held_out_views() {
    let intr = camera_720p();
    let mut s = setup(&BoardSpec::default_grid(), 4);
    let trocar = default_trocar_in_board(&s.board);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4242);
    let mut nees = Vec::new();
    for i in 0..30 {
        let mut v = View::new(
            rng.random_range(0.25..0.7),
            rng.random_range(0.0..50.0),
            rng.random_range(0.0..360.0),
        );
        v.roll_rad = rng.random_range(-0.5..0.5);
        let truth = v.pose(&s.board);
        let img = s.renderer.render(&truth, &noisy(9000 + i)).unwrap();
        let Some((p, ids)) = corner_pose(&mut s, &img) else {
            continue;
        };
        let r = refine_pose(&img, &p, &ids, &s.edges, &intr, &RefineConfig::default()).unwrap();
        let e = r.pose.t_cam_board * trocar - truth * trocar;
        let cov: Matrix3<f64> = r.pose.point_covariance(&trocar);
        nees.push((e.transpose() * cov.try_inverse().unwrap() * e)[0]);
    }
    let mean = nees.iter().sum::<f64>() / nees.len() as f64;
    let within = nees.iter().filter(|&&x| x <= 7.815).count() as f64 / nees.len() as f64;
    eprintln!(
        "NEES (trocar, 3-DoF) over {} views: mean {mean:.2}, median {:.2}, {:.0} % ≤ 7.81",
        nees.len(),
        percentile(&nees, 50.0),
        100.0 * within
    );
    assert!(nees.len() >= 28);
    assert!((1.0..=6.0).contains(&mean), "NEES mean {mean}");
    assert!(within >= 0.8, "{within}");
}
