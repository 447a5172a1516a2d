//! ms per frame for detect + pose (+ edge refinement) + filter + overlay, single thread,
//! ArUco3 on/off × refinement on/off, at 1280 × 720 and 1920 × 1080.
//! `cargo bench -p trocar-vision --bench pipeline`.

use std::time::Instant;

use nalgebra::Isometry3;
use trocar_vision::board::{Board, BoardSpec};
use trocar_vision::dataset::{camera_1080p, camera_720p, default_trocar_in_board, percentile, View};
use trocar_vision::detect::{Detector, DetectorConfig};
use trocar_vision::filter::FilterConfig;
use trocar_vision::overlay::{DrawPath, Hud, Overlay};
use trocar_vision::paths::paper_paths;
use trocar_vision::phantom::Breathing;
use trocar_vision::pose::{estimate_pose, estimate_refined_pose, PoseConfig};
use trocar_vision::refine::Refiner;
use trocar_vision::render::{Effects, Renderer};
use trocar_vision::service::FrameProcessor;
use trocar_vision::trocar::FrameChain;

fn main() {
    opencv::core::set_num_threads(1).unwrap();
    let board = Board::new(&BoardSpec::default_grid()).unwrap();
    let reps: usize = std::env::var("TROCAR_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300);
    println!("| image | ArUco3 | refine | frames | p50 ms | p99 ms | fps at p50 | refined / fell back |");
    println!("|---|---|---|---|---|---|---|---|");
    for (name, intr) in [("1280x720", camera_720p()), ("1920x1080", camera_1080p())] {
        let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), 2);
        let rest = View::new(0.45, 25.0, 30.0).pose(&board);
        let b = Breathing::default();
        // One full breathing period (4 s at 30 fps), so the replayed loop stays continuous.
        let frames: Vec<_> = (0..120)
            .map(|i| {
                renderer
                    .render(
                        &b.pose_at(&rest, i as f64 / 30.0),
                        &Effects {
                            noise_sigma: 2.0,
                            blur_sigma_px: 0.6,
                            seed: i,
                            ..Effects::default()
                        },
                    )
                    .unwrap()
            })
            .collect();
        let paths: Vec<DrawPath> = paper_paths([0.0, 0.1, 0.0])
            .iter()
            .map(|p| DrawPath::from_spec(p).unwrap())
            .collect();
        if name == "1280x720" {
            isolated_pose_times(&board, &intr, &frames);
        }
        for (aruco3, refine) in [(false, false), (false, true), (true, false), (true, true)] {
            let det = Detector::new(
                board.clone(),
                DetectorConfig {
                    aruco3,
                    ..DetectorConfig::default()
                },
            )
            .unwrap();
            let chain = FrameChain::new(Isometry3::identity(), default_trocar_in_board(&board));
            let mut pose = PoseConfig::default();
            pose.refine.enabled = refine;
            let mut pipe = FrameProcessor::new(det, intr.clone(), pose, chain, FilterConfig::default());
            let overlay = Overlay::new(intr.clone(), paths.clone(), 300);
            let mut ms = Vec::with_capacity(reps);
            let mut lost = 0;
            for k in 0..reps {
                let img = &frames[k % frames.len()];
                let t0 = Instant::now();
                let r = pipe.process(img, 1_000_000_000 + k as u64 * 33_333_333, k as u64 + 1);
                let mut out = img.clone();
                overlay
                    .draw(
                        &mut out,
                        pipe.last_pose.as_ref(),
                        &pipe.chain,
                        r.detection.as_ref(),
                        &Hud::default(),
                    )
                    .unwrap();
                ms.push(t0.elapsed().as_secs_f64() * 1e3);
                lost += (r.estimate.status != 1) as usize;
            }
            let p50 = percentile(&ms, 50.0);
            println!(
                "| {name} | {} | {} | {reps} (not tracking: {lost}) | {p50:.2} | {:.2} | {:.0} | {} / {} |",
                if aruco3 { "on" } else { "off" },
                if refine { "on" } else { "off" },
                percentile(&ms, 99.0),
                1e3 / p50,
                pipe.refined,
                pipe.refine_fallbacks
            );
        }
    }
}

/// The pose step alone on the same frames (detection done beforehand, not timed): corner PnP
/// vs corner PnP + edge refinement, so the refinement's cost is not lost in the detector's
/// load-dependent spread.
fn isolated_pose_times(board: &Board, intr: &trocar_vision::Intrinsics, frames: &[opencv::core::Mat]) {
    let mut det = Detector::new(board.clone(), DetectorConfig::default()).unwrap();
    let mut refiner = Refiner::new(board).unwrap();
    let cfg = PoseConfig::default();
    let (mut corner, mut refined) = (Vec::new(), Vec::new());
    for _ in 0..3 {
        for img in frames {
            let d = det.detect(img, Some(intr)).unwrap();
            let t0 = Instant::now();
            let _ = std::hint::black_box(estimate_pose(&d, board, intr, &cfg));
            corner.push(t0.elapsed().as_secs_f64() * 1e3);
            let t0 = Instant::now();
            let _ = std::hint::black_box(estimate_refined_pose(img, &d, board, intr, &cfg, &mut refiner));
            refined.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    println!(
        "pose step alone, 1280x720, {} frames: corner PnP p50 {:.3} ms p99 {:.3} ms; + edge refinement p50 {:.3} ms p99 {:.3} ms\n",
        corner.len(),
        percentile(&corner, 50.0),
        percentile(&corner, 99.0),
        percentile(&refined, 50.0),
        percentile(&refined, 99.0)
    );
}
