//! Closed loop over real UDP on loopback: `trocar-control daemon` ⇄ `trocar-control sim-robot`
//! in separate processes for 20 s, the scripted operator tracking 001's half ellipse with
//! `ihrcc`; tracking and RCM errors within 2× of the in-process simulator's for the same
//! scenario.

mod daemon_common;
use daemon_common::*;
use trocar_sim::{run_with_controller, RunOptions, Scenario};

#[test]
fn daemon_and_sim_robot_over_udp_track_within_twice_the_in_process_errors() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let duration = 20.0;
    // This VM is not an RT kernel and is shared with other builds: a scheduling hiccup of
    // 100+ ms happens. The comm-timeout reaction has its own test (daemon_faults); here it is
    // widened so the comparison measures control, not the host's scheduler.
    let out = run_pair_with("closed_loop", duration, "comm_timeout_ms = 1000.0", "", &[]);
    eprintln!(
        "{}",
        out.daemon_stderr.lines().rev().take(8).collect::<Vec<_>>().join("\n")
    );
    assert_eq!(out.metrics["final_mode"], "teleop", "events: {:?}", out.events);
    let teleop_s = out.metrics["teleop"]["duration_s"].as_f64().unwrap();
    assert!(teleop_s > duration - 2.0, "teleop lasted only {teleop_s} s");
    out.assert_torques_safe();

    let scenario = Scenario::from_file(&scenario()).unwrap();
    let mut controller = trocar_controllers::registry::build("ihrcc", None, scenario.nominal.clone()).unwrap();
    let reference = run_with_controller(
        &scenario,
        controller.as_mut(),
        &RunOptions {
            duration_s: Some(teleop_s),
            ..RunOptions::default()
        },
    )
    .unwrap();
    let m = &reference.metrics;
    let (tip_ref, rcm_ref) = (m.tip_error_m.rmse, m.rcm_error_m.rmse);
    let tip = out.metrics["teleop"]["tip_error_m"]["rmse"].as_f64().unwrap();
    let rcm = out.metrics["teleop"]["rcm_error_m"]["rmse"].as_f64().unwrap();
    eprintln!(
        "closed loop over UDP: tip RMSE {:.3} mm, RCM RMSE {:.3} mm; in-process: tip {:.3} mm, RCM {:.3} mm; loop {}",
        tip * 1e3,
        rcm * 1e3,
        tip_ref * 1e3,
        rcm_ref * 1e3,
        out.metrics["loop"]
    );
    assert!(tip <= 2.0 * tip_ref.max(1e-4), "tip RMSE {tip} vs in-process {tip_ref}");
    assert!(rcm <= 2.0 * rcm_ref.max(1e-4), "RCM RMSE {rcm} vs in-process {rcm_ref}");
}
