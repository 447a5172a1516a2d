//! `trocar-control reproduce --out DIR`: every paper's experiment, one Markdown report.

use crate::reproduce::{render, run_experiment, EXPERIMENTS};
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use trocar_sim::RunOptions;

#[derive(Args)]
pub struct ReproduceArgs {
    /// Output folder: one run folder per experiment and controller (metrics.json, plots).
    #[arg(long)]
    pub out: PathBuf,
    /// Where to write the Markdown report (default: DIR/results.md). The committed
    /// docs/results.md comes from `reproduce --out docs/results --report docs/results.md`.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Folder with the scenario files (default: ./scenarios, else the source tree's).
    #[arg(long)]
    pub scenarios: Option<PathBuf>,
    /// Only experiments whose id contains this text (e.g. `001`, `goals`).
    #[arg(long)]
    pub only: Option<String>,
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
    let text = render(&results, &report_dir, &command);
    std::fs::create_dir_all(&report_dir).ok();
    std::fs::write(&report, text).with_context(|| format!("write {}", report.display()))?;
    println!("wrote {}", report.display());
    Ok(())
}
