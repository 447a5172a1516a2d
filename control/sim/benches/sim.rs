//! Real-time factor of the simulator: simulated seconds per wall-clock second for a 60 s
//! scenario (scenarios/demo.toml: breathing + nurse push) at 1 kHz control / 5 kHz physics,
//! median of 5 runs, once with the plain joint hold (the simulator's own cost) and once with the
//! scenario's paper controller (`secs`), on the default hardware-faithful plant (elastic joints,
//! torque loop, next-cycle command); then `secs` on Simulator I's rigid plant (the "before").
//! Metrics are computed as in a normal run; no files.
//!
//! `cargo bench -p trocar-sim --bench sim`

use std::path::Path;
use trocar_sim::{run_scenario, RunOptions, Scenario};

fn median_factor(scenario: &Scenario) -> (f64, f64, f64) {
    let options = RunOptions {
        duration_s: Some(60.0),
        ..RunOptions::default()
    };
    let mut factors: Vec<f64> = (0..5)
        .map(|_| run_scenario(scenario, &options).expect("run").realtime_factor())
        .collect();
    factors.sort_by(f64::total_cmp);
    (factors[2], factors[0], factors[4])
}

fn main() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/demo.toml");
    let with_controller = Scenario::from_file(&path).expect("demo scenario");
    assert_eq!(with_controller.spec.rates.control_hz, 1000.0);
    assert_eq!(with_controller.spec.rates.physics_hz, 5000.0);
    let mut plain = with_controller.clone();
    plain.spec.controller.name = "joint-pd-gravity".into();
    plain.spec.controller.gains = toml::Table::new();
    let mut rigid_spec = with_controller.spec.clone();
    rigid_spec.drive.model = trocar_sim::plant::DriveModel::Rigid;
    rigid_spec.robot.friction_scale = 0.1;
    rigid_spec.krc.command_delay_cycles = 0;
    rigid_spec.krc.torque_bias_nm = 0.0;
    let rigid =
        Scenario::from_spec(rigid_spec, with_controller.source.clone(), &with_controller.base_dir).expect("rigid");
    let secs_rigid = format!("{} on Simulator I's rigid plant", with_controller.spec.controller.name);
    for (label, scenario) in [
        ("joint-pd-gravity", &plain),
        (with_controller.spec.controller.name.as_str(), &with_controller),
        (secs_rigid.as_str(), &rigid),
    ] {
        let (median, min, max) = median_factor(scenario);
        println!("sim/demo 60 s @ 1 kHz control, 5 kHz physics, {label}: real-time factor median {median:.0}x (min {min:.0}x, max {max:.0}x over 5 runs)");
    }
}
