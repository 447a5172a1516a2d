//! What a vision input may do to the arm (issue 19 item 4, docs/safety.md "Vision input"):
//! three processes — the daemon, the simulated KRC (`sim-robot`, FRI over loopback) and a
//! vision stand-in that misbehaves (`vision-stub`: the attacker holding the vision channel).
//! - A 15 mm trocar jump is refused (`trocar_jump`), the trocar stays where it was, freezes and
//!   then stops the arm; the arm never moves toward the jumped position.
//! - A vision PC whose CLOCK_MONOTONIC is 100 ms ahead of or behind the daemon's does not
//!   change how far the daemon predicts the trocar (the horizon is measured on one clock at a
//!   time): the trocar used is the estimate moved by its velocity over vision's own latency
//!   plus the time since arrival, with either skew.
//! - A 10 cm jump of the AR task path vision publishes moves X_d at no more than
//!   `operator.max_tip_speed_mps`, and says so (`desired_speed_limited`).

mod daemon_common;
use daemon_common::*;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

fn vision_stub(prefix: &str, extra: &[&str]) -> Child {
    let mut stub = Command::new(BIN)
        .args(["vision-stub", "--hz", "100", "--iox-prefix", prefix, "--scenario"])
        .arg(scenario())
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_ready(&mut stub, "vision-stub");
    stub
}

