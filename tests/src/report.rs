//! The pipeline's report: the ground truth `sim-robot` recorded (true trocar, RCM error, wall
//! force), cut to the daemon's teleop window by `CLOCK_MONOTONIC`, next to the controllers
//! issue's goals, with the daemon's own numbers (tip deviation from the published path,
//! capture-to-torque latency, loop timing, events) and the vision service's. Writes
//! `summary.json`, `truth.png` and `report.md` into the run folder.

use super::setup::RunFolder;
use anyhow::{anyhow, Context, Result};
use serde::Serialize;
use serde_json::Value;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;
use trocar_daemon::metrics::RunMetrics;
use trocar_daemon::stats::HistogramSummary;
use trocar_sim::metrics::Stats;

/// The controllers issue's goals (docs/results.md "goals").
pub const GOAL_RCM_RMSE_MM: f64 = 1.0;
pub const GOAL_RCM_MAX_MM: f64 = 3.0;
pub const GOAL_TIP_RMSE_MM: f64 = 1.0;
pub const GOAL_FORCE_RMS_N: f64 = 1.0;

/// One row of sim-robot's `--truth-csv`.
#[derive(Clone, Copy, Debug)]
pub struct TruthRow {
    pub mono_ns: u64,
    pub sim_time_s: f64,
    pub commanding: bool,
    pub trocar: [f64; 3],
    pub tip: [f64; 3],
    pub rcm_error_m: f64,
    pub wall_force_n: f64,
    pub hand_force_n: f64,
}

/// The fields of one CSV line, with errors that name the file, line and column.
struct Fields<'a> {
    path: &'a Path,
    line: usize,
    fields: Vec<&'a str>,
}

impl Fields<'_> {
    fn parse<T: std::str::FromStr>(&self, k: usize) -> Result<T> {
        self.fields.get(k).and_then(|s| s.parse().ok()).ok_or_else(|| {
            anyhow!(
                "{} line {}: column {k} is missing or not a number",
                self.path.display(),
                self.line
            )
        })
    }

    fn text(&self, k: usize) -> String {
        self.fields.get(k).copied().unwrap_or("").to_string()
    }
}

/// Reads a CSV with one header line, one `T` per line.
fn read_csv<T>(path: &Path, row: impl Fn(&Fields) -> Result<T>) -> Result<Vec<T>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
    text.lines()
        .enumerate()
        .skip(1)
        .map(|(i, line)| {
            row(&Fields {
                path,
                line: i + 1,
                fields: line.split(',').collect(),
            })
        })
        .collect()
}

pub fn read_truth(path: &Path) -> Result<Vec<TruthRow>> {
    read_csv(path, |f| {
        Ok(TruthRow {
            mono_ns: f.parse(0)?,
            sim_time_s: f.parse(1)?,
            commanding: f.parse::<u8>(2)? != 0,
            trocar: [f.parse(3)?, f.parse(4)?, f.parse(5)?],
            tip: [f.parse(6)?, f.parse(7)?, f.parse(8)?],
            rcm_error_m: f.parse(9)?,
            wall_force_n: f.parse(10)?,
            hand_force_n: f.parse(11)?,
        })
    })
}

/// One row of the daemon's `cycles.csv` (the columns the report uses).
#[derive(Clone, Debug)]
pub struct CycleRow {
    pub mono_ns: u64,
    pub mode: String,
    pub safety: String,
    pub trocar: [f64; 3],
    /// The daemon's own view: ‖X_d − X‖ and the RCM error against the trocar it used.
    pub tip_error_m: f64,
    pub rcm_error_m: f64,
}

impl CycleRow {
    /// A cycle of teleoperation: teleop mode before the daemon's stop ramp (the daemon's
    /// metrics count the same cycles).
    pub fn is_teleop(&self) -> bool {
        self.mode == "teleop" && self.safety != "shutting_down"
    }
}

pub fn read_cycles(path: &Path) -> Result<Vec<CycleRow>> {
    read_csv(path, |f| {
        Ok(CycleRow {
            mono_ns: f.parse(1)?,
            mode: f.text(2),
            safety: f.text(3),
            trocar: [f.parse(10)?, f.parse(11)?, f.parse(12)?],
            tip_error_m: f.parse(13)?,
            rcm_error_m: f.parse(14)?,
        })
    })
}

