//! The stop's hand-over to the KRC (`trocar_daemon::stop_hold`) over real FRI on loopback:
//! `sim-robot` serves the demo's plant (`scenarios/pipeline.toml`: an instrument 0.1 kg heavier
//! than the tool data and 5 % heavier links, on the elastic drives), the daemon teleoperates
//! with `secs` at the demo's gains with X_d held where the tip is, and is then stopped (the end
//! of `run.duration_s`): its torque ramps to zero over `safety.blend_s`.
//!
//! Claim: with the hold (the default, the KRC's joint impedance at 1 000 Nm/rad raised as the
//! torque falls) the tip moves at most 0.25 × as far over the stop as without it
//! (`safety.stop_hold_stiffness_nm_rad = 0`: the load the KRC's model misses is left to stiction
//! and the arm sags); precondition: without it the tip moves ≥ 2 mm, so the run exercises the
//! load. Measured from the daemon's own black box (`run/cycles.csv`, the `shutting_down`
//! cycles). Both runs: no torque step above the rate limit reaches the robot. Measured: 0.69–0.70 mm
//! with the hold, 7.2–8.3 mm without (4 runs).

mod daemon_common;
use daemon_common::*;

/// Largest distance (mm) of the tip from where it was when the stop began, over the stop.
fn tip_drift_over_the_stop_mm(stop_hold_stiffness: f64) -> f64 {
    let world = World::demo("");
    let name = format!("stop_hold_{}", stop_hold_stiffness as u32);
    let safety = format!("[safety]\nstop_hold_stiffness_nm_rad = {stop_hold_stiffness:?}\n");
    let out = run_pair_on(&world, &name, 3.0, "", &safety, &["--command-after-s", "1.0"]);
    assert_eq!(out.metrics["final_mode"], "teleop", "events: {:?}", out.events);
    out.assert_torques_safe();
    let cycles = std::fs::read_to_string(out.run_dir.join("cycles.csv")).unwrap();
    let mut rows = cycles.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no {name}"))
    };
    let (safety_col, tip) = (col("safety"), [col("tip_x"), col("tip_y"), col("tip_z")]);
    let stop: Vec<[f64; 3]> = rows
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[safety_col] == "shutting_down")
        .map(|f| tip.map(|c| f[c].parse::<f64>().unwrap()))
        .collect();
    assert!(stop.len() >= 20, "only {} logged cycles of the stop", stop.len());
    let first = stop[0];
    stop.iter()
        .map(|p| (0..3).map(|i| (p[i] - first[i]).powi(2)).sum::<f64>().sqrt() * 1e3)
        .fold(0.0, f64::max)
}

#[test]
fn at_the_stop_the_krcs_joint_impedance_takes_the_arm_over_instead_of_letting_it_sag() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let held = tip_drift_over_the_stop_mm(1000.0);
    let left = tip_drift_over_the_stop_mm(0.0);
    eprintln!("tip drift over the stop: {held:.3} mm with the hold, {left:.3} mm without");
    assert!(
        left >= 2.0,
        "precondition: the arm sags without the hold ({left:.3} mm)"
    );
    assert!(
        held <= 0.25 * left,
        "{held:.3} mm with the hold vs {left:.3} mm without"
    );
}