fn events(dir: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("events.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The `cycles.csv` columns these tests read.
struct Cycle {
    time_s: f64,
    mode: String,
    tip_desired: [f64; 3],
    trocar: [f64; 3],
}

fn cycles(dir: &std::path::Path) -> Vec<Cycle> {
    std::fs::read_to_string(dir.join("cycles.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let x = |i: usize| f[i].parse::<f64>().unwrap();
            Cycle {
                time_s: x(0),
                mode: f[2].to_string(),
                tip_desired: [x(7), x(8), x(9)],
                trocar: [x(10), x(11), x(12)],
            }
        })
        .collect()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

/// The scenario's trocar (where the vision stub publishes it).
fn scenario_trocar() -> [f64; 3] {
    trocar_sim::Scenario::from_file(&scenario())
        .unwrap()
        .trocar_position()
        .into()
}

/// Runs a 3 s daemon against the vision stub over keyed UDP, the stub's clock `skew_ms` from
/// ours, reporting 40 mm/s upward with `latency_s` of capture latency, plus `extra` arguments;
/// returns the daemon's run folder.
fn run_against_skewed_stub(name: &str, skew_ms: &str, latency_s: f64, extra: &[&str]) -> std::path::PathBuf {
    let dir = temp_dir(name);
    // Over UDP (iceoryx2 is one host by construction), each family with its own key.
    let transport = keyed_udp_transport(&dir);
    std::fs::write(dir.join("transport.toml"), &transport).unwrap();
    let prefix = prefix(name);
    let config = dir.join("transport.toml");
    let latency_ms = (latency_s * 1e3).to_string();
    let mut args = vec![
        "--transport-config",
        config.to_str().unwrap(),
        "--velocity-mps",
        "0,0,0.04",
        "--capture-age-ms",
        &latency_ms,
        "--clock-offset-ms",
        skew_ms,
    ];
    args.extend_from_slice(extra);
    let mut vision = vision_stub(&prefix, &args);
    let mut daemon = start_daemon(&dir, &prefix, 3.0, "", &nested_transport(&transport));
    let mut robot = start_robot(&dir, daemon.port, &prefix, 30.0, &[]);
    wait_exit(&mut daemon.child, Duration::from_secs(40), "daemon");
    terminate(&mut robot, "sim-robot");
    terminate(&mut vision, "vision-stub");
    daemon.dir.clone()
}

#[test]
fn a_15_mm_trocar_jump_is_refused_then_the_trocar_freezes_and_the_arm_stops() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("vision-jump");
    let prefix = prefix("vision-jump");
    let trocar: [f64; 3] = trocar_sim::Scenario::from_file(&scenario())
        .unwrap()
        .trocar_position()
        .into();
    // The jump comes 4 s after the stub starts: the daemon is in teleop by then (checked below).
    let mut vision = vision_stub(&prefix, &["--jump-at-s", "4", "--jump-m", "0.015,0,0"]);
    let mut daemon = start_daemon(&dir, &prefix, 7.0, "", "");
    let mut robot = start_robot(&dir, daemon.port, &prefix, 30.0, &[]);
    wait_exit(&mut daemon.child, Duration::from_secs(40), "daemon");
    terminate(&mut robot, "sim-robot");
    terminate(&mut vision, "vision-stub");

    let events = events(&daemon.dir);
    let first = |reason: &str| {
        events
            .iter()
            .position(|e| e["reason"] == reason)
            .unwrap_or_else(|| panic!("no {reason}: {events:?}"))
    };
    let (jump, stale, stop) = (first("trocar_jump"), first("trocar_stale"), first("trocar_timeout"));
    assert_eq!(events[jump]["reaction"], "warn");
    assert_eq!(
        events[jump]["mode"], "teleop",
        "the jump came before teleop: {events:?}"
    );
    let value = events[jump]["value"].as_f64().unwrap();
    assert!((value - 0.015).abs() < 0.002, "refused a {value} m step");
    assert!(jump < stale && stale < stop, "refuse → freeze → stop: {events:?}");
    assert_eq!(events[stop]["reaction"], "safe_stop");
    let metrics = read_json(&daemon.dir.join("metrics.json"));
    assert_eq!(metrics["final_mode"], "safe_stop");
    assert!(
        metrics["link"]["trocar_rejected_motion"].as_u64().unwrap() > 10,
        "{}",
        metrics["link"]
    );

    // The daemon's trocar never moved toward the jumped position; the arm did not follow.
    let rows = cycles(&daemon.dir);
    let teleop: Vec<_> = rows.iter().filter(|r| r.mode == "teleop").collect();
    assert!(teleop.len() > 100, "{} teleop cycles logged", teleop.len());
    // From the first teleop cycle on (before it, in monitor, no estimate may have arrived yet:
    // the row shows the unused zero).
    let worst = rows
        .iter()
        .skip_while(|r| r.mode != "teleop")
        .map(|r| dist(r.trocar, trocar))
        .fold(0.0, f64::max);
    assert!(worst < 1e-3, "the trocar used moved {worst} m from the genuine one");
    let t = |k: usize| events[k]["time_s"].as_f64().unwrap();
    eprintln!(
        "jump refused {} times; stale after {:.3} s, stop after {:.3} s; trocar used moved ≤ {:.2e} m",
        metrics["link"]["trocar_rejected_motion"],
        t(stale) - t(jump),
        t(stop) - t(jump),
        worst
    );
    let emulator = read_json(&dir.join("emulator.json"));
    assert_eq!(emulator["bad_commands"], 0);
    assert!(emulator["peak_step_nm"].as_f64().unwrap() <= 1.0 + 1e-3);
}

#[test]
fn a_100_ms_clock_skew_between_vision_and_control_hosts_does_not_change_the_prediction() {
    // Vision says how its stamps read here (the offset its clock exchange measured; exact in
    // the stub): the horizon then runs on the daemon's clock, transport hop included.
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let trocar = scenario_trocar();
    // Vision reports 40 mm/s upward (within the gate's 50 mm/s) with a 20 ms capture latency.
    let (v, latency_s, period_s) = (0.04, 0.020, 0.010);
    for skew_ms in ["100", "-100"] {
        let daemon_dir = run_against_skewed_stub(&format!("vision-skew{skew_ms}"), skew_ms, latency_s, &[]);

        let metrics = read_json(&daemon_dir.join("metrics.json"));
        assert_eq!(
            metrics["final_mode"], "teleop",
            "skew {skew_ms} ms: {}",
            metrics["events"]
        );
        let rows = cycles(&daemon_dir);
        let teleop: Vec<_> = rows.iter().filter(|r| r.mode == "teleop").collect();
        assert!(teleop.len() > 200, "skew {skew_ms} ms: {} teleop cycles", teleop.len());
        // How far each cycle's trocar was predicted, in seconds of the reported velocity.
        let horizons: Vec<f64> = teleop.iter().map(|r| (r.trocar[2] - trocar[2]) / v).collect();
        let lo = horizons.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = horizons.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        // Vision's latency, plus up to one publication period and the loopback hop and a
        // descheduled tick (5 ms) since arrival. Subtracting the two hosts' clocks untranslated
        // would give 0 (+100 ms: a capture "from the future") or the 100 ms cap (−100 ms).
        assert!(
            lo >= latency_s - 1e-4 && hi <= latency_s + period_s + 0.005,
            "skew {skew_ms} ms: horizons {lo:.4}..{hi:.4} s, expected {latency_s}..{} s",
            latency_s + period_s + 0.005
        );
        eprintln!(
            "skew {skew_ms} ms: horizon {:.1}..{:.1} ms over {} teleop cycles",
            lo * 1e3,
            hi * 1e3,
            teleop.len()
        );
        for r in &teleop {
            assert!(
                dist([r.trocar[0], r.trocar[1], trocar[2]], trocar) < 1e-6,
                "moved sideways: {:?}",
                r.trocar
            );
        }
    }
}

#[test]
fn estimates_from_a_host_without_a_clock_offset_are_used_unpredicted_and_reported() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let trocar = scenario_trocar();
    // 40 mm/s and 20 ms of latency: predicted, the trocar would be ≥ 0.8 mm above the stub's.
    let daemon_dir = run_against_skewed_stub("vision-unsynchronised", "100", 0.020, &["--unsynchronised"]);
    let metrics = read_json(&daemon_dir.join("metrics.json"));
    // A warning, not a stop: the trocar is still measured.
    assert_eq!(metrics["final_mode"], "teleop", "{}", metrics["events"]);
    let rows = cycles(&daemon_dir);
    let teleop: Vec<_> = rows.iter().filter(|r| r.mode == "teleop").collect();
    assert!(teleop.len() > 200, "{} teleop cycles", teleop.len());
    // cycles.csv keeps 0.1 µm; a predicted trocar would be ≥ 800 µm off.
    for r in &teleop {
        assert!(dist(r.trocar, trocar) < 1e-6, "predicted: {:?} vs {trocar:?}", r.trocar);
    }
    let said: Vec<_> = events(&daemon_dir)
        .into_iter()
        .filter(|e| e["reason"] == "clock_unsynchronised")
        .collect();
    assert_eq!(said.len(), 1, "one event for the episode: {said:?}");
    assert_eq!(said[0]["reaction"], "warn", "{said:?}");
    let lat = &metrics["loop"]["vision_latency"];
    assert_eq!(lat["capture_to_torque_us"]["count"], 0, "{lat}");
    assert!(lat["unsynchronised"].as_u64().unwrap() > 100, "{lat}");
}

#[test]
fn a_10_cm_task_path_jump_moves_the_desired_tip_at_the_speed_limit_only() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("path-jump");
    let prefix = prefix("path-jump");
    // The path jumps 10 cm 3 s after the stub starts (teleop traces it from ≈ 0.5 s).
    let mut vision = vision_stub(
        &prefix,
        &["--path", "--path-jump-at-s", "3", "--path-jump-m", "0.1,0,0"],
    );
    let config = format!(
        "[robot]\nbackend = \"sim\"\nscenario = \"{}\"\n[trocar]\nsource = \"sim\"\n[operator]\nsource = \"vision-path\"\n\
         [start]\nmode = \"teleop\"\n[run]\ndir = \"{}\"\nduration_s = 5.0\nlog_every = 1\n\
         [transport.iceoryx2]\nservice_prefix = \"{prefix}\"\n",
        scenario().display(),
        dir.join("run").display()
    );
    std::fs::write(dir.join("daemon.toml"), config).unwrap();
    let mut daemon = start_sim_daemon(&dir);
    wait_exit(&mut daemon, Duration::from_secs(30), "daemon");
    terminate(&mut vision, "vision-stub");

    let run = dir.join("run");
    let metrics = read_json(&run.join("metrics.json"));
    let limit = 0.1; // operator.max_tip_speed_mps, the default
                     // X_d per logged cycle (every tick here), teleop only.
    let rows = cycles(&run);
    let teleop: Vec<_> = rows.iter().filter(|r| r.mode == "teleop").collect();
    assert!(teleop.len() > 2000, "{} teleop cycles", teleop.len());
    let speeds: Vec<f64> = teleop
        .windows(2)
        .map(|w| dist(w[1].tip_desired, w[0].tip_desired) / (w[1].time_s - w[0].time_s).max(1e-4))
        .collect();
    let worst = speeds.iter().copied().fold(0.0, f64::max);
    let at_limit = speeds.iter().filter(|v| **v > 0.9 * limit).count();
    eprintln!("X_d: fastest {worst:.4} m/s, {at_limit} cycles within 10 % of the limit");
    // 10 cm at 0.1 m/s: about a second at the limit (the CSV rounds to 0.1 µm and 0.1 ms).
    assert!(worst <= limit * 1.05, "X_d moved at {worst} m/s");
    assert!(
        at_limit > 500,
        "only {at_limit} cycles near the limit: was the jump seen?"
    );
    assert!(
        metrics["events"]["desired_speed_limited"].as_u64().unwrap_or(0) >= 1,
        "{}",
        metrics["events"]
    );
    assert_eq!(metrics["final_mode"], "teleop", "{}", metrics["events"]);
}
