//! Accuracy sweep on exact renders: distances 0.2–0.8 m × tilts 0–60°, 1280 × 720.
//! `cargo bench -p trocar-vision --bench accuracy` (numbers go to docs/vision.md).

use trocar_vision::board::{Board, BoardSpec};
use trocar_vision::dataset::{camera_720p, default_trocar_in_board, percentile, sweep_views};
use trocar_vision::detect::{Detector, DetectorConfig};
use trocar_vision::pose::{estimate_pose, pose_error, PoseConfig};
use trocar_vision::render::{Effects, Renderer};

fn main() {
    let intr = camera_720p();
    let board = Board::new(&BoardSpec::default_grid()).unwrap();
    let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), 4);
    let trocar = default_trocar_in_board(&board);
    let aruco3 = std::env::args().any(|a| a == "--aruco3");
    let mut det = Detector::new(
        board.clone(),
        DetectorConfig {
            aruco3,
            ..DetectorConfig::default()
        },
    )
    .unwrap();
    let tilts = [0.0, 15.0, 30.0, 45.0, 60.0];
    let axes = [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0];
    println!("| distance m | views | posed | trocar mm p50 | p90 | max | angle deg p50 | p90 | max | reproj px p50 |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let (mut all_p, mut all_a) = (vec![], vec![]);
    for d in [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8] {
        let views = sweep_views(&[d], &tilts, &axes);
        let (mut pe, mut ae, mut re) = (vec![], vec![], vec![]);
        for (i, v) in views.iter().enumerate() {
            let truth = v.pose(&board);
            let img = renderer
                .render(
                    &truth,
                    &Effects {
                        noise_sigma: 2.0,
                        blur_sigma_px: 0.6,
                        seed: i as u64,
                        ..Effects::default()
                    },
                )
                .unwrap();
            let Ok(dn) = det.detect(&img, Some(&intr)) else {
                continue;
            };
            let Ok(p) = estimate_pose(&dn, &board, &intr, &PoseConfig::default()) else {
                continue;
            };
            pe.push(((truth * trocar) - (p.t_cam_board * trocar)).norm() * 1e3);
            ae.push(pose_error(&truth, &p.t_cam_board).0.to_degrees());
            re.push(p.reprojection_rms_px);
        }
        println!(
            "| {d:.1} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            views.len(),
            pe.len(),
            percentile(&pe, 50.0),
            percentile(&pe, 90.0),
            percentile(&pe, 100.0),
            percentile(&ae, 50.0),
            percentile(&ae, 90.0),
            percentile(&ae, 100.0),
            percentile(&re, 50.0)
        );
        all_p.extend(pe);
        all_a.extend(ae);
    }
    println!(
        "\nall: trocar mm p50 {:.3} p90 {:.3} p99 {:.3}; angle deg p50 {:.3} p90 {:.3} p99 {:.3} (aruco3 = {aruco3})",
        percentile(&all_p, 50.0),
        percentile(&all_p, 90.0),
        percentile(&all_p, 99.0),
        percentile(&all_a, 50.0),
        percentile(&all_a, 90.0),
        percentile(&all_a, 99.0)
    );
}
