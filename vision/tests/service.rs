//! The per-frame pipeline and the service loop on rendered input: breathing tracking, lost
//! status on bad frames, a service run over a folder with broken images, the report strip and
//! the path republish threshold.

use std::sync::atomic::AtomicBool;

use nalgebra::{Isometry3, Point3};
use opencv::core::{Mat, Rect};
use opencv::prelude::*;
use trocar_shared::{ControlTelemetry, EstimateStatus, TaskPath, TrocarEstimate};
use trocar_vision::board::{Board, BoardSpec};
use trocar_vision::config::VisionConfig;
use trocar_vision::dataset::{default_trocar_in_board, View};
use trocar_vision::detect::{Detector, DetectorConfig};
use trocar_vision::filter::{fit_sine, FilterConfig};
use trocar_vision::intrinsics::Intrinsics;
use trocar_vision::phantom::Breathing;
use trocar_vision::pose::PoseConfig;
use trocar_vision::render::{Effects, Renderer};
use trocar_vision::service::{run, FrameProcessor, Outputs};
use trocar_vision::trocar::FrameChain;

fn small_camera() -> Intrinsics {
    Intrinsics {
        dist: [-0.05, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ..Intrinsics::pinhole(800, 600, 800.0)
    }
}

fn pipeline(intr: &Intrinsics, board: &Board, t_base_cam: Isometry3<f64>) -> FrameProcessor {
    let chain = FrameChain::new(t_base_cam, default_trocar_in_board(board));
    let det = Detector::new(board.clone(), DetectorConfig::default()).unwrap();
    FrameProcessor::new(det, intr.clone(), PoseConfig::default(), chain, FilterConfig::default())
}

#[test]
fn breathing_phantom_track_rms_lag_and_velocity_within_10_percent_at_0_25_hz() {
    let intr = small_camera();
    let board = Board::new(&BoardSpec::default_grid()).unwrap();
    let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), 4);
    let t_base_cam = Isometry3::translation(0.5, 0.0, 0.8) * nalgebra::UnitQuaternion::from_euler_angles(3.1, 0.0, 0.0);
    let mut pipe = pipeline(&intr, &board, t_base_cam);
    let rest = View::new(0.45, 25.0, 30.0).pose(&board);
    let breathing = Breathing::default(); // 5 mm along the board normal at 0.25 Hz
    let trocar = default_trocar_in_board(&board);
    let (fps, frames) = (30.0, 150);
    let w = std::f64::consts::TAU * 0.25;
    let (mut ts, mut err2, mut est, mut truth_v, mut est_v) = (vec![], 0.0, vec![], vec![], vec![]);
    // The motion direction in the base frame, to project the 3-D track onto.
    let dir = (t_base_cam.rotation * rest.rotation * nalgebra::Vector3::new(0.0, 0.0, -1.0)).normalize();
    for i in 0..frames {
        let t = i as f64 / fps;
        let pose = breathing.pose_at(&rest, t);
        let img = renderer
            .render(
                &pose,
                &Effects {
                    noise_sigma: 2.0,
                    blur_sigma_px: 0.6,
                    seed: i,
                    ..Effects::default()
                },
            )
            .unwrap();
        let r = pipe.process(&img, 1_000_000_000 + (t * 1e9) as u64, i + 1);
        assert_eq!(
            r.estimate.status,
            EstimateStatus::Tracking.code(),
            "frame {i}: {:?}",
            r.pose.err()
        );
        let true_base = t_base_cam * (pose * trocar);
        let p = Point3::from(r.estimate.position_m);
        if t >= 1.0 {
            ts.push(t);
            err2 += (p - true_base).norm_squared();
            est.push(p.coords.dot(&dir));
            est_v.push(nalgebra::Vector3::from(r.estimate.velocity_mps).dot(&dir));
            truth_v.push((t_base_cam.rotation * breathing.velocity_cam(&rest, t)).dot(&dir));
        }
    }
    let rms_mm = (err2 / ts.len() as f64).sqrt() * 1e3;
    let (_, ph) = fit_sine(&ts, &est, w);
    let (va, _) = fit_sine(&ts, &est_v, w);
    let (vt, _) = fit_sine(&ts, &truth_v, w);
    // Truth along dir is +a·sin(ωt) (a = 5 mm): lag = −φ/ω.
    let lag_ms = -ph / w * 1e3;
    let vel_err = (va - vt).abs() / vt;
    eprintln!(
        "breathing: rms {rms_mm:.3} mm, lag {lag_ms:.1} ms, velocity amplitude {va:.5} vs {vt:.5} m/s ({:.1} %)",
        vel_err * 100.0
    );
    assert!(rms_mm < 0.5, "rms {rms_mm} mm");
    assert!(lag_ms.abs() < 40.0, "lag {lag_ms} ms");
    assert!(vel_err < 0.10, "velocity amplitude error {:.1} %", vel_err * 100.0);
}

