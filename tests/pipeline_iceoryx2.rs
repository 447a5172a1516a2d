//! (a) Vision → control over iceoryx2 with rendered boards: three real processes (sim-robot,
//! daemon, vision on the synthetic camera of the breathing board). The daemon's trocar follows
//! the rendered breathing motion and the true RCM error stays within the controllers issue's
//! goals; the latency from capture to torque is measured; the daemon's run replays bit for bit.

use std::time::{Duration, Instant};
use trocar_pipeline::harness::*;
use trocar_recording::client::LiveClient;

#[test]
fn vision_over_iceoryx2_tracks_the_breathing_trocar_and_keeps_the_rcm_within_the_goals() {
    let mut options = options(
        env!("CARGO_TARGET_TMPDIR"),
        "pipeline-iceoryx2",
        TransportChoice::Iceoryx2,
        15.0,
    );
    // The demo's `--live` (free ports here): the daemon's view and vision's.
    options.live = Some("127.0.0.1:0".parse().unwrap());
    let pipeline_programs = programs!();
    let pipeline = Pipeline::start(&options, pipeline_programs.clone()).expect("start the pipeline");
    assert_eq!(pipeline.live_urls.len(), 2, "{:?}", pipeline.live_urls);
    for (url, topic) in pipeline.live_urls.iter().zip(["/tf", "/camera/image"]) {
        let mut client = LiveClient::connect(url, &[topic], Duration::from_millis(200)).unwrap();
        let deadline = Instant::now() + Duration::from_secs(20);
        let first = loop {
            match client.receive().unwrap() {
                Some(m) => break Some(m),
                None if Instant::now() > deadline => break None,
                None => {}
            }
        };
        assert!(
            first.is_some_and(|m| m.topic == topic && !m.payload.is_empty()),
            "nothing on {topic} from {url}"
        );
    }
    let folder = pipeline.finish().expect("run the pipeline");
    let run = Finished::read(&folder).expect("read the run");
    let s = &run.summary;
    assert_eq!(s.final_mode, "teleop", "{}", run.brief());
    assert!(s.teleop_s > 10.0, "{}", run.brief());

    // The daemon's trocar follows the rendered breathing (10 mm Lujan, 4 s).
    let (true_ptp, slope, corr) = run.breathing_followed();
    assert!(true_ptp > 0.008, "the simulated trocar moved only {true_ptp} m");
    assert!(
        (0.9..1.1).contains(&slope),
        "daemon trocar / true trocar height slope {slope}"
    );
    assert!(corr > 0.98, "daemon trocar vs true trocar correlation {corr}");
    assert!(s.trocar_estimate_error_mm.rmse < 1.0, "{}", run.brief());
    // The trocar used is also scored without the nurse's push (from 12 s, inside this run's
    // teleop): a strict subset of the ticks, the push's among those left out.
    let all = s.trocar_prediction.as_ref().expect("the run's replay log");
    let calm = s
        .trocar_prediction_without_push
        .as_ref()
        .expect("ticks with no hand on the arm");
    assert!(
        calm.ticks > all.ticks / 2 && calm.ticks < all.ticks,
        "{} of {}",
        calm.ticks,
        all.ticks
    );
    assert!(
        calm.model_mm.max <= all.model_mm.max,
        "{:?} vs {:?}",
        calm.model_mm,
        all.model_mm
    );

    // The goals, against the true trocar.
    assert!(s.rcm_true_mm.rmse <= report::GOAL_RCM_RMSE_MM, "{}", run.brief());
    assert!(s.rcm_true_mm.max <= report::GOAL_RCM_MAX_MM, "{}", run.brief());
    assert!(s.wall_force_n.rmse <= report::GOAL_FORCE_RMS_N, "{}", run.brief());
    let path = s.path_deviation_mm.as_ref().expect("the daemon received the AR path");
    assert!(path.rmse <= report::GOAL_TIP_RMSE_MM, "{}", run.brief());

    // Latency, measured by the daemon for every estimate it used.
    let n = s.latency_capture_to_torque_us.count;
    // 30 fps over the teleop window; a loaded machine delivers fewer frames (191 under a
    // two-core CPU hog), so the floor is what shows the latency is measured per estimate.
    assert!(n > 100, "only {n} estimates measured");
    let p50 = s.latency_capture_to_torque_us.p50_us;
    let hop = s.latency_capture_to_publish_us.p50_us;
    assert!(
        p50 >= hop && p50 < 100_000.0,
        "capture→torque p50 {p50} µs, capture→publish {hop} µs"
    );
    assert!(run.dir.join("report.md").is_file() && run.dir.join("truth.png").is_file());
    // Every figure the report links is there (daemon/errors.png went missing once the daemon
    // binary stopped plotting).
    let report = std::fs::read_to_string(run.dir.join("report.md")).unwrap();
    let linked: Vec<&str> = report
        .split("](")
        .skip(1)
        .filter_map(|rest| rest.split(')').next())
        .filter(|l| l.ends_with(".png"))
        .collect();
    assert!(linked.contains(&"daemon/errors.png"), "{linked:?}");
    for l in &linked {
        assert!(run.dir.join(l).is_file(), "report.md links {l}, which is missing");
    }
    // Vision's recording beside the daemon's (its content: vision/tests/recording.rs).
    let vision_stats = s.vision.as_ref().expect("vision's run statistics");
    let recorded = vision_stats.recording.expect("vision's recording report");
    // Every frame vision processed is recorded or counted as dropped; the floor is the
    // latency's (a two-core CPU hog leaves vision under 300 frames in this run).
    assert_eq!(
        recorded.frames + recorded.dropped_in_queue,
        vision_stats.frames,
        "{recorded:?}"
    );
    assert!(recorded.images > 0 && recorded.frames > 100, "{recorded:?}");
    // Both recordings as Foxglove reads them, on one time base: every message decodes, each
    // file's transforms are one tree rooted at the scenario's base (the daemon's links; vision's
    // camera and board), and vision's messages lie within the daemon's log span.
    let base = trocar_model::LWR4PLUS_BASE;
    let daemon_log = trocar_recording::check::check_mcap(&folder.daemon_dir.join("log.mcap"), base).unwrap();
    let vision_log = trocar_recording::check::check_mcap(&run.dir.join("vision/vision.mcap"), base).unwrap();
    for (name, r) in [("daemon", &daemon_log), ("vision", &vision_log)] {
        assert_eq!(
            r["errors"],
            serde_json::json!([]),
            "{name}: messages that do not decode"
        );
        assert_eq!(r["tf"]["roots"], serde_json::json!([base]), "{name}: {}", r["tf"]);
        assert_eq!(r["tf"]["unrooted"], serde_json::json!([]), "{name}");
        assert_eq!(r["stamp_mismatch"], 0, "{name}: a stamp that is not its log time");
        for (topic, c) in r["channels"].as_object().unwrap() {
            assert_eq!(c["monotonic"], true, "{name} {topic}: log times go backwards");
        }
    }
    assert!(
        daemon_log["urdf_bytes"].as_u64().unwrap() > 1000,
        "the daemon's recording has no URDF"
    );
    assert_eq!(vision_log["images"]["count"], recorded.images);
    let span = |r: &serde_json::Value| {
        (
            r["log_time_first_ns"].as_u64().unwrap(),
            r["log_time_last_ns"].as_u64().unwrap(),
        )
    };
    let ((d0, d1), (v0, v1)) = (span(&daemon_log), span(&vision_log));
    assert!(
        d0 <= v0 && v1 <= d1 + 1_000_000_000,
        "vision's recording [{v0}, {v1}] is not within the daemon's [{d0}, {d1}] (+1 s): two time bases"
    );

    // Replay: the daemon recorded every input of its tick (robot samples, vision's estimates
    // and AR paths as they arrived, the clock); re-running the tick on them reproduces every
    // commanded torque bit for bit — vision in the loop included.
    let replay = trocar_daemon::replay::replay_run(&folder.daemon_dir).expect("replay the daemon's run");
    assert_eq!(replay.divergence, None, "{replay:?}");
    assert!(
        replay.torques as f64 > 1000.0 * s.teleop_s,
        "only {} torques compared over {} s of teleop",
        replay.torques,
        s.teleop_s
    );
    assert_eq!(
        run.metrics["replay"]["dropped"], 0,
        "the recorder dropped records: {}",
        run.metrics["replay"]
    );
    // The same through the command line a user runs.
    let out = std::process::Command::new(&pipeline_programs.control)
        .arg("replay")
        .arg(&folder.daemon_dir)
        .output()
        .expect("run trocar-control replay");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("reproduced bit for bit"), "{stdout}");
}
