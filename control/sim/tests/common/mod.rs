//! What the claims tests share: one run of a scenario file with a controller and its gains, and
//! the 5-seed table docs/controllers.md quotes.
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

/// One Markdown row of 5-seed means for docs/controllers.md's "Paper vs ours" tables: tip / RCM
/// RMSE (mm), ‖F_e‖ RMS (N), time outside the swivel band (s) with its smallest seed.
#[allow(dead_code)] // claims_000 prints no such table
pub fn mean_row<'a>(label: &str, runs: impl IntoIterator<Item = &'a Metrics>) -> String {
    let runs: Vec<&Metrics> = runs.into_iter().collect();
    let mean = |f: fn(&Metrics) -> f64| runs.iter().map(|m| f(m)).sum::<f64>() / runs.len() as f64;
    let least_outside = runs
        .iter()
        .map(|m| m.swivel_rad.time_outside_band_s)
        .fold(f64::INFINITY, f64::min);
    format!(
        "| {label} | {:.2} / {:.2} / {:.2} / {:.1} (every seed ≥ {least_outside:.1}) |",
        mean(|m| m.tip_error_m.rmse) * 1e3,
        mean(|m| m.rcm_error_m.rmse) * 1e3,
        mean(|m| m.wall_force_n.rmse),
        mean(|m| m.swivel_rad.time_outside_band_s),
    )
}
