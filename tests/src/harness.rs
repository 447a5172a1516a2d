//! Helpers of the cross-process pipeline tests: the programs under test, a fresh run folder per
//! test, and the run's records (daemon cycles, simulator ground truth, metrics).
//!
//! Each test file is its own test binary with one test, so cargo runs them one after another:
//! each pipeline is three real-time processes and the CI machine has two cores.

pub use crate::programs;
pub use crate::report::{self, CycleRow, Summary, TruthRow};
pub use crate::{Pipeline, PipelineOptions, Programs, TransportChoice};
use std::path::{Path, PathBuf};

/// The programs built by this package (`CARGO_BIN_EXE_*` is only visible to the test crates).
#[macro_export]
macro_rules! programs {
    () => {
        $crate::harness::Programs {
            control: std::path::PathBuf::from(env!("CARGO_BIN_EXE_pipeline-control")),
            vision: std::path::PathBuf::from(env!("CARGO_BIN_EXE_pipeline-vision")),
        }
    };
}

/// Options for a test run in `<target tmp>/<name>`, with an iceoryx2 prefix of its own.
pub fn options(tmp: &str, name: &str, transport: TransportChoice, duration_s: f64) -> PipelineOptions {
    let mut o = PipelineOptions::new(Path::new(tmp).join(name), transport);
    o.duration_s = duration_s;
    o.iox_prefix = format!("trocar-test-{name}-{}", std::process::id());
    o
}

/// What a finished run left behind.
pub struct Finished {
    pub dir: PathBuf,
    pub summary: Summary,
    /// The daemon's metrics.json by key, as the pipeline tests index it (the report reads it
    /// typed, `trocar_daemon::metrics::RunMetrics`, first: a malformed file fails there).
    pub metrics: serde_json::Value,
    pub cycles: Vec<CycleRow>,
    pub truth: Vec<TruthRow>,
    pub events: Vec<serde_json::Value>,
}

impl Finished {
    pub fn read(folder: &crate::setup::RunFolder) -> anyhow::Result<Self> {
        let summary = report::write_report(folder)?;
        let metrics: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(folder.daemon_dir.join("metrics.json"))?)?;
        let events = std::fs::read_to_string(folder.daemon_dir.join("events.jsonl"))
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect();
        Ok(Finished {
            dir: folder.dir.clone(),
            summary,
            metrics,
            cycles: report::read_cycles(&folder.daemon_dir.join("cycles.csv"))?,
            truth: report::read_truth(&folder.truth_csv)?,
            events,
        })
    }

    /// Starts a pipeline with `options`, runs it to its end and reads what it left.
    pub fn run(options: &PipelineOptions, programs: Programs) -> anyhow::Result<Self> {
        let folder = Pipeline::start(options, programs)?.finish()?;
        Self::read(&folder)
    }

    /// Vision's clock exchange with the daemon (UDP runs), from its run statistics.
    pub fn clock_sync(&self) -> Option<trocar_vision::clock_client::ClockReport> {
        self.summary.vision.as_ref()?.clock_sync.clone()
    }

    /// Events with this reason (`events.jsonl`).
    pub fn events_of(&self, reason: &str) -> Vec<&serde_json::Value> {
        self.events.iter().filter(|e| e["reason"] == reason).collect()
    }

    /// A one-line account for assertion messages.
    pub fn brief(&self) -> String {
        format!(
            "run folder {}: final mode {}, events {:?}, RCM true {:.3}/{:.3} mm, path dev {:?}, trocar err {:.3} mm",
            self.dir.display(),
            self.summary.final_mode,
            self.summary.events,
            self.summary.rcm_true_mm.rmse,
            self.summary.rcm_true_mm.max,
            self.summary.path_deviation_mm.as_ref().map(|p| p.rmse),
            self.summary.trocar_estimate_error_mm.rmse
        )
    }

    /// The daemon's trocar height against the true one over the teleop cycles: (true
    /// peak-to-peak travel, regression slope daemon/true, correlation), for "the daemon's trocar
    /// follows the breathing" (slope 1 and correlation 1 when it does; 0 for a frozen trocar).
    pub fn breathing_followed(&self) -> (f64, f64, f64) {
        let pairs: Vec<(f64, f64)> = self
            .cycles
            .iter()
            .filter(|c| c.is_teleop())
            .filter_map(|c| Some((report::truth_trocar_at(&self.truth, c.mono_ns)?[2], c.trocar[2])))
            .collect();
        let ptp = |f: &dyn Fn(&(f64, f64)) -> f64| {
            let v: Vec<f64> = pairs.iter().map(f).collect();
            v.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - v.iter().cloned().fold(f64::INFINITY, f64::min)
        };
        let n = pairs.len().max(1) as f64;
        let (ma, mb) = pairs.iter().fold((0.0, 0.0), |(a, b), p| (a + p.0 / n, b + p.1 / n));
        let cov: f64 = pairs.iter().map(|p| (p.0 - ma) * (p.1 - mb)).sum();
        let va: f64 = pairs.iter().map(|p| (p.0 - ma).powi(2)).sum();
        let vb: f64 = pairs.iter().map(|p| (p.1 - mb).powi(2)).sum();
        (ptp(&|p| p.0), cov / va, cov / (va * vb).sqrt())
    }
}

/// Watches the daemon's telemetry (the test's own subscriber on the run's transport).
pub struct TelemetryWatch {
    sub: trocar_shared::Subscriber<trocar_shared::ControlTelemetry>,
    _transport: trocar_shared::Transport,
}

impl TelemetryWatch {
    /// iceoryx2 only (over UDP the vision process owns the telemetry port).
    pub fn new(config: &trocar_shared::Config) -> anyhow::Result<Self> {
        let transport = trocar_shared::Transport::new(config)?;
        Ok(TelemetryWatch {
            sub: transport.subscriber()?,
            _transport: transport,
        })
    }

    /// Polls telemetry until `pred` holds (Ok with the sample) or `timeout_s` passes (Err).
    pub fn until(
        &mut self,
        what: &str,
        timeout_s: f64,
        mut pred: impl FnMut(&trocar_shared::ControlTelemetry) -> bool,
    ) -> anyhow::Result<trocar_shared::ControlTelemetry> {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs_f64(timeout_s);
        let mut last = None;
        while std::time::Instant::now() < deadline {
            if let Some(t) = self.sub.receive()? {
                last = Some(*t);
                if pred(t) {
                    return Ok(*t);
                }
            }
            // Polling a condition with a deadline: telemetry arrives at 1 kHz.
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        anyhow::bail!(
            "no telemetry with {what} within {timeout_s} s (last: mode {:?}, safety {:?})",
            last.and_then(|t| t.mode()),
            last.and_then(|t| t.safety())
        )
    }
}
