//! `trocar-demo`: the whole system on the built-in simulator — `sim-robot` (the LWR4+
//! behind FRI on loopback, in a breathing patient, with a nurse push), the control daemon and the
//! vision service watching a synthetic camera — for about 30 s, then a run folder with a report
//! against the goals (`crate`). `--single-process` runs the older in-process demo.

use crate::{report, PathSpec, Pipeline, PipelineOptions, Programs, TransportChoice};
use anyhow::{bail, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use trocar_sim::{run_scenario, RunOptions, Scenario};

const SINGLE_PROCESS_SCENARIO: &str = include_str!("../../scenarios/demo.toml");

#[derive(Args)]
pub struct DemoArgs {
    /// Run folder (created; an earlier demo run there is replaced): report.md, summary.json,
    /// truth.png, the daemon's run folder, the vision frame strip and video, every config used.
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    /// How vision talks to control: iceoryx2 shared memory, or UDP with HMAC (a fresh key in
    /// the run folder) as if on two machines.
    #[arg(long, value_enum, default_value_t = TransportChoice::Iceoryx2)]
    pub transport: TransportChoice,
    /// Length of the teleoperated run (s).
    #[arg(long, default_value_t = 30.0)]
    pub duration_s: f64,
    /// The AR task path (002's teleoperation tasks, 60 × 30 mm).
    #[arg(long, value_enum, default_value_t = PathSpec::HalfEllipse)]
    pub task: PathSpec,
    /// Teleop controller (default: scenarios/pipeline.toml's `ihrcc` with its gains); any
    /// other name runs with the paper's gains.
    #[arg(long, value_enum)]
    pub controller: Option<trocar_controllers::ControllerName>,
    /// Run the daemon's loop and the simulated KRC with SCHED_FIFO at this priority (1–99;
    /// needs CAP_SYS_NICE or root, warns otherwise): less wake-up jitter on a busy machine.
    #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
    pub fifo_priority: Option<i32>,
    /// The `trocar-vision` program (default: next to this one).
    #[arg(long)]
    pub vision_bin: Option<PathBuf>,
    /// The in-process simulator demo instead (no vision, no transport): scenarios/demo.toml.
    #[arg(long)]
    pub single_process: bool,
    /// Exit with status 2 when the report's metrics miss a goal.
    #[arg(long)]
    pub require_goals: bool,
}

pub fn run(args: DemoArgs) -> Result<()> {
    if args.single_process {
        return run_single_process(&args.out);
    }
    if !(args.duration_s >= 5.0 && args.duration_s <= 3600.0) {
        bail!("--duration-s: must be in [5, 3600] s (got {})", args.duration_s);
    }
    let programs = Programs::beside_current_exe(args.vision_bin.clone())?;
    let mut options = PipelineOptions::new(args.out.clone(), args.transport);
    options.duration_s = args.duration_s;
    options.controller = args.controller;
    options.task = args.task;
    options.fifo_priority = args.fifo_priority;
    println!(
        "trocar demo: sim-robot + daemon + vision over {:?}, {:.0} s; run folder {}",
        args.transport,
        args.duration_s,
        args.out.display()
    );
    let pipeline = Pipeline::start(&options, programs)?;
    println!(
        "  all three processes are up; teleop runs for {:.0} s …",
        args.duration_s
    );
    let folder = pipeline.finish()?;
    let s = report::write_report(&folder)?;
    println!(
        "  `{}` over {}, teleop {:.1} s, final mode {}",
        s.controller, s.transport, s.teleop_s, s.final_mode
    );
    let line = goal_line;
    line(
        "RCM error RMSE (true trocar)",
        s.rcm_true_mm.rmse,
        "mm",
        report::GOAL_RCM_RMSE_MM,
    );
    line(
        "RCM error max (true trocar)",
        s.rcm_true_mm.max,
        "mm",
        report::GOAL_RCM_MAX_MM,
    );
    line(
        "tip deviation from the AR path, RMSE",
        s.path_deviation_mm.as_ref().map_or(f64::INFINITY, |p| p.rmse),
        "mm",
        report::GOAL_TIP_RMSE_MM,
    );
    line("wall force RMS", s.wall_force_n.rmse, "N", report::GOAL_FORCE_RMS_N);
    let lat = |v: &serde_json::Value, k: &str| v.get(k).and_then(|x| x.as_f64()).unwrap_or(f64::NAN) / 1e3;
    println!(
        "  capture → torque latency p50 {:.1} ms, p99 {:.1} ms",
        lat(&s.latency_capture_to_torque_us, "p50_us"),
        lat(&s.latency_capture_to_torque_us, "p99_us")
    );
    println!("  report: {}", folder.dir.join("report.md").display());
    if args.require_goals && !s.goals_met {
        eprintln!("demo: a goal was not met (see the report)");
        std::process::exit(2);
    }
    Ok(())
}

/// One metric next to its goal.
fn goal_line(what: &str, value: f64, unit: &str, goal: f64) {
    println!(
        "  {what:<38} {value:>7.3} {unit:<3} (goal ≤ {goal} {unit}: {})",
        if value <= goal { "met" } else { "NOT met" }
    );
}

fn run_single_process(out: &Path) -> Result<()> {
    let scenario = Scenario::from_toml_str(SINGLE_PROCESS_SCENARIO, Path::new("."))?;
    let options = RunOptions {
        duration_s: None,
        seed: None,
        progress: trocar_control::plots::ProgressBar::on_terminal(),
    };
    let run = run_scenario(&scenario, &options)?;
    trocar_control::plots::write_run_with_plots(&run, &scenario, out)?;
    let m = &run.metrics;
    println!(
        "trocar demo (single process): {} with `{}` on the simulated LWR4+ ({:.0}× real time)",
        scenario.spec.description,
        m.controller,
        run.realtime_factor()
    );
    let line = goal_line;
    line(
        "RCM error RMSE",
        m.rcm_error_m.rmse * 1e3,
        "mm",
        report::GOAL_RCM_RMSE_MM,
    );
    line("RCM error max", m.rcm_error_m.max * 1e3, "mm", report::GOAL_RCM_MAX_MM);
    line(
        "tip error RMSE",
        m.tip_error_m.rmse * 1e3,
        "mm",
        report::GOAL_TIP_RMSE_MM,
    );
    line("wall force RMS", m.wall_force_n.rmse, "N", report::GOAL_FORCE_RMS_N);
    println!("  run folder: {}", out.display());
    Ok(())
}
