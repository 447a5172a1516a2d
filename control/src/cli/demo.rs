//! `trocar-control demo`: the shipped demo scenario on the built-in simulator — the LWR4+ holds
//! the tool through a breathing trocar with `secs` while a nurse pushes the elbow — written to a
//! run folder, with its metrics next to the goals.

use anyhow::Result;
use clap::Args;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use trocar_control::sim::{run_scenario, write_run, RunOptions, Scenario};

const DEMO_SCENARIO: &str = include_str!("../../../scenarios/demo.toml");

#[derive(Args)]
pub struct DemoArgs {
    /// Run folder (created): metrics.json, timeseries.csv, plots, scenario snapshot.
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
}

pub fn run(args: DemoArgs) -> Result<()> {
    let scenario = Scenario::from_toml_str(DEMO_SCENARIO, Path::new("."))?;
    let options = RunOptions {
        duration_s: None,
        seed: None,
        progress: std::io::stderr().is_terminal(),
    };
    let run = run_scenario(&scenario, &options)?;
    write_run(&run, &scenario, &args.out)?;
    let m = &run.metrics;
    println!(
        "trocar demo: {} with `{}` on the simulated LWR4+ ({:.0}× real time)",
        scenario.spec.description,
        m.controller,
        run.realtime_factor()
    );
    let line = |what: &str, value: f64, unit: &str, goal: f64| {
        println!(
            "  {what:<22} {value:>7.2} {unit:<3} (goal ≤ {goal} {unit}: {})",
            if value <= goal { "met" } else { "not met" }
        );
    };
    line("RCM error RMSE", m.rcm_error_m.rmse * 1e3, "mm", 1.0);
    line("RCM error max", m.rcm_error_m.max * 1e3, "mm", 3.0);
    line("tip error RMSE", m.tip_error_m.rmse * 1e3, "mm", 1.0);
    line("wall force RMS", m.wall_force_n.rmse, "N", 1.0);
    println!(
        "  swivel ψ in [{:.3}, {:.3}] rad, safe band [{:.2}, {:.2}]",
        m.swivel_rad.min, m.swivel_rad.max, m.swivel_rad.band_min, m.swivel_rad.band_max
    );
    println!("  run folder: {}", args.out.display());
    Ok(())
}
