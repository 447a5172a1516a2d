//! FRI safety against a real daemon and a real emulated KRC (`sim-robot`), separate processes on
//! 127.0.0.1: only the KRC steers the arm (a second sender, its own process, is never answered),
//! losing command authority is supervised and latched, a KRC at the wrong rate is never
//! commanded, and NaN over the wire is neither used nor echoed.

mod daemon_common;
use daemon_common::*;
use std::process::{Command, Stdio};
use std::time::Duration;

#[test]
fn a_second_fri_sender_is_never_answered_and_never_moves_the_arm() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let name = "fri-foreign";
    let dir = temp_dir(name);
    let prefix = prefix(name);
    let mut daemon = start_daemon(&dir, &prefix, 6.0, "", "");
    let mut robot = start_robot(&dir, daemon.port, &prefix, 40.0, &["--publish-trocar-hz", "100"]);
    // The forger: well-formed command-mode MSRs with A1 + 0.3 rad, 1 kHz for 2 s, from its own
    // socket, racing ahead of the KRC's sequence numbers.
    let report = dir.join("attack.json");
    let mut attacker = Command::new(BIN)
        .args(["fri-attack", "--target", &format!("127.0.0.1:{}", daemon.port)])
        .arg("--scenario")
        .arg(scenario())
        .args(["--offset-rad", "0.3", "--duration-s", "2"])
        .arg("--report")
        .arg(&report)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_ready(&mut attacker, "fri-attack");
    wait_exit(&mut attacker, Duration::from_secs(20), "fri-attack");
    wait_exit(&mut daemon.child, Duration::from_secs(40), "daemon");
    terminate(&mut robot, "sim-robot");
    let attack = read_json(&report);
    let metrics = read_json(&daemon.dir.join("metrics.json"));
    let sent = attack["sent"].as_u64().unwrap();
    assert!(sent > 1000, "the attack sent only {sent} datagrams");
    assert_eq!(attack["replies"], 0, "the daemon answered the forger");
    // Every forged datagram that reached the socket is counted (the kernel may drop a few
    // from a full receive buffer on a loaded machine).
    let foreign = metrics["link"]["foreign_datagrams"].as_u64().unwrap();
    assert!(
        foreign <= sent && foreign as f64 >= 0.9 * sent as f64,
        "{foreign} of {sent} forged datagrams counted as foreign"
    );
    let events = std::fs::read_to_string(daemon.dir.join("events.jsonl")).unwrap();
    assert!(events.contains("\"foreign_fri_source\""), "{events}");
    // The arm followed its task, not the forger: still in teleop, no velocity or tracking stop,
    // and no torque jump reached the robot.
    assert_eq!(metrics["final_mode"], "teleop", "{events}");
    assert!(
        !events.contains("joint_velocity_limit") && !events.contains("tracking_error"),
        "{events}"
    );
    let emulator = read_json(&dir.join("emulator.json"));
    let step = emulator["peak_step_nm"].as_f64().unwrap();
    assert!(step <= 1.0 + 1e-3, "torque step {step} Nm per cycle reached the robot");
}

#[test]
fn the_krc_falling_back_to_monitor_with_drives_on_latches_a_stop_and_teleop_does_not_resume() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = run_pair("fri-monitor", 4.0, "", &["--monitor-at-s", "1.0", "--monitor-s", "0.5"]);
    assert!(
        out.has_event("command_authority_lost", "gravity_comp_hold"),
        "events: {:?}",
        out.events
    );
    // Command mode came back after 0.5 s, but the daemon stays stopped until an operator acts.
    assert!(
        out.emulator["cmd_cycles_after_fallback"].as_u64().unwrap() > 1000,
        "the KRC never returned to command mode: {}",
        out.emulator
    );
    assert_eq!(out.metrics["final_mode"], "safe_stop", "events: {:?}", out.events);
    out.assert_torques_safe();
}

#[test]
fn fri_quality_unacceptable_and_undefined_are_a_latched_gravity_hold() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for (name, wire) in [("fri-unacceptable", "0"), ("fri-undefined", "7")] {
        let out = run_pair(
            name,
            3.0,
            "",
            &[
                "--quality-drop-at-s",
                "1.0",
                "--quality-drop-wire",
                wire,
                "--quality-drop-s",
                "0.3",
            ],
        );
        let event = out
            .events
            .iter()
            .find(|e| e["reason"] == "fri_quality_low")
            .unwrap_or_else(|| panic!("quality {wire}: no fri_quality_low in {:?}", out.events));
        assert_eq!(event["reaction"], "gravity_comp_hold");
        assert_eq!(
            event["value"],
            wire.parse::<f64>().unwrap(),
            "the event names the wire value"
        );
        assert_eq!(
            out.metrics["final_mode"], "safe_stop",
            "quality {wire}: {:?}",
            out.events
        );
        out.assert_torques_safe();
    }
}

#[test]
fn a_krc_at_another_sample_time_is_never_commanded() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = run_pair("fri-sample-time", 2.0, "", &["--sample-time-s", "0.002"]);
    let event = out
        .events
        .iter()
        .find(|e| e["reason"] == "fri_sample_time_mismatch")
        .unwrap_or_else(|| panic!("no fri_sample_time_mismatch in {:?}", out.events));
    assert_eq!(event["reaction"], "gravity_comp_hold");
    assert!((event["value"].as_f64().unwrap() - 0.002).abs() < 1e-6, "{event}");
    assert_eq!(out.metrics["final_mode"], "safe_stop");
    assert_eq!(out.metrics["teleop"]["duration_s"], 0.0, "teleop was entered");
    assert_eq!(
        out.emulator["peak_abs_torque_nm"], 0.0,
        "a torque reached a KRC running at another rate"
    );
}

#[test]
fn nan_in_the_measured_joint_positions_is_neither_used_nor_echoed() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = run_pair("fri-nan", 3.0, "", &["--nan-at-s", "1.0"]);
    assert!(
        out.has_event("non_finite_state", "gravity_comp_hold"),
        "events: {:?}",
        out.events
    );
    assert_eq!(
        out.emulator["non_finite_jnt_pos"], 0,
        "a NaN joint position went back to the KRC"
    );
    assert_eq!(out.metrics["final_mode"], "safe_stop");
    out.assert_torques_safe();
}

#[test]
fn stopping_the_daemon_ramps_the_torque_to_zero_without_a_step() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // The daemon's run ends after 3 s of teleop (as on SIGINT): it keeps answering the KRC while
    // the torque blends to zero over safety.blend_s.
    let out = run_pair("stop-ramp", 3.0, "", &[]);
    assert_eq!(out.metrics["final_mode"], "teleop", "events: {:?}", out.events);
    let peak = out.emulator["peak_abs_torque_nm"].as_f64().unwrap();
    assert!(
        peak > 0.5,
        "precondition: the arm was under {peak} Nm of commanded torque"
    );
    let last = out.emulator["last_command_abs_torque_nm"].as_f64().unwrap();
    assert!(last < 1e-3, "the last command left {last} Nm applied");
    out.assert_torques_safe();
}
