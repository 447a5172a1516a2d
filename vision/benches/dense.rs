//! Side by side on the same rendered images, one run: OpenCV 4.6's own pipeline
//! (detectMarkers + SUBPIX + refineDetectedMarkers + estimatePoseBoard), our corner PnP
//! (per-marker cornerSubPix + IPPE + LM), and our PnP + dense edge refinement; board-centre error
//! per board and distance, and the NEES of the refined covariance.
//! `cargo bench -p trocar-vision --bench dense` (numbers go to docs/vision.md).

use nalgebra::{Matrix3, Point3};
use trocar_vision::board::{Board, BoardSpec};
use trocar_vision::dataset::{camera_720p, default_trocar_in_board, percentile, View};
use trocar_vision::detect::{Detector, DetectorConfig};
use trocar_vision::pose::{estimate_pose, PoseConfig};
use trocar_vision::refine::{refine_pose, BoardEdges, RefineConfig};
use trocar_vision::render::{Effects, Renderer};
use trocar_vision::sweep::OpencvPipeline;

fn grid(dict: &str, mx: u32, my: u32, l: f64, s: f64) -> BoardSpec {
    BoardSpec::Grid {
        dictionary: dict.into(),
        markers_x: mx,
        markers_y: my,
        marker_length_m: l,
        separation_m: s,
        first_id: 0,
        margin_m: 0.01,
    }
}

fn nees(e: &nalgebra::Vector3<f64>, cov: &Matrix3<f64>) -> f64 {
    cov.try_inverse().map_or(f64::NAN, |i| (e.transpose() * i * e)[0])
}

fn main() {
    let intr = camera_720p();
    let boards = [
        ("5x7 DICT_5X5_100 30 mm (default)", BoardSpec::default_grid()),
        ("4x3 DICT_4X4_50 40 mm", grid("DICT_4X4_50", 4, 3, 0.04, 0.008)),
        ("3x5 DICT_6X6_250 25 mm", grid("DICT_6X6_250", 3, 5, 0.025, 0.005)),
    ];
    let distances: Vec<f64> = std::env::var("TROCAR_DENSE_DISTANCES")
        .ok()
        .map(|v| v.split(',').filter_map(|x| x.parse().ok()).collect())
        .unwrap_or_else(|| vec![0.2, 0.3, 0.4, 0.5, 0.6, 0.8]);
    let ocv = OpencvPipeline::new().unwrap();
    let rcfg = RefineConfig::default();
    println!("| board | distance m | views | posed OpenCV / corner / dense | OpenCV mm p50 | corner mm p50 | dense mm p50 | dense p90 | dense / OpenCV |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let (mut nees_c, mut nees_t) = (vec![], vec![]);
    for (name, spec) in &boards {
        let board = Board::new(spec).unwrap();
        let edges = BoardEdges::new(&board).unwrap();
        let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), 4);
        let mut det = Detector::new(board.clone(), DetectorConfig::default()).unwrap();
        let centre = board.centre_m();
        let trocar = default_trocar_in_board(&board);
        for &d in &distances {
            let mut views = vec![View::new(d, 0.0, 0.0)];
            for t in [20.0, 40.0, 55.0] {
                for a in [30.0, 120.0, 210.0, 300.0] {
                    views.push(View::new(d, t, a));
                }
            }
            let (mut eo, mut ec, mut ed) = (vec![], vec![], vec![]);
            for (i, v) in views.iter_mut().enumerate() {
                v.roll_rad = (3.0 + 7.0 * i as f64).to_radians();
                let truth = v.pose(&board);
                let img = renderer
                    .render(
                        &truth,
                        &Effects {
                            noise_sigma: 2.0,
                            blur_sigma_px: 0.6,
                            seed: 1000 + i as u64,
                            ..Effects::default()
                        },
                    )
                    .unwrap();
                let err = |t: &nalgebra::Isometry3<f64>| (t * centre - truth * centre).norm() * 1e3;
                if let Ok(Some(t)) = ocv.pose(&img, &board, &intr) {
                    eo.push(err(&t));
                }
                let Ok(dn) = det.detect(&img, Some(&intr)) else {
                    continue;
                };
                let Ok(p) = estimate_pose(&dn, &board, &intr, &PoseConfig::default()) else {
                    continue;
                };
                ec.push(err(&p.t_cam_board));
                if let Ok(r) = refine_pose(&img, &p, &dn.ids, &edges, &intr, &rcfg) {
                    ed.push(err(&r.pose.t_cam_board));
                    let c_est = r.pose.t_cam_board * centre;
                    nees_c.push(nees(&(c_est - truth * centre), &r.pose.point_covariance(&centre)));
                    let t_est = r.pose.t_cam_board * trocar;
                    nees_t.push(nees(&(t_est - truth * trocar), &r.pose.point_covariance(&trocar)));
                }
            }
            let (o, c, dd) = (percentile(&eo, 50.0), percentile(&ec, 50.0), percentile(&ed, 50.0));
            println!(
                "| {name} | {d:.1} | {} | {} / {} / {} | {o:.3} | {c:.3} | {dd:.3} | {:.3} | {:.2} |",
                views.len(),
                eo.len(),
                ec.len(),
                ed.len(),
                percentile(&ed, 90.0),
                dd / o
            );
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let within = |v: &[f64]| v.iter().filter(|&&x| x <= 7.815).count() as f64 / v.len() as f64;
    println!(
        "\nNEES (3-DoF, refined covariance × κ = {}): board centre mean {:.2} median {:.2}, {:.0} % ≤ χ²₃(95 %) = 7.81; \
         trocar mean {:.2} median {:.2}, {:.0} % ≤ 7.81; n = {} (consistent: mean ≈ 3, median ≈ 2.37, 95 %)",
        rcfg.covariance_scale,
        mean(&nees_c),
        percentile(&nees_c, 50.0),
        100.0 * within(&nees_c),
        mean(&nees_t),
        percentile(&nees_t, 50.0),
        100.0 * within(&nees_t),
        nees_c.len()
    );
    let _ = Point3::<f64>::origin();
}
