//! `trocar-control sim SCENARIO.toml --out DIR`: run a scenario headlessly and write its metrics,
//! time series, plots and scenario snapshot.

use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use trocar_sim::{run_scenario, RunOptions, Scenario};

#[derive(Args)]
pub struct SimArgs {
    /// Scenario file (TOML; see scenarios/ and docs/simulator.md).
    pub scenario: PathBuf,
    /// Output folder (created): metrics.json, timeseries.csv, errors.png, path.png, swivel.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Override the scenario's duration (s).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// No progress bar and no summary.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(args: SimArgs) -> Result<()> {
    let scenario = Scenario::from_file(&args.scenario).context("scenario")?;
    let options = RunOptions {
        duration_s: args.duration,
        seed: args.seed,
        progress: if args.quiet {
            None
        } else {
            crate::plots::ProgressBar::on_terminal()
        },
    };
    let run = run_scenario(&scenario, &options).with_context(|| format!("scenario {}", args.scenario.display()))?;
    crate::plots::write_run_with_plots(&run, &scenario, &args.out)?;
    if !args.quiet {
        let m = &run.metrics;
        println!(
            "{}: {:.1} s simulated in {:.2} s ({:.0}× real time), controller {}",
            m.scenario,
            run.simulated_s,
            run.wall_time_s,
            run.realtime_factor(),
            m.controller
        );
        println!(
            "  tip error  rmse {:.2} mm  max {:.2} mm\n  RCM error  rmse {:.2} mm  max {:.2} mm\n  wall force rmse {:.2} N   max {:.2} N\n  swivel range {:.3} rad",
            m.tip_error_m.rmse * 1e3,
            m.tip_error_m.max * 1e3,
            m.rcm_error_m.rmse * 1e3,
            m.rcm_error_m.max * 1e3,
            m.wall_force_n.rmse,
            m.wall_force_n.max,
            m.swivel_rad.range
        );
        for e in m.safety_events.iter().filter(|e| e.cycles > 0) {
            println!(
                "  safety event {}: {} cycles from t = {:.3} s",
                e.name,
                e.cycles,
                e.first_time_s.unwrap_or(0.0)
            );
        }
        println!("  wrote {}", args.out.display());
    }
    Ok(())
}
