//! Bumpless teleop entry (`trocar_daemon::entry_hold`) over real FRI on loopback: `sim-robot`
//! serves the demo's plant (`scenarios/pipeline.toml`: an instrument 0.1 kg heavier than the tool
//! data and 5 % heavier links, on the elastic drives) and holds the arm in monitor mode for 1 s
//! with the KRC's joint PD, as a real KRC does before command mode; the daemon then enters teleop
//! with `secs` at the demo's gains and X_d held where the tip is (the scenario's `fixed`
//! reference). What the KRC's PD was carrying — the load its gravity model misses — is gone at
//! that instant.
//!
//! Claim: with the entry hold (the default, 1 s) the tip error max over the teleop is at most
//! 0.5 × the one without it (`entry_hold_s = 0`: the torque blends up from zero and the arm sags
//! until the compensator has learned the load); precondition: without it the tip sags by
//! ≥ 1 mm, so the run exercises the load. Measured: 0.29 mm with the hold, 3.81 mm without.

mod daemon_common;
use daemon_common::*;

fn tip_error_max_mm(entry_hold_s: f64) -> f64 {
    let world = World::demo(&format!("entry_hold_s = {entry_hold_s:?}\n"));
    let name = format!("teleop_entry_{}", (entry_hold_s * 10.0) as u32);
    let out = run_pair_on(&world, &name, 4.0, "", "", &["--command-after-s", "1.0"]);
    assert_eq!(out.metrics["final_mode"], "teleop", "events: {:?}", out.events);
    out.assert_torques_safe();
    out.metrics["teleop"]["tip_error_m"]["max"].as_f64().unwrap() * 1e3
}

#[test]
fn teleop_entry_carries_the_load_the_krc_was_holding() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let held = tip_error_max_mm(1.0);
    let blended_from_zero = tip_error_max_mm(0.0);
    eprintln!("tip error max: {held:.3} mm with the entry hold, {blended_from_zero:.3} mm without");
    assert!(
        blended_from_zero >= 1.0,
        "precondition: the arm sags without the hold ({blended_from_zero:.3} mm)"
    );
    assert!(
        held <= 0.5 * blended_from_zero,
        "{held:.3} mm with the hold vs {blended_from_zero:.3} mm without"
    );
}
