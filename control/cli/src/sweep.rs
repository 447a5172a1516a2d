//! The robustness sweep, the CLI's half (the simulator's is `trocar_sim::sweep`): run every
//! (controller, situation) pair in parallel with rayon behind a progress bar, write `sweep.json`
//! and `sweep.png`; or split the same work into a plan of independent jobs for a distributed
//! engine (Ray, `scripts/sweep_ray.py`) and merge their results into the same `sweep.json`
//! (docs/simulator.md §Robustness sweep).

use anyhow::{bail, Context, Result};
use plotters::prelude::*;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;
use trocar_sim::sweep::{run_situation, GainSet, RunSummary, Situation, SweepReport};
use trocar_sim::Scenario;

/// What a sweep runs: written as `plan.json` by `--plan`, read by `--job` and `--merge`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub seed: u64,
    pub runs: u64,
    /// Name of the base scenario and its TOML text (a worker needs no scenario files).
    pub base_name: String,
    pub base_toml: String,
    pub controllers: Vec<GainSet>,
    /// Situations per job (the last job may have fewer).
    pub situations_per_job: u64,
}

impl Plan {
    /// The plan of `controllers` in `runs` situations of seed `seed` on the base scenario file
    /// `base` (its text goes into the plan).
    pub fn new(base: &Path, seed: u64, runs: u64, controllers: Vec<GainSet>, situations_per_job: u64) -> Result<Self> {
        let base_toml = std::fs::read_to_string(base).with_context(|| format!("base scenario {}", base.display()))?;
        Ok(Self {
            seed,
            runs,
            base_name: base
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
            base_toml,
            controllers,
            situations_per_job: situations_per_job.max(1),
        })
    }

    pub fn jobs(&self) -> u64 {
        self.runs.div_ceil(self.situations_per_job.max(1))
    }

    pub fn base(&self) -> Result<Scenario> {
        Scenario::from_toml_str(&self.base_toml, Path::new(".")).map_err(|e| anyhow::anyhow!("base scenario: {e}"))
    }

    /// The situation indices of job `job`.
    pub fn job_situations(&self, job: u64) -> std::ops::Range<u64> {
        let per = self.situations_per_job.max(1);
        (job * per).min(self.runs)..((job + 1) * per).min(self.runs)
    }

    /// Run `pairs` (controller, situation) on all cores; `tick` after each run.
    fn run_pairs(&self, pairs: &[(usize, u64)], tick: impl Fn() + Sync) -> Result<Vec<RunSummary>> {
        let base = self.base()?;
        pairs
            .par_iter()
            .map(|&(c, i)| {
                let r = run_situation(&base, &self.controllers[c], &Situation::draw(self.seed, i))
                    .map_err(anyhow::Error::from);
                tick();
                r
            })
            .collect()
    }

    fn pairs(&self, situations: std::ops::Range<u64>) -> Vec<(usize, u64)> {
        situations
            .flat_map(|i| (0..self.controllers.len()).map(move |c| (c, i)))
            .collect()
    }

