//! A haptic master over iceoryx2 (`operator.source = "master"`): the daemon, on the in-process
//! simulator in its own process, follows the master's clutch-relative motion; when the master
//! goes silent longer than `operator.master_max_age_ms` it holds the pose (MasterStale →
//! HoldPose, X_d frozen, telemetry safety `Hold`) without stopping; when the master returns from
//! elsewhere, X_d re-anchors instead of jumping.

mod daemon_common;
use daemon_common::*;
use std::time::{Duration, Instant};
use trocar_shared::{ControlTelemetry, MasterState, Mode, SafetyState, Transport};

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

/// Polls telemetry until `pred` holds, publishing the master meanwhile if given.
fn until(
    telemetry: &mut trocar_shared::Subscriber<ControlTelemetry>,
    what: &str,
    mut master: Option<&mut dyn FnMut()>,
    mut pred: impl FnMut(&ControlTelemetry) -> bool,
) -> ControlTelemetry {
    let deadline = Instant::now() + Duration::from_secs(20);
    while Instant::now() < deadline {
        if let Some(m) = master.as_mut() {
            m();
        }
        if let Some(t) = telemetry.receive().unwrap() {
            if pred(t) {
                return *t;
            }
        }
        // The master's 200 Hz rate, and polling a condition with a deadline.
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("no telemetry with {what} within 20 s");
}

#[test]
fn a_silent_master_holds_the_pose_and_a_returning_one_re_anchors() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("master");
    let prefix = prefix("master");
    let config = format!(
        "[robot]\nbackend = \"sim\"\nscenario = \"{}\"\n[trocar]\nsource = \"sim\"\n[operator]\nsource = \"master\"\n\
         scale = 0.5\nmaster_max_age_ms = 30.0\n[start]\nmode = \"teleop\"\n[run]\ndir = \"{}\"\nduration_s = 60.0\n\
         [transport.iceoryx2]\nservice_prefix = \"{prefix}\"\n",
        scenario().display(),
        dir.join("run").display()
    );
    std::fs::write(dir.join("daemon.toml"), config).unwrap();
    let mut daemon = start_sim_daemon(&dir);

    let mut config = trocar_shared::Config::default();
    config.iceoryx2.service_prefix = prefix.clone();
    let transport = Transport::new(&config).unwrap();
    let mut telemetry = transport.subscriber::<ControlTelemetry>().unwrap();
    let mut publisher = transport.publisher::<MasterState>().unwrap();
    let start = Instant::now();
    let mut origin = [0.10, 0.0, 0.0];
    // The master moves along +x at 20 mm/s with the clutch engaged.
    let mut publish = |origin: [f64; 3]| {
        let t = start.elapsed().as_secs_f64();
        let msg = MasterState {
            position_m: [origin[0] + 0.02 * t, origin[1], origin[2]],
            velocity_mps: [0.02, 0.0, 0.0],
            clutch: 1,
            ..MasterState::default()
        };
        publisher.publish(&msg).unwrap();
    };

    let first = until(
        &mut telemetry,
        "teleop with a fresh master",
        Some(&mut || publish(origin)),
        |t| t.mode() == Some(Mode::Teleop) && t.safety() == Some(SafetyState::Ok),
    );
    // X_d follows the master at half its speed (scale 0.5): 10 mm after ~1 s.
    let moved = until(
        &mut telemetry,
        "X_d moving with the master",
        Some(&mut || publish(origin)),
        |t| dist(t.tip_desired_m, first.tip_desired_m) > 0.008,
    );
    assert_eq!(moved.safety(), Some(SafetyState::Ok));
    assert!(
        moved.tip_desired_m[0] > first.tip_desired_m[0],
        "X_d moved against the master's +x"
    );

    // Silence: HoldPose, X_d frozen, still in teleop.
    let held = until(&mut telemetry, "Hold", None, |t| t.safety() == Some(SafetyState::Hold));
    assert_eq!(held.mode(), Some(Mode::Teleop), "a stale master must not stop the arm");
    let mut later = held;
    let hold_deadline = Instant::now() + Duration::from_millis(500);
    while Instant::now() < hold_deadline {
        if let Some(t) = telemetry.receive().unwrap() {
            later = *t;
            assert_eq!(t.safety(), Some(SafetyState::Hold));
            assert!(dist(t.tip_desired_m, held.tip_desired_m) < 1e-9, "X_d moved while held");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(
        later.timing.ticks > held.timing.ticks + 200,
        "telemetry stopped during the hold"
    );

    // The master returns 5 cm away: X_d re-anchors (no jump) and follows again.
    origin = [0.15, 0.05, 0.0];
    let back = until(&mut telemetry, "Ok again", Some(&mut || publish(origin)), |t| {
        t.safety() == Some(SafetyState::Ok)
    });
    assert!(
        dist(back.tip_desired_m, held.tip_desired_m) < 0.002,
        "X_d jumped by {} m when the master returned",
        dist(back.tip_desired_m, held.tip_desired_m)
    );
    until(&mut telemetry, "X_d moving again", Some(&mut || publish(origin)), |t| {
        dist(t.tip_desired_m, back.tip_desired_m) > 0.004
    });
    drop(publisher);
    terminate(&mut daemon, "daemon");

    let metrics = read_json(&dir.join("run/metrics.json"));
    assert_eq!(metrics["final_mode"], "teleop");
    assert!(
        metrics["events"]["master_stale"].as_u64().unwrap_or(0) >= 1,
        "{}",
        metrics["events"]
    );
    assert_eq!(metrics["reactions"]["hold_pose"], metrics["events"]["master_stale"]);
}
