//! Real-time factor of the simulator: simulated seconds per wall-clock second for a 60 s
//! scenario (scenarios/demo.toml: breathing + nurse push, default controller) at 1 kHz control /
//! 5 kHz physics, median of 5 runs. Metrics are computed as in a normal run; files are not written.
//!
//! `cargo bench -p trocar-control --bench sim`

use std::path::Path;
use trocar_control::sim::{run_scenario, RunOptions, Scenario};

fn main() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/demo.toml");
    let scenario = Scenario::from_file(&path).expect("demo scenario");
    assert_eq!(scenario.spec.rates.control_hz, 1000.0);
    assert_eq!(scenario.spec.rates.physics_hz, 5000.0);
    let options = RunOptions {
        duration_s: Some(60.0),
        ..RunOptions::default()
    };
    let mut factors: Vec<f64> = (0..5)
        .map(|_| {
            let run = run_scenario(&scenario, &options).expect("run");
            run.realtime_factor()
        })
        .collect();
    factors.sort_by(f64::total_cmp);
    println!(
        "sim/demo 60 s @ 1 kHz control, 5 kHz physics: real-time factor median {:.0}x (min {:.0}x, max {:.0}x over 5 runs)",
        factors[2], factors[0], factors[4]
    );
}
