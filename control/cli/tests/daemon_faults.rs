//! Fault injection over real UDP between separate processes (daemon ⇄ sim-robot, and a vision
//! stand-in process), one test per fault, each asserting the supervisor's defined reaction and
//! that the robot was never commanded a non-finite, over-limit or jumping torque.

mod daemon_common;
use daemon_common::*;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn five_percent_packet_loss_is_counted_and_bridged_without_stopping() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = run_pair("loss", 4.0, "", &["--drop-rate", "0.05"]);
    assert!(out.has_event("packet_lost", "warn"), "events: {:?}", out.events);
    // About 5 % of the cycles the daemon saw (a rate of its own ticks, not of wall time: on a
    // loaded machine fewer cycles run in the 4 s).
    let lost = out.metrics["link"]["packets_lost"].as_u64().unwrap() as f64;
    let ticks = out.metrics["loop"]["ticks"].as_u64().unwrap() as f64;
    let rate = lost / (ticks + lost);
    assert!(ticks > 1000.0, "only {ticks} ticks");
    assert!(
        (0.025..0.10).contains(&rate),
        "{lost} losses in {ticks} ticks: {rate:.3}"
    );
    assert_eq!(out.metrics["final_mode"], "teleop", "events: {:?}", out.events);
    let rcm = out.metrics["teleop"]["rcm_error_m"]["max"].as_f64().unwrap();
    assert!(rcm < 0.01, "RCM error {rcm} m under 5 % loss");
    out.assert_torques_safe();
}

#[test]
fn a_20_ms_stall_is_a_communication_timeout_and_a_safe_stop_with_a_black_box() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // The control PC's 10 ms default (not the tests' longer one): a scheduling hiccup that
    // trips it earlier raises the same event and reaction this test expects.
    let out = run_pair_with(
        "stall",
        3.0,
        "comm_timeout_ms = 10.0",
        "",
        &["--stall-at-s", "1.0", "--stall-ms", "20"],
    );
    assert!(
        out.has_event("communication_timeout", "safe_stop"),
        "events: {:?}",
        out.events
    );
    assert_eq!(out.metrics["final_mode"], "safe_stop");
    assert!(
        out.metrics["blackbox_dumps"].as_u64().unwrap() >= 1,
        "no black-box dump"
    );
    out.assert_torques_safe();
}

#[test]
fn a_wrong_size_datagram_is_rejected_and_counted_and_control_continues() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = run_pair("garbage", 3.0, "", &["--garbage-at-s", "1.0"]);
    assert!(out.has_event("datagram_rejected", "warn"), "events: {:?}", out.events);
    assert_eq!(out.metrics["link"]["datagrams_rejected"], 1);
    assert_eq!(out.metrics["final_mode"], "teleop", "events: {:?}", out.events);
    out.assert_torques_safe();
}

#[test]
fn fri_quality_below_ok_ramps_to_a_gravity_compensation_hold() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = run_pair("quality", 3.0, "", &["--quality-drop-at-s", "1.0"]);
    assert!(
        out.has_event("fri_quality_low", "gravity_comp_hold"),
        "events: {:?}",
        out.events
    );
    assert_eq!(out.metrics["final_mode"], "safe_stop");
    out.assert_torques_safe();
}

#[test]
fn killing_the_vision_publisher_freezes_the_trocar_then_stops() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("vision");
    let prefix = prefix("vision");
    let mut vision = Command::new(BIN)
        .args(["vision-stub", "--hz", "100", "--iox-prefix", &prefix, "--scenario"])
        .arg(scenario())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_ready(&mut vision, "vision-stub");
    let mut daemon = start_daemon(&dir, &prefix, 3.0, "", "");
    let mut robot = start_robot(&dir, daemon.port, &prefix, 30.0, &[]);
    // Wait (with a deadline) until the daemon reports teleop on its telemetry, then kill -9.
    let mut config = trocar_shared::Config::default();
    config.iceoryx2.service_prefix = prefix.clone();
    let transport = trocar_shared::Transport::new(&config).unwrap();
    let mut telemetry = transport.subscriber::<trocar_shared::ControlTelemetry>().unwrap();
    let start = Instant::now();
    loop {
        if let Some(t) = telemetry.receive().unwrap() {
            if t.mode() == Some(trocar_shared::Mode::Teleop) {
                break;
            }
        }
        assert!(start.elapsed() < Duration::from_secs(10), "daemon never reached teleop");
        std::thread::sleep(Duration::from_millis(5));
    }
    vision.kill().unwrap();
    vision.wait().unwrap();
    wait_exit(&mut daemon.child, Duration::from_secs(30), "daemon");
    terminate(&mut robot, "sim-robot");
    let events: Vec<serde_json::Value> = std::fs::read_to_string(daemon.dir.join("events.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let find = |reason: &str, reaction: &str| {
        events
            .iter()
            .position(|e| e["reason"] == reason && e["reaction"] == reaction)
    };
    let freeze = find("trocar_stale", "freeze_trocar").unwrap_or_else(|| panic!("no freeze: {events:?}"));
    let stop = find("trocar_timeout", "safe_stop").unwrap_or_else(|| panic!("no stop: {events:?}"));
    assert!(freeze < stop, "freeze must come first: {events:?}");
    let dt = events[stop]["time_s"].as_f64().unwrap() - events[freeze]["time_s"].as_f64().unwrap();
    // Freeze at 100 ms age, stop at 500 ms: 400 ms apart (± scheduling).
    assert!((0.3..0.6).contains(&dt), "freeze → stop after {dt} s");
    let emulator = read_json(&dir.join("emulator.json"));
    assert_eq!(emulator["bad_commands"], 0);
    assert!(emulator["peak_step_nm"].as_f64().unwrap() <= 1.0 + 1e-3);
}
