//! What the claims tests share: one run of a scenario file with a controller and its gains.
//! Each test runs its cases once per test binary with rayon (`par_iter`), on every core.

use std::path::PathBuf;
use trocar_controllers::registry;
use trocar_sim::metrics::Metrics;
use trocar_sim::runner::run_with_controller;
use trocar_sim::{RunOptions, Scenario};

/// `scenarios/<file>` with `controller` and `gains` (TOML for `[controller.gains]`, "" = the
/// paper's), seeded with `seed`.
pub fn run_one(file: &str, controller: &str, gains: &str, seed: u64) -> Metrics {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios")
        .join(file);
    let scenario = Scenario::from_file(&path).unwrap();
    let table: Option<toml::Table> = (!gains.is_empty()).then(|| gains.parse().unwrap());
    let mut c = registry::build(controller, table.as_ref(), scenario.nominal.clone()).unwrap();
    let options = RunOptions {
        seed: Some(seed),
        ..RunOptions::default()
    };
    run_with_controller(&scenario, c.as_mut(), &options).unwrap().metrics
}