    /// The whole sweep here, in parallel, with a progress bar on a terminal.
    pub fn run_local(&self, progress: bool) -> Result<SweepReport> {
        let pairs = self.pairs(0..self.runs);
        let bar = if progress {
            indicatif::ProgressBar::new(pairs.len() as u64)
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template("sweep [{bar:40}] {pos}/{len} runs, {elapsed} eta {eta}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        let results = self.run_pairs(&pairs, || bar.inc(1))?;
        bar.finish_and_clear();
        Ok(self.fold(results))
    }

    /// One job of the plan: every controller in the job's situations.
    pub fn run_job(&self, job: u64) -> Result<Vec<RunSummary>> {
        if job >= self.jobs() {
            bail!("job {job} is outside the plan's 0..{}", self.jobs());
        }
        self.run_pairs(&self.pairs(self.job_situations(job)), || {})
    }

    pub fn fold(&self, results: Vec<RunSummary>) -> SweepReport {
        SweepReport::fold(self.seed, self.runs, &self.base_name, &self.controllers, results)
    }

    /// Fold the results of every job found in `results_dir` (`job-<n>.json`); refuses a missing
    /// or duplicated run.
    pub fn merge(&self, results_dir: &Path) -> Result<SweepReport> {
        let mut all = Vec::new();
        for job in 0..self.jobs() {
            let path = results_dir.join(job_file(job));
            let text = std::fs::read_to_string(&path).with_context(|| format!("job {job}: {}", path.display()))?;
            let mut runs: Vec<RunSummary> =
                serde_json::from_str(&text).with_context(|| format!("job {job}: {}", path.display()))?;
            all.append(&mut runs);
        }
        let expected = self.runs as usize * self.controllers.len();
        let mut keys: Vec<(String, u64)> = all.iter().map(|r| (r.controller.clone(), r.situation)).collect();
        keys.sort();
        keys.dedup();
        if all.len() != expected || keys.len() != expected {
            bail!(
                "the jobs hold {} runs ({} distinct); the plan has {expected}",
                all.len(),
                keys.len()
            );
        }
        Ok(self.fold(all))
    }
}

/// File name of job `job`'s results.
pub fn job_file(job: u64) -> String {
    format!("job-{job:05}.json")
}

/// `sweep.json` and `sweep.png` into `dir`.
pub fn write_report(report: &SweepReport, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    std::fs::write(dir.join("sweep.json"), report.to_json()).with_context(|| format!("write {}", dir.display()))?;
    write_distributions(report, &dir.join("sweep.png"))
        .map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", dir.join("sweep.png").display()))
}

type Metric = (&'static str, &'static str, f64, fn(&RunSummary) -> f64);

/// The four distributions of the issue, one panel each: the empirical distribution (fraction of
/// runs at or below a value) per controller, with the divergence threshold where there is one.
const METRICS: [Metric; 4] = [
    ("tip error max", "mm", 1e3, |r| r.tip_error_max_m),
    ("RCM error max", "mm", 1e3, |r| r.rcm_error_max_m),
    ("wall force max", "N", 1.0, |r| r.wall_force_max_n),
    ("time outside the swivel band", "s", 1.0, |r| r.swivel_outside_band_s),
];

/// One colour per gain set of `reproduce`'s sweep (eight), so no two curves share one.
const COLOURS: [RGBColor; 8] = [
    RED,
    BLUE,
    BLACK,
    RGBColor(0, 150, 0),
    RGBColor(255, 140, 0),
    RGBColor(140, 0, 160),
    RGBColor(0, 170, 190),
    RGBColor(150, 90, 30),
];

fn ensure_font() {
    static FONT: std::sync::Once = std::sync::Once::new();
    FONT.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

fn write_distributions(report: &SweepReport, path: &Path) -> Result<(), Box<dyn std::error::Error>> {
    ensure_font();
    let root = BitMapBackend::new(path, (1200, 1000)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((2, 2));
    let legend: Vec<String> = report
        .controllers
        .iter()
        .map(|c| format!("{} ({}/{} divergent)", c.controller, c.divergent, c.runs))
        .collect();
    for ((name, unit, scale, f), area) in METRICS.iter().zip(&areas) {
        let per: Vec<Vec<f64>> = report
            .controllers
            .iter()
            .map(|c| {
                let mut v: Vec<f64> = report
                    .results
                    .iter()
                    .filter(|r| r.controller == c.controller)
                    .map(|r| (f(r) * scale).min(1e6))
                    .collect();
                v.sort_by(f64::total_cmp);
                v
            })
            .collect();
        let top = per.iter().flatten().copied().fold(0.0f64, f64::max);
        // All zero (e.g. no run left the swivel band): a unit axis, not a degenerate one.
        let hi = if top > 0.0 { top * 1.05 } else { 1.0 };
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .caption(format!("{name}: fraction of runs ≤ value"), ("sans-serif", 18))
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..hi, 0.0..1.02)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(format!("{name} [{unit}]"))
            .y_desc("fraction of runs")
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 14))
            .draw()?;
        for (k, v) in per.iter().enumerate() {
            let n = v.len().max(1) as f64;
            let points: Vec<(f64, f64)> = v.iter().enumerate().map(|(i, x)| (*x, (i + 1) as f64 / n)).collect();
            let colour = COLOURS[k % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(points, colour.stroke_width(1)))?
                .label(legend[k].clone())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], colour));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .position(SeriesLabelPosition::LowerRight)
            .draw()?;
    }
    root.present()?;
    Ok(())
}