/// The true trocar at `mono_ns`, linearly interpolated between truth rows (None outside them).
pub fn truth_trocar_at(truth: &[TruthRow], mono_ns: u64) -> Option<[f64; 3]> {
    let i = truth.partition_point(|r| r.mono_ns <= mono_ns);
    if i == 0 || i >= truth.len() {
        return None;
    }
    let (a, b) = (&truth[i - 1], &truth[i]);
    let f = (mono_ns - a.mono_ns) as f64 / (b.mono_ns - a.mono_ns).max(1) as f64;
    Some(std::array::from_fn(|k| a.trocar[k] + (b.trocar[k] - a.trocar[k]) * f))
}

/// ‖trocar the daemon used − true trocar‖ (m) for every teleop cycle inside the truth record.
pub fn trocar_errors(cycles: &[CycleRow], truth: &[TruthRow]) -> Vec<f64> {
    cycles
        .iter()
        .filter(|c| c.is_teleop())
        .filter_map(|c| {
            let t = truth_trocar_at(truth, c.mono_ns)?;
            Some((0..3).map(|k| (c.trocar[k] - t[k]).powi(2)).sum::<f64>().sqrt())
        })
        .collect()
}

/// The numbers of one pipeline run (`summary.json`).
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub controller: String,
    pub transport: String,
    pub final_mode: String,
    pub teleop_s: f64,
    /// The teleop window in seconds since sim-robot's first truth row.
    pub teleop_window_s: Option<(f64, f64)>,
    /// Against the true (simulated) trocar, teleop window.
    pub rcm_true_mm: Stats,
    pub wall_force_n: Stats,
    pub nurse_force_max_n: f64,
    /// Tip distance from the published AR path (daemon).
    pub path_deviation_mm: Option<Stats>,
    /// ‖X_d − X‖ (daemon).
    pub tip_tracking_mm: Stats,
    /// RCM error against the trocar the daemon used (vision's estimate).
    pub rcm_used_mm: Stats,
    /// ‖trocar the daemon used (vision, extrapolated) − true trocar‖ over teleop (mm).
    pub trocar_estimate_error_mm: Stats,
    /// The same error with vision's respiratory model and with the constant-velocity model,
    /// side by side on this run's recorded inputs (`crate::prediction`; `None` without a
    /// replay log).
    pub trocar_prediction: Option<crate::prediction::Comparison>,
    /// The same on the teleop ticks with no hand on the arm (the breathing alone).
    pub trocar_prediction_without_push: Option<crate::prediction::Comparison>,
    /// Breathing motion of the true trocar in the window (peak to peak, mm).
    pub trocar_motion_mm: f64,
    pub latency_capture_to_torque_us: HistogramSummary,
    pub latency_capture_to_publish_us: HistogramSummary,
    pub latency_publish_to_tick_us: HistogramSummary,
    pub goals_met: bool,
    /// Safety events by reason.
    pub events: BTreeMap<String, u64>,
    /// `vision-stats.json`, read as the struct its writer (`trocar-vision`) wrote; None when
    /// vision wrote none (killed).
    pub vision: Option<trocar_vision::stats::RunStats>,
    pub loop_timing: HistogramSummary,
}

fn mm(s: &Stats) -> Stats {
    Stats {
        rmse: s.rmse * 1e3,
        max: s.max * 1e3,
        p95: s.p95 * 1e3,
        mean: s.mean * 1e3,
    }
}

fn read_json(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parse {}", path.display()))
}

