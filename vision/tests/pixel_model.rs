//! How much of the demo camera's trocar error is the renderer's pixel model: the demo's board
//! (5 × 7 markers of 30 mm, trocar 40 mm beyond its far edge) and camera (640 × 480, f = 600 px,
//! 0.5 m, tilted 15°), slid 10 mm along the breathing axis in 0.1 mm steps, noise-free; the
//! trocar's error in the camera frame for the corner pose and the refined pose, and what the
//! refined pose's covariance claims. Exact pixel area (0) against S × S point samples.
//!
//! `cargo test --release -p trocar-vision --test pixel_model -- --ignored --nocapture`
//! (`PIXEL_MODELS=0,2,4` picks the models; docs/vision.md, "Renderer").

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use trocar_vision::board::{Board, BoardSpec};
use trocar_vision::detect::{Detector, DetectorConfig};
use trocar_vision::intrinsics::Intrinsics;
use trocar_vision::pose::{estimate_pose, estimate_refined_pose, PoseConfig};
use trocar_vision::refine::{Refinement, Refiner};
use trocar_vision::render::{Effects, Renderer};

fn rms_mm(errors: &[[f64; 3]], axis: usize) -> f64 {
    (errors.iter().map(|e| e[axis] * e[axis]).sum::<f64>() / errors.len() as f64).sqrt() * 1e3
}

#[test]
#[ignore]
fn trocar_error_of_the_demo_camera_by_pixel_model() {
    let intr = Intrinsics::pinhole(640, 480, 600.0);
    // The demo's board (tests/src/rig.rs) is the default GridBoard.
    let spec = BoardSpec::default_grid();
    let board = Board::new(&spec).unwrap();
    let (w, h) = (5.0 * 0.03 + 4.0 * 0.006, 7.0 * 0.03 + 6.0 * 0.006);
    let trocar = Point3::new(w / 2.0, h + 0.04, 0.0);
    let aim = Vector3::new(w / 2.0, (h / 2.0 + trocar.y) / 2.0, 0.0);
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 15f64.to_radians());
    let rest = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.5), tilt) * Translation3::from(-aim);
    let cfg = PoseConfig::default();
    let models: Vec<usize> = std::env::var("PIXEL_MODELS")
        .map(|s| {
            s.split(',')
                .map(|x| x.trim().parse().expect("PIXEL_MODELS: integers"))
                .collect()
        })
        .unwrap_or_else(|_| vec![0, 2, 4, 8]);
    println!("| pixel model | refined RMS x / y / z, mm | corner RMS x / y / z, mm | claimed σ x / y / z, mm | render p50, ms |");
    println!("|---|---|---|---|---|");
    for s in models {
        let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), s);
        let mut det = Detector::new(board.clone(), DetectorConfig::default()).unwrap();
        let mut refiner = Refiner::new(&board).unwrap();
        let (mut refined, mut corner, mut render_ms) = (vec![], vec![], vec![]);
        let mut claimed = [0.0; 3];
        let n = 100;
        for i in 0..n {
            // Breathing lifts the board along base z = board −z.
            let truth = rest * Translation3::new(0.0, 0.0, -0.010 * i as f64 / n as f64);
            let t0 = std::time::Instant::now();
            let img = renderer.render(&truth, &Effects::default()).unwrap();
            render_ms.push(t0.elapsed().as_secs_f64() * 1e3);
            let d = det.detect(&img, Some(&intr)).unwrap();
            let c = estimate_pose(&d, &board, &intr, &cfg).unwrap();
            let r = estimate_refined_pose(&img, &d, &board, &intr, &cfg, &mut refiner).unwrap();
            assert!(
                matches!(r.refinement, Refinement::Refined { .. }),
                "view {i}: {:?}",
                r.refinement
            );
            let t = truth * trocar;
            let (e, ec) = (r.t_cam_board * trocar - t, c.t_cam_board * trocar - t);
            refined.push([e.x, e.y, e.z]);
            corner.push([ec.x, ec.y, ec.z]);
            let cov = r.point_covariance(&trocar);
            for (k, c) in claimed.iter_mut().enumerate() {
                *c += cov[(k, k)] / n as f64;
            }
        }
        render_ms.sort_by(f64::total_cmp);
        let name = if s == 0 {
            "exact area".to_string()
        } else {
            format!("{s} × {s} samples")
        };
        let three = |v: &[[f64; 3]]| format!("{:.4} / {:.4} / {:.4}", rms_mm(v, 0), rms_mm(v, 1), rms_mm(v, 2));
        println!(
            "| {name} | {} | {} | {:.4} / {:.4} / {:.4} | {:.1} |",
            three(&refined),
            three(&corner),
            claimed[0].sqrt() * 1e3,
            claimed[1].sqrt() * 1e3,
            claimed[2].sqrt() * 1e3,
            render_ms[n / 2]
        );
    }
}