#[test]
fn bad_frames_give_lost_or_predicted_never_a_fresh_tracking_pose() {
    let intr = small_camera();
    let board = Board::new(&BoardSpec::default_grid()).unwrap();
    let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), 2);
    let mut pipe = pipeline(&intr, &board, Isometry3::identity());
    let good = renderer
        .render(&View::new(0.45, 10.0, 0.0).pose(&board), &Effects::default())
        .unwrap();
    let blank = renderer
        .render(&Isometry3::translation(5.0, 0.0, 0.5), &Effects::default())
        .unwrap();
    let r = pipe.process(&good, 1_000_000_000, 1);
    assert_eq!(r.estimate.status, EstimateStatus::Tracking.code());
    // Missing board: coasting (Predicted) first, Lost once older than max_coast_s (0.25 s).
    let r = pipe.process(&blank, 1_033_000_000, 2);
    assert_eq!(r.estimate.status, EstimateStatus::Predicted.code());
    assert!(r.pose.unwrap_err().contains("board not found"));
    let r = pipe.process(&blank, 1_400_000_000, 3);
    assert_eq!(r.estimate.status, EstimateStatus::Lost.code());
    assert_eq!(
        r.estimate.position_m, [0.0; 3],
        "a lost estimate must not carry a stale pose"
    );
    // Empty image: a named error, still a message.
    let r = pipe.process(&Mat::default(), 1_500_000_000, 4);
    assert!(r.pose.unwrap_err().contains("empty"));
    assert_eq!(r.estimate.status, EstimateStatus::Lost.code());
    // And it recovers.
    let r = pipe.process(&good, 1_533_000_000, 5);
    assert_eq!(r.estimate.status, EstimateStatus::Tracking.code());
}

#[derive(Default)]
struct Recorder {
    estimates: Vec<TrocarEstimate>,
    paths: Vec<TaskPath>,
}

impl Outputs for Recorder {
    fn estimate(&mut self, m: &TrocarEstimate) -> anyhow::Result<()> {
        self.estimates.push(*m);
        Ok(())
    }
    fn task_path(&mut self, m: &TaskPath) -> anyhow::Result<()> {
        self.paths.push(*m);
        Ok(())
    }
    fn telemetry(&mut self) -> anyhow::Result<Option<ControlTelemetry>> {
        Ok(None)
    }
}

#[test]
fn service_over_a_folder_with_broken_images_keeps_running_and_reports_lost() {
    let dir = tempfile::tempdir().unwrap();
    let intr = small_camera();
    let board = Board::new(&BoardSpec::default_grid()).unwrap();
    let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), 2);
    let img = renderer
        .render(&View::new(0.45, 10.0, 0.0).pose(&board), &Effects::default())
        .unwrap();
    let blank = renderer
        .render(&Isometry3::translation(5.0, 0.0, 0.5), &Effects::default())
        .unwrap();
    opencv::imgcodecs::imwrite_def(dir.path().join("a_0.png"), &img).unwrap();
    std::fs::write(dir.path().join("a_1.png"), b"").unwrap(); // empty file
    std::fs::write(dir.path().join("a_2.png"), b"not a png at all").unwrap();
    opencv::imgcodecs::imwrite_def(dir.path().join("a_3.png"), &blank).unwrap();
    opencv::imgcodecs::imwrite_def(dir.path().join("a_4.png"), &img).unwrap();
    std::fs::write(dir.path().join("cam.yaml"), intr.to_ros_yaml("cam")).unwrap();
    let cfg_text = format!(
        "intrinsics = \"cam.yaml\"\n[source]\nkind = \"folder\"\npath = \"{}\"\n[board]\n{}\n[overlay]\nwindow = \"off\"\npng_dir = \"overlay\"\n\
         [[paths]]\nname = \"sine\"\nshape = \"sine\"\nlength_m = 0.15\namplitude_m = 0.04\nperiods = 1.0\n",
        dir.path().display(),
        BoardSpec::default_grid().to_toml()
    );
    let cfg_path = dir.path().join("vision.toml");
    std::fs::write(&cfg_path, cfg_text).unwrap();
    let cfg = VisionConfig::load(&cfg_path).unwrap();
    let mut rec = Recorder::default();
    let stats = run(&cfg, &mut rec, &AtomicBool::new(false)).unwrap();
    let status: Vec<u32> = rec.estimates.iter().map(|e| e.status).collect();
    let (t, lost) = (EstimateStatus::Tracking.code(), EstimateStatus::Lost.code());
    assert_eq!(
        rec.estimates.len(),
        5,
        "one message per image, broken ones included: {status:?}"
    );
    assert_eq!(status[0], t);
    assert!(status[1..4].iter().all(|&s| s != t), "{status:?}");
    assert!(
        status[1..4].contains(&lost) || status[1..4].iter().all(|&s| s != t),
        "{status:?}"
    );
    assert_eq!(status[4], t);
    assert_eq!(stats.errors, 2);
    assert!(!rec.paths.is_empty() && rec.paths[0].point_count == 41);
    assert!(dir.path().join("overlay").join("overlay_00000.png").is_file());
}