/// Computes the summary of a finished run, with sim-robot's ground truth (`truth.csv`) and the
/// daemon's `cycles.csv`.
pub fn summarize(folder: &RunFolder, truth: &[TruthRow], cycles: &[CycleRow]) -> Result<Summary> {
    let metrics = RunMetrics::read(&folder.daemon_dir.join("metrics.json"))?;
    let teleop = &metrics.teleop;
    let window = teleop.mono_ns.map(|[a, b]| (a, b));
    let in_window: Vec<&TruthRow> = match window {
        Some((a, b)) => truth.iter().filter(|r| r.mono_ns >= a && r.mono_ns <= b).collect(),
        None => Vec::new(),
    };
    let rcm: Vec<f64> = in_window.iter().map(|r| r.rcm_error_m).collect();
    let force: Vec<f64> = in_window.iter().map(|r| r.wall_force_n).collect();
    let z = in_window.iter().map(|r| r.trocar[2]);
    let motion = z.clone().fold(f64::NEG_INFINITY, f64::max) - z.fold(f64::INFINITY, f64::min);
    let path_deviation_mm = teleop.path_deviation_m.as_ref().map(mm);
    let rcm_true_mm = mm(&Stats::of(&rcm));
    let wall_force_n = Stats::of(&force);
    let tip_ok = path_deviation_mm.as_ref().is_some_and(|p| p.rmse <= GOAL_TIP_RMSE_MM);
    let goals_met = !in_window.is_empty()
        && rcm_true_mm.rmse <= GOAL_RCM_RMSE_MM
        && rcm_true_mm.max <= GOAL_RCM_MAX_MM
        && tip_ok
        && wall_force_n.rmse <= GOAL_FORCE_RMS_N;
    let trocar_estimate_error_mm = mm(&Stats::of(&trocar_errors(cycles, truth)));
    // The recorded inputs, read once for both side-by-side scores (None without a replay log).
    let replay = crate::prediction::RunReplay::read(&folder.daemon_dir).ok();
    let latency = &metrics.timing.vision_latency;
    let vision_stats = folder.dir.join("vision-stats.json");
    let vision = match vision_stats.exists() {
        true => Some(
            serde_json::from_value(read_json(&vision_stats)?)
                .with_context(|| format!("read {}", vision_stats.display()))?,
        ),
        false => None,
    };
    Ok(Summary {
        controller: metrics.controller.to_string(),
        transport: format!("{:?}", folder.options.transport).to_lowercase(),
        final_mode: metrics.final_mode.clone(),
        teleop_s: teleop.duration_s,
        teleop_window_s: match (window, truth.first()) {
            (Some((a, b)), Some(first)) => Some((
                a.saturating_sub(first.mono_ns) as f64 * 1e-9,
                b.saturating_sub(first.mono_ns) as f64 * 1e-9,
            )),
            _ => None,
        },
        rcm_true_mm,
        wall_force_n,
        nurse_force_max_n: in_window.iter().map(|r| r.hand_force_n).fold(0.0, f64::max),
        path_deviation_mm,
        tip_tracking_mm: mm(&teleop.tip_error_m),
        rcm_used_mm: mm(&teleop.rcm_error_m),
        trocar_estimate_error_mm,
        trocar_prediction: replay.as_ref().map(|r| r.side_by_side(truth)),
        trocar_prediction_without_push: replay
            .as_ref()
            .map(|r| r.side_by_side_without_push(truth))
            .filter(|c| c.ticks > 0),
        trocar_motion_mm: if motion.is_finite() { motion * 1e3 } else { 0.0 },
        latency_capture_to_torque_us: latency.capture_to_torque_us,
        latency_capture_to_publish_us: latency.capture_to_publish_us,
        latency_publish_to_tick_us: latency.publish_to_tick_us,
        goals_met,
        vision,
        loop_timing: metrics.timing.compute_us,
        events: metrics.events,
    })
}

fn verdict(value: f64, goal: f64) -> &'static str {
    if value <= goal {
        "met"
    } else {
        "**not met**"
    }
}

fn lat_row(out: &mut String, name: &str, v: &HistogramSummary) {
    let _ = writeln!(
        out,
        "| {name} | {:.1} | {:.1} | {:.1} | {} |",
        v.p50_us / 1e3,
        v.p99_us / 1e3,
        v.max_us / 1e3,
        v.count
    );
}

