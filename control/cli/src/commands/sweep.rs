//! `trocar-control sweep`: the robustness sweep (docs/simulator.md §Robustness sweep).
//!
//! - `sweep --controllers ihrcc,secs --runs 200 --seed 1 --out DIR`: every controller in the same
//!   `runs` randomised situations, in parallel; `DIR/sweep.json`, `DIR/sweep.png`.
//! - `sweep --plan ... --out DIR`: only `DIR/plan.json` (independent jobs for a distributed engine);
//!   `sweep --job DIR/plan.json --index J --out DIR/results`: run job J, write `job-J.json`;
//!   `sweep --merge DIR`: fold `DIR/results/*` into `DIR/sweep.json` + `sweep.png`, the same bytes
//!   as the local run of the same plan.

use crate::sweep::{job_file, write_report, Plan};
use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::PathBuf;
use trocar_sim::sweep::GainSet;

#[derive(Args)]
pub struct SweepArgs {
    /// Controllers (registry names, each with its default gains), comma separated.
    #[arg(long, value_delimiter = ',', default_value = "ihrcc,secs")]
    pub controllers: Vec<String>,
    /// Randomised situations per controller.
    #[arg(long, default_value_t = 200)]
    pub runs: u64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder (sweep.json, sweep.png; plan.json with --plan; job results with --job).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Base scenario (default: scenarios/sweep.toml).
    #[arg(long)]
    pub base: Option<PathBuf>,
    /// Write the plan (OUT/plan.json) instead of running.
    #[arg(long)]
    pub plan: bool,
    /// Situations per job of a plan.
    #[arg(long, default_value_t = 10)]
    pub situations_per_job: u64,
    /// Run one job of this plan (with --index), writing `OUT/job-<index>.json`.
    #[arg(long)]
    pub job: Option<PathBuf>,
    #[arg(long)]
    pub index: Option<u64>,
    /// Merge the jobs of DIR/plan.json found in DIR/results into DIR/sweep.json.
    #[arg(long)]
    pub merge: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

fn base_path(given: Option<PathBuf>) -> PathBuf {
    given.unwrap_or_else(|| {
        let local = PathBuf::from("scenarios/sweep.toml");
        if local.is_file() {
            local
        } else {
            PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/sweep.toml"))
        }
    })
}

fn read_plan(path: &std::path::Path) -> Result<Plan> {
    let text = std::fs::read_to_string(path).with_context(|| format!("plan {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("plan {}", path.display()))
}

pub fn run(args: SweepArgs) -> Result<()> {
    if let Some(n) = args.threads {
        rayon::ThreadPoolBuilder::new().num_threads(n).build_global().ok();
    }
    if let Some(dir) = &args.merge {
        let plan = read_plan(&dir.join("plan.json"))?;
        let report = plan.merge(&dir.join("results"))?;
        write_report(&report, dir)?;
        println!("merged {} jobs into {}", plan.jobs(), dir.join("sweep.json").display());
        return Ok(());
    }
    let Some(out) = args.out.clone() else {
        bail!("--out is required")
    };
    if let Some(plan_path) = &args.job {
        let plan = read_plan(plan_path)?;
        let Some(index) = args.index else {
            bail!("--job needs --index")
        };
        let results = plan.run_job(index)?;
        std::fs::create_dir_all(&out).with_context(|| format!("create {}", out.display()))?;
        let path = out.join(job_file(index));
        std::fs::write(&path, serde_json::to_string_pretty(&results)?)
            .with_context(|| format!("write {}", path.display()))?;
        return Ok(());
    }
    let plan = Plan::new(
        &base_path(args.base.clone()),
        args.seed,
        args.runs,
        args.controllers.iter().map(|c| GainSet::defaults(c)).collect(),
        args.situations_per_job,
    )?;
    let scenario = plan.base()?;
    for c in &args.controllers {
        trocar_controllers::registry::build(c, None, scenario.nominal.clone())
            .map_err(|e| anyhow::anyhow!("--controllers: {c}: {e}"))?;
    }
    std::fs::create_dir_all(&out).with_context(|| format!("create {}", out.display()))?;
    if args.plan {
        let path = out.join("plan.json");
        std::fs::write(&path, serde_json::to_string_pretty(&plan)?)
            .with_context(|| format!("write {}", path.display()))?;
        println!("{} jobs in {}", plan.jobs(), path.display());
        return Ok(());
    }
    use std::io::IsTerminal;
    let start = std::time::Instant::now();
    let report = plan.run_local(!args.quiet && std::io::stderr().is_terminal())?;
    let elapsed = start.elapsed().as_secs_f64();
    write_report(&report, &out)?;
    if !args.quiet {
        let total = report.results.len();
        println!(
            "{total} runs in {elapsed:.1} s ({:.2} runs/s on {} threads)",
            total as f64 / elapsed,
            rayon::current_num_threads()
        );
        for c in &report.controllers {
            println!(
                "{}: {}/{} divergent; tip max p50 {:.1} p95 {:.1} max {:.1} mm; RCM max p50 {:.1} p95 {:.1} mm; wall force max p95 {:.1} N",
                c.controller,
                c.divergent,
                c.runs,
                c.tip_error_max_m.p50 * 1e3,
                c.tip_error_max_m.p95 * 1e3,
                c.tip_error_max_m.max * 1e3,
                c.rcm_error_max_m.p50 * 1e3,
                c.rcm_error_max_m.p95 * 1e3,
                c.wall_force_max_n.p95
            );
        }
    }
    Ok(())
}