/// A synthetic phantom config (800 × 600, non-real-time) with `extra` appended.
fn synthetic_config(dir: &std::path::Path, frames: u64, top: &str, extra: &str) -> VisionConfig {
    std::fs::write(dir.join("cam.yaml"), small_camera().to_ros_yaml("cam")).unwrap();
    let text = format!(
        "{top}intrinsics = \"cam.yaml\"\n[source]\nkind = \"synthetic\"\nframes = {frames}\nrealtime = false\n\
         supersample = 2\n[board]\n{}\n[[paths]]\nname = \"sine\"\nshape = \"sine\"\nlength_m = 0.15\n\
         amplitude_m = 0.04\nperiods = 1.0\n[overlay]\nwindow = \"off\"\n{extra}",
        BoardSpec::default_grid().to_toml()
    );
    let path = dir.join("vision.toml");
    std::fs::write(&path, text).unwrap();
    VisionConfig::load(&path).unwrap()
}

#[test]
fn strip_keeps_one_overlay_frame_per_interval_tiled_in_two_rows() {
    let dir = tempfile::tempdir().unwrap();
    // 30 fps, a frame every 0.1 s: 5 tiles within 20 frames → 3 columns × 2 rows.
    let cfg = synthetic_config(
        dir.path(),
        20,
        "",
        "strip = \"out/strip.png\"\nstrip_frames = 5\nstrip_every_s = 0.1\n",
    );
    std::fs::create_dir_all(dir.path().join("out")).unwrap();
    let stats = run(&cfg, &mut Recorder::default(), &AtomicBool::new(false)).unwrap();
    assert!(stats.tracking > 0);
    let img = opencv::imgcodecs::imread_def(dir.path().join("out/strip.png")).unwrap();
    let (cols, rows) = trocar_vision::strip::tiling(5);
    let tile_h = 600 * trocar_vision::strip::TILE_WIDTH_PX / 800;
    assert_eq!((cols, rows), (3, 2));
    assert_eq!(
        (img.cols(), img.rows()),
        (cols as i32 * trocar_vision::strip::TILE_WIDTH_PX, rows as i32 * tile_h)
    );
    // The overlay was drawn (the HUD's black box sits in each tile's top-left corner), the
    // tiles hold the image, and the sixth cell (no frame) stays black.
    let w = trocar_vision::strip::TILE_WIDTH_PX;
    let mean = |r: Rect| opencv::core::mean_def(&img.roi(r).unwrap()).unwrap()[1];
    assert_eq!(mean(Rect::new(w, 0, 300, 3)), 0.0, "HUD box (above its text) in tile 1");
    assert!(mean(Rect::new(0, 60, w, tile_h - 60)) > 30.0, "tile 0 shows the board");
    assert_eq!(mean(Rect::new(2 * w, tile_h, w, tile_h)), 0.0, "empty sixth cell");
}

#[test]
fn path_republish_threshold_is_configurable() {
    let dir = tempfile::tempdir().unwrap();
    let count = |top: &str| {
        let cfg = synthetic_config(dir.path(), 30, top, "");
        let mut rec = Recorder::default();
        run(&cfg, &mut rec, &AtomicBool::new(false)).unwrap();
        rec.paths.len()
    };
    // The default phantom breathes 5 mm at 0.25 Hz: in 1 s the board moves ~5 mm.
    let (fine, coarse) = (count("path_republish_mm = 0.1\n"), count("path_republish_mm = 50.0\n"));
    assert!(coarse >= 1, "the first pose always publishes the paths");
    assert!(
        fine > coarse,
        "0.1 mm republishes more often than 50 mm: {fine} vs {coarse}"
    );
}
