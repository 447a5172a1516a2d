//! `trocar-control reproduce --out DIR [--sweep-runs N]`: every paper's experiment, one Markdown
//! report; with `--sweep-runs`, also a robustness sweep of every gain set it ran.

use crate::reproduce::{gain_sets, render, run_experiment, SweepSection, EXPERIMENTS};
use crate::sweep::{write_report, Plan};
use anyhow::{bail, Context, Result};
use clap::Args;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use trocar_sim::sweep::SweepReport;
use trocar_sim::RunOptions;

#[derive(Args)]
pub struct ReproduceArgs {
    /// Output folder: one run folder per experiment and controller (metrics.json, plots).
    #[arg(long)]
    pub out: PathBuf,
    /// Where to write the Markdown report (default: DIR/results.md). The committed
    /// docs/results.md comes from `reproduce --out docs/results --report docs/results.md
    /// --sweep-runs 200 --sweep-seed 1`.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Folder with the scenario files (default: ./scenarios, else the source tree's).
    #[arg(long)]
    pub scenarios: Option<PathBuf>,
    /// Only experiments whose id contains this text (e.g. `001`, `goals`).
    #[arg(long)]
    pub only: Option<String>,
    /// Add a robustness-sweep section: every gain set of the report in N randomised situations
    /// (the `sweep` subcommand's, from SCENARIOS/sweep.toml), written to DIR/sweep/sweep.json
    /// and sweep.png. Takes minutes (docs/simulator.md §9).
    #[arg(long)]
    pub sweep_runs: Option<u64>,
    /// Seed of the sweep's situations (fixed, so the section is reproducible).
    #[arg(long, default_value_t = 1, requires = "sweep_runs")]
    pub sweep_seed: u64,
}

fn scenarios_dir(given: Option<PathBuf>) -> PathBuf {
    given.unwrap_or_else(|| {
        let local = PathBuf::from("scenarios");
        if local.is_dir() {
            local
        } else {
            PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios"))
        }
    })
}

pub fn run(args: ReproduceArgs) -> Result<()> {
    let scenarios = scenarios_dir(args.scenarios);
    let report = args.report.clone().unwrap_or_else(|| args.out.join("results.md"));
    let report_dir = report.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    let options = RunOptions::default();
    let mut results = Vec::new();
    for exp in EXPERIMENTS
        .iter()
        .filter(|e| args.only.as_ref().is_none_or(|o| e.id.contains(o.as_str())))
    {
        eprintln!(
            "{} ({}): {}",
            exp.id,
            exp.scenario,
            exp.controllers.iter().map(|v| v.label).collect::<Vec<_>>().join(", ")
        );
        let runs =
            run_experiment(exp, &scenarios, &args.out, &options).with_context(|| format!("experiment {}", exp.id))?;
        results.push((exp, runs));
    }
    let mut command = format!("trocar-control reproduce --out {}", args.out.display());
    if let Some(r) = &args.report {
        command.push_str(&format!(" --report {}", r.display()));
    }
    if let Some(o) = &args.only {
        command.push_str(&format!(" --only {o}"));
    }
    let sweep_dir = args.out.join("sweep");
    let sweep = match args.sweep_runs {
        Some(runs) => {
            command.push_str(&format!(" --sweep-runs {runs} --sweep-seed {}", args.sweep_seed));
            Some(run_sweep(&scenarios, runs, args.sweep_seed, &sweep_dir)?)
        }
        None => None,
    };
    let section = sweep.as_ref().map(|report| SweepSection {
        report,
        folder: &sweep_dir,
    });
    let text = render(&results, section.as_ref(), &report_dir, &command);
    std::fs::create_dir_all(&report_dir).ok();
    std::fs::write(&report, text).with_context(|| format!("write {}", report.display()))?;
    println!("wrote {}", report.display());
    Ok(())
}

/// The sweep of every gain set `reproduce` runs, written to `out` (sweep.json, sweep.png).
fn run_sweep(scenarios: &Path, runs: u64, seed: u64, out: &Path) -> Result<SweepReport> {
    if runs == 0 {
        bail!("--sweep-runs: must be ≥ 1");
    }
    let plan = Plan::new(&scenarios.join("sweep.toml"), seed, runs, gain_sets(), 1)?;
    eprintln!(
        "sweep: {runs} situations × {} gain sets on {} threads",
        plan.controllers.len(),
        rayon::current_num_threads()
    );
    let start = std::time::Instant::now();
    let report = plan.run_local(std::io::stderr().is_terminal())?;
    eprintln!(
        "sweep: {} runs in {:.1} s",
        report.results.len(),
        start.elapsed().as_secs_f64()
    );
    write_report(&report, out)?;
    Ok(report)
}
