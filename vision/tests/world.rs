//! The synthetic camera following a simulated world over real iceoryx2: a simulator thread
//! publishes the true trocar, the pipeline must recover it (and follow when it moves), and a
//! missing simulator is a clear error naming the service.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nalgebra::{Point3, UnitQuaternion, Vector3};
use trocar_shared::clock::monotonic_ns;
use trocar_shared::config::Iceoryx2Config;
use trocar_shared::{EstimateStatus, Transport, TrocarEstimate};
use trocar_vision::board::{Board, BoardSpec};
use trocar_vision::config::VisionConfig;
use trocar_vision::dataset::default_trocar_in_board;
use trocar_vision::intrinsics::Intrinsics;
use trocar_vision::source::{self, FrameSource};

fn prefix(test: &str) -> String {
    format!("trocar-vision-test-{}-{test}", std::process::id())
}

/// A vision config whose camera looks at the face-up board around `p0` from 0.45 m, tilted
/// 15° so the pose is well conditioned.
fn world_config(dir: &Path, iox_prefix: &str, wait_s: f64, p0: &Point3<f64>) -> VisionConfig {
    let intr = Intrinsics {
        dist: [-0.05, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ..Intrinsics::pinhole(800, 600, 800.0)
    };
    std::fs::write(dir.join("cam.yaml"), intr.to_ros_yaml("cam")).unwrap();
    let spec = BoardSpec::default_grid();
    let board = Board::new(&spec).unwrap();
    let o = default_trocar_in_board(&board);
    let r_base_board = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let centre_base = p0 + r_base_board * (board.centre_m() - o);
    let r_base_cam = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), (180.0f64 + 15.0).to_radians());
    let cam = centre_base - r_base_cam * Vector3::new(0.0, 0.0, 0.45);
    let q = r_base_cam.coords;
    let text = format!(
        "intrinsics = \"cam.yaml\"\n[source]\nkind = \"synthetic\"\nrealtime = false\nsupersample = 2\n\
         [source.world]\niox_prefix = \"{iox_prefix}\"\nwait_s = {wait_s:?}\n[board]\n{}\n\
         [camera_pose]\ntranslation_m = [{:?}, {:?}, {:?}]\nrotation_xyzw = [{:?}, {:?}, {:?}, {:?}]\n\
         [overlay]\nwindow = \"off\"\n",
        spec.to_toml(),
        cam.x,
        cam.y,
        cam.z,
        q[0],
        q[1],
        q[2],
        q[3]
    );
    let path = dir.join("vision.toml");
    std::fs::write(&path, text).unwrap();
    VisionConfig::load(&path).unwrap()
}

/// The simulator: publishes the current true trocar at ~1 kHz until dropped.
struct Simulator {
    target: Arc<Mutex<[f64; 3]>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Simulator {
    fn start(iox_prefix: &str, p: Point3<f64>) -> Self {
        let target = Arc::new(Mutex::new(p.coords.into()));
        let stop = Arc::new(AtomicBool::new(false));
        let (t, s, prefix) = (target.clone(), stop.clone(), iox_prefix.to_string());
        let thread = std::thread::spawn(move || {
            let cfg = trocar_shared::Config {
                iceoryx2: Iceoryx2Config { service_prefix: prefix },
                ..trocar_shared::Config::default()
            };
            // Transport is not Send: the simulator's own, in its thread.
            let transport = Transport::new(&cfg).unwrap();
            let mut publisher = transport.publisher::<TrocarEstimate>().unwrap();
            while !s.load(Ordering::Relaxed) {
                let msg = TrocarEstimate {
                    capture_ns: monotonic_ns(),
                    position_m: *t.lock().unwrap(),
                    status: EstimateStatus::Tracking.code(),
                    ..TrocarEstimate::default()
                };
                publisher.publish(&msg).unwrap();
                // The simulator's publish rate, not synchronisation.
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        Simulator {
            target,
            stop,
            thread: Some(thread),
        }
    }

    fn move_to(&self, p: Point3<f64>) {
        *self.target.lock().unwrap() = p.coords.into();
    }
}

impl Drop for Simulator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[test]
fn the_pipeline_recovers_the_simulated_trocar_and_follows_a_5_mm_move() {
    let dir = tempfile::tempdir().unwrap();
    let iox = prefix("follow");
    let p0 = Point3::new(0.55, 0.05, 0.10);
    let cfg = world_config(dir.path(), &iox, 5.0, &p0);
    let sim = Simulator::start(&iox, p0);
    let (mut pipe, board, _) = trocar_vision::service::build(&cfg).unwrap();
    let mut src = source::open(&cfg.source, &pipe.intrinsics, &board, &pipe.chain).unwrap();
    let mut seq = 0;
    // Runs frames until the truth is `p` (the move reached the camera), then `n` more; returns
    // the last estimate.
    let mut track = |src: &mut Box<dyn FrameSource>, p: &Point3<f64>, n: usize| {
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut after = 0;
        loop {
            let f = src.next_frame().unwrap().expect("endless source");
            seq += 1;
            let r = pipe.process(&f.image, f.capture_ns, seq);
            let truth = f.truth_trocar_base.expect("world frames carry the true trocar");
            if (truth - p).norm() < 1e-9 {
                after += 1;
                if after >= n {
                    assert_eq!(r.estimate.status, EstimateStatus::Tracking.code(), "{:?}", r.pose.err());
                    return Point3::from(r.estimate.position_m);
                }
            }
            assert!(
                Instant::now() < deadline,
                "the world sample {p} never reached the camera"
            );
        }
    };
    let e0 = track(&mut src, &p0, 10);
    let err0 = (e0 - p0).norm() * 1e3;
    let step = Vector3::new(0.003, -0.004, 0.0); // 5 mm
    let p1 = p0 + step;
    sim.move_to(p1);
    // The 5 mm step is gated out, then the filter re-initialises (5 rejects) and settles.
    let e1 = track(&mut src, &p1, 15);
    let err1 = (e1 - p1).norm() * 1e3;
    let moved = (e1 - e0).norm() * 1e3;
    eprintln!("world: error {err0:.3} mm, after the move {err1:.3} mm, moved {moved:.3} mm");
    assert!(err0 < 0.5, "estimate {e0} vs true {p0}: {err0} mm");
    assert!(err1 < 0.5, "estimate {e1} vs true {p1}: {err1} mm");
    assert!((moved - 5.0).abs() < 0.5, "moved {moved} mm");
}

#[test]
fn no_simulator_is_an_error_naming_the_service() {
    let dir = tempfile::tempdir().unwrap();
    let iox = prefix("absent");
    let cfg = world_config(dir.path(), &iox, 0.2, &Point3::new(0.55, 0.05, 0.10));
    let (pipe, board, _) = trocar_vision::service::build(&cfg).unwrap();
    let t = Instant::now();
    let e = source::open(&cfg.source, &pipe.intrinsics, &board, &pipe.chain)
        .err()
        .expect("no world sample must fail")
        .to_string();
    assert!(t.elapsed() < Duration::from_secs(5), "waited {:?}", t.elapsed());
    assert_eq!(
        e,
        format!("source.world: no sample on iceoryx2 service `{iox}/trocar_estimate` within 0.2 s (is the simulator running?)")
    );
}
