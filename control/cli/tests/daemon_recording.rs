//! The daemon's recording as Foxglove reads it (issue 14): a 10 s teleoperation run of the daemon
//! against the emulated KRC (two processes, FRI over UDP), its `log.mcap` opened with the `mcap`
//! Python reader in the project venv (scripts/observability/check_mcap.py).

mod daemon_common;

use daemon_common::*;

#[test]
fn a_10_s_run_is_a_foxglove_recording_with_the_arm_its_urdf_and_one_clock() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let name = "recording";
    let outcome = run_pair(name, 10.0, "", &[]);
    assert_eq!(outcome.metrics["final_mode"], "teleop", "{}", outcome.daemon_stderr);
    let run = run_dir(name);
    let report = trocar_recording::check::check_mcap(&run.join("log.mcap"), trocar_model::LWR4PLUS_BASE).unwrap();
    eprintln!("{report:#}");

    assert_eq!(report["errors"], serde_json::json!([]), "messages that do not decode");
    let channels = report["channels"].as_object().unwrap();
    // Foxglove's standard schemas where one exists, a JSON schema otherwise.
    for (topic, schema) in [
        ("/tf", "foxglove.FrameTransforms"),
        ("/tip", "foxglove.PoseInFrame"),
        ("/tip_desired", "foxglove.PoseInFrame"),
        ("/trocar", "foxglove.PoseInFrame"),
        ("/rcm", "foxglove.PoseInFrame"),
        ("/scene", "foxglove.SceneUpdate"),
        ("/log", "foxglove.Log"),
    ] {
        let c = &channels.get(topic).unwrap_or_else(|| panic!("no channel {topic}"));
        assert_eq!(c["schema"], schema, "{topic}");
        assert_eq!(c["message_encoding"], "protobuf", "{topic}");
    }
    for topic in ["/joint_states", "/errors", "/robot_description"] {
        let c = &channels.get(topic).unwrap_or_else(|| panic!("no channel {topic}"));
        assert_eq!(c["schema_encoding"], "jsonschema", "{topic}");
    }
    for (topic, c) in channels {
        assert!(c["messages"].as_u64().unwrap() > 0, "{topic}");
        assert_eq!(c["messages"], c["decoded"], "{topic}: every message decodes");
        assert_eq!(c["monotonic"], true, "{topic}: log times go forward");
    }
    // The log rate (every 5th cycle of 1 kHz) for 10 s; transforms and scene at 50 Hz.
    let n = |t: &str| channels[t]["messages"].as_u64().unwrap();
    assert!(n("/joint_states") >= 1500, "{} joint states", n("/joint_states"));
    assert!(
        (400..=600).contains(&n("/tf")),
        "{} transform messages in 10 s",
        n("/tf")
    );
    // One tree rooted at the base, with every link of the arm.
    let tf = &report["tf"];
    assert_eq!(tf["unrooted"], serde_json::json!([]));
    assert_eq!(tf["roots"], serde_json::json!([trocar_model::LWR4PLUS_BASE]));
    let frames: Vec<&str> = tf["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    for link in ["lwr_link_1", "lwr_link_7", "lwr_flange", "tool_tip"] {
        assert!(frames.contains(&link), "{link} missing from {frames:?}");
    }
    // The URDF is in the file twice: as the topic Foxglove's URDF layer reads, and attached.
    assert!(report["urdf_bytes"].as_u64().unwrap() > 1000);
    let attachments: Vec<&str> = report["attachments"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["name"].as_str().unwrap())
        .collect();
    assert_eq!(attachments, ["config.toml", "scenario.toml", "robot.urdf"]);
    assert_eq!(report["metadata"]["trocar"]["controller"], "ihrcc");
    // One clock: every message's own timestamp is its log time, and they span the run.
    assert_eq!(report["stamp_mismatch"], 0);
    let span = report["log_time_span_s"].as_f64().unwrap();
    assert!((9.0..=11.0).contains(&span), "log times span {span} s");
}