/// Writes `summary.json`, `truth.png` and `report.md`; returns the summary.
pub fn write_report(folder: &RunFolder) -> Result<Summary> {
    let truth = read_truth(&folder.truth_csv)?;
    let cycles = read_cycles(&folder.daemon_dir.join("cycles.csv"))?;
    let s = summarize(folder, &truth, &cycles)?;
    let dir = &folder.dir;
    std::fs::write(dir.join("summary.json"), serde_json::to_string_pretty(&s)?)?;
    let t0 = truth.first().map_or(0, |r| r.mono_ns);
    let t = |r: &TruthRow| (r.mono_ns - t0) as f64 * 1e-9;
    let rcm: Vec<(f64, f64)> = truth.iter().map(|r| (t(r), r.rcm_error_m * 1e3)).collect();
    let force: Vec<(f64, f64)> = truth.iter().map(|r| (t(r), r.wall_force_n)).collect();
    let z0 = truth.first().map_or(0.0, |r| r.trocar[2]);
    let trocar_z: Vec<(f64, f64)> = truth.iter().map(|r| (t(r), (r.trocar[2] - z0) * 1e3)).collect();
    let hand: Vec<(f64, f64)> = truth.iter().map(|r| (t(r), r.hand_force_n)).collect();
    trocar_control::plots::write_stacked(
        &dir.join("truth.png"),
        &[
            (&rcm, "RCM error against the true trocar", "mm"),
            (&force, "wall force on the shaft", "N"),
            (&trocar_z, "true trocar height from its start (breathing)", "mm"),
            (&hand, "nurse's hand force on the elbow", "N"),
        ],
    )
    .map_err(|e| anyhow!("truth.png: {e}"))?;
    // The daemon's view over teleop (its binary links no plotting crate): from its cycles.csv,
    // on the same clock and time origin as truth.png. Before teleop there is no trocar to
    // measure an RCM error against.
    let teleop: Vec<&CycleRow> = cycles.iter().filter(|c| c.is_teleop()).collect();
    let tc = |c: &CycleRow| (c.mono_ns as f64 - t0 as f64) * 1e-9;
    let tip: Vec<(f64, f64)> = teleop.iter().map(|c| (tc(c), c.tip_error_m * 1e3)).collect();
    let rcm_used: Vec<(f64, f64)> = teleop.iter().map(|c| (tc(c), c.rcm_error_m * 1e3)).collect();
    let ranges = trocar_control::plots::write_stacked(
        &folder.daemon_dir.join("errors.png"),
        &[
            (&tip, "daemon: tip error ‖X_d − X‖", "mm"),
            (&rcm_used, "daemon: RCM error against the trocar it used", "mm"),
        ],
    )
    .map_err(|e| anyhow!("daemon/errors.png: {e}"))?;
    let mut plots = String::from("errors.png: x = time from sim-robot's start [s], as truth.png\n");
    for ((lo, hi), what) in ranges
        .iter()
        .zip(["top: tip error ‖X_d − X‖", "bottom: RCM error against the trocar used"])
    {
        let _ = writeln!(plots, "  {what}: y = [{lo:.4}, {hi:.4}] mm");
    }
    std::fs::write(folder.daemon_dir.join("plots.txt"), plots)?;

    let mut r = String::new();
    let o = &folder.options;
    let _ = writeln!(r, "# trocar pipeline run\n");
    let _ = writeln!(
        r,
        "Three processes on this machine: `sim-robot` (the simulated LWR4+ behind FRI on loopback, and the \
         breathing patient), the control daemon (`{}`), and the vision service watching a synthetic {:.0} fps \
         camera of the ArUco board on the breathing abdomen; vision → control over **{}**. The scripted operator \
         traces the AR task path vision publishes (002's `{}`); the daemon keeps the tool through the trocar \
         vision tracks. \
         Errors marked *true* are measured by the simulator against the true trocar, not the estimate.\n",
        s.controller,
        o.camera_fps,
        s.transport,
        o.task.name()
    );
    let _ = writeln!(
        r,
        "Teleop {:.1} s, final mode `{}`; true trocar breathing motion {:.1} mm peak to peak; nurse push up to {:.1} N.\n",
        s.teleop_s, s.final_mode, s.trocar_motion_mm, s.nurse_force_max_n
    );
    let _ = writeln!(r, "## Goals\n\n| metric | measured | goal | |\n|---|---|---|---|");
    let row = |r: &mut String, name: &str, v: f64, unit: &str, goal: f64| {
        let _ = writeln!(r, "| {name} | {v:.3} {unit} | ≤ {goal} {unit} | {} |", verdict(v, goal));
    };
    row(
        &mut r,
        "RCM error RMSE (true trocar)",
        s.rcm_true_mm.rmse,
        "mm",
        GOAL_RCM_RMSE_MM,
    );
    row(
        &mut r,
        "RCM error max (true trocar)",
        s.rcm_true_mm.max,
        "mm",
        GOAL_RCM_MAX_MM,
    );
    match &s.path_deviation_mm {
        Some(p) => row(
            &mut r,
            "tip deviation from the published path, RMSE",
            p.rmse,
            "mm",
            GOAL_TIP_RMSE_MM,
        ),
        None => {
            let _ = writeln!(
                r,
                "| tip deviation from the published path | no path received | ≤ 1 mm | **not met** |"
            );
        }
    }
    row(
        &mut r,
        "wall force RMS (true)",
        s.wall_force_n.rmse,
        "N",
        GOAL_FORCE_RMS_N,
    );
    let _ = writeln!(
        r,
        "\nThe trocar the daemon used (vision's estimate, extrapolated to the tick) against the true one: RMS \
         {:.3} mm, max {:.3} mm.",
        s.trocar_estimate_error_mm.rmse, s.trocar_estimate_error_mm.max
    );
    if let Some(p) = &s.trocar_prediction {
        let _ = writeln!(
            r,
            "\nSide by side on the same recorded inputs ({} teleop ticks, {:.0} % of them on vision's respiratory \
             model), RMS / p95 / max: {}.",
            p.ticks,
            p.model_share * 100.0,
            p.side_by_side_mm()
        );
    }
    if let Some(p) = &s.trocar_prediction_without_push {
        let _ = writeln!(
            r,
            "Without the nurse's push ({} teleop ticks with no hand on the arm: the breathing alone), RMS / p95 / \
             max: {}.",
            p.ticks,
            p.side_by_side_mm()
        );
    }
    let _ = writeln!(
        r,
        "\nAlso: tip tracking ‖X_d − X‖ RMSE {:.3} mm (max {:.3}); RCM error against the *estimated* trocar RMSE \
         {:.3} mm; tip path deviation max {}. All goals met: **{}**.\n",
        s.tip_tracking_mm.rmse,
        s.tip_tracking_mm.max,
        s.rcm_used_mm.rmse,
        s.path_deviation_mm
            .as_ref()
            .map_or("–".into(), |p| format!("{:.3} mm", p.max)),
        if s.goals_met { "yes" } else { "no" }
    );
    let _ = writeln!(
        r,
        "## Latency: camera capture → the torque that used it\n\nMeasured by the daemon on `CLOCK_MONOTONIC` \
         for every new estimate used in teleop (ms).\n\n| hop | p50 | p99 | max | n |\n|---|---|---|---|---|"
    );
    lat_row(&mut r, "capture → torque sent", &s.latency_capture_to_torque_us);
    lat_row(&mut r, "capture → published (vision)", &s.latency_capture_to_publish_us);
    lat_row(&mut r, "published → read by the loop", &s.latency_publish_to_tick_us);
    let c = &s.loop_timing;
    let events: Vec<String> = s.events.iter().map(|(k, v)| format!("`{k}` × {v}")).collect();
    let _ = writeln!(
        r,
        "\nControl loop compute p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs (sharing the cores with vision and the \
         simulator; no SCHED_FIFO in the demo). Safety events by reason: {}.\n",
        c.p50_us,
        c.p99_us,
        c.max_us,
        if events.is_empty() {
            "none".into()
        } else {
            events.join(", ")
        }
    );
    if let Some(v) = &s.vision {
        let (p, e) = (&v.processing_ms, v.trocar_error_mm.unwrap_or_default());
        let _ = writeln!(
            r,
            "Vision: {} frames at {:.1} fps, {} tracking, {} lost; capture → published p50 {:.1} ms, p99 {:.1} ms; \
             trocar estimate against the true trocar per frame p50 {:.3} mm, p95 {:.3} mm, max {:.3} mm.\n",
            v.frames, v.fps, v.tracking, v.lost, p.p50, p.p99, e.p50, e.p95, e.max
        );
    }
    let _ = writeln!(
        r,
        "## Figures\n\n![ground truth](truth.png)\n\n`truth.png`, from sim-robot's start: true RCM error, wall \
         force, true trocar height from its start, nurse hand force. Teleop ran from {} (before it, the simulated \
         KRC held the arm in monitor mode while the patient breathed).\n",
        s.teleop_window_s
            .map_or("–".to_string(), |(a, b)| format!("{a:.1} s to {b:.1} s"))
    );
    let _ = writeln!(
        r,
        "![daemon errors](daemon/errors.png)\n\n`daemon/errors.png`: the daemon's view over teleop (tip error, RCM \
         error against the estimate; axis ranges in `daemon/plots.txt`).\n"
    );
    if dir.join("vision/frame_strip.png").is_file() {
        let _ = writeln!(
            r,
            "![AR frames](vision/frame_strip.png)\n\n`vision/frame_strip.png`: overlay frames through the run (AR \
             path, tracked trocar, the tip's path from telemetry); the whole video is `vision/overlay.avi`.\n"
        );
    }
    let _ = writeln!(
        r,
        "## Files\n\n`daemon.toml`, `vision/vision.toml`, `transport.toml`, `scenario.toml` (what ran), \
         `daemon/` (the daemon's run folder: `log.mcap`, `metrics.json`, events), `truth.csv` (ground truth, \
         100 Hz), `sim-robot.json`, `vision-stats.json`, `*.stderr.log`, `summary.json`."
    );
    std::fs::write(dir.join("report.md"), r)?;
    Ok(s)
}
