//! Run one scenario with several controllers and print the headline metrics side by side.
//!
//! `cargo run --release -p trocar-control --example compare_controllers -- scenarios/001_nurse_push.toml dcac ihrcc`

use std::path::Path;
use trocar_control::controller::registry;
use trocar_control::sim::runner::{run_with_controller, RunOptions};
use trocar_control::sim::scenario::Scenario;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (path, names) = args.split_first().expect("usage: compare_controllers SCENARIO NAME...");
    let scenario = Scenario::from_file(Path::new(path)).unwrap_or_else(|e| panic!("{e}"));
    println!(
        "{:<18} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>9} {:>9}",
        "controller", "tip rms", "tip max", "rcm rms", "rcm max", "Fe rms", "Fe max", "psi min", "psi max"
    );
    for arg in names {
        // `name` or `name@{inline TOML gains}`, e.g. `ihrcc@fuzzy.bound=[5.0,5.0,5.0,5.0,5.0,5.0]`.
        let (name, inline) = arg.split_once('@').map(|(n, g)| (n, Some(g))).unwrap_or((arg.as_str(), None));
        let parsed: Option<toml::Table> = inline.map(|g| g.replace(';', "\n").parse().unwrap_or_else(|e| panic!("{e}")));
        let gains = parsed.as_ref().or((scenario.spec.controller.name == name).then_some(&scenario.spec.controller.gains));
        let mut c = registry::build(name, gains, scenario.nominal.clone()).unwrap_or_else(|e| panic!("{e}"));
        let out = run_with_controller(
            &scenario,
            c.as_mut(),
            &RunOptions {
                duration_s: None,
                seed: None,
                progress: false,
            },
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let m = &out.metrics;
        println!(
            "{:<18} {:>8.3}mm {:>8.3}mm {:>8.3}mm {:>8.3}mm {:>7.2}N {:>7.2}N {:>9.3} {:>9.3}  out {:.2}s  rtf {:.0}x",
            arg,
            m.tip_error_m.rmse * 1e3,
            m.tip_error_m.max * 1e3,
            m.rcm_error_m.rmse * 1e3,
            m.rcm_error_m.max * 1e3,
            m.wall_force_n.rmse,
            m.wall_force_n.max,
            m.swivel_rad.min,
            m.swivel_rad.max,
            m.swivel_rad.time_outside_band_s,
            out.realtime_factor()
        );
    }
}
