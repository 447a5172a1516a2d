//! `metrics.json`, the record a run leaves in its folder: one typed struct, written by `run.rs`
//! and read by the pipeline's report (`tests/src/report.rs`), so writer and readers share every
//! field name and shape. Its parts are the types the daemon measures with (`TickCounters`,
//! `HistogramSummary`, `StatsRecord`, …); the sections below are only those that have no type
//! of their own elsewhere.

use crate::config::Backend;
use crate::log::{RegistrationRecord, StatsRecord};
use crate::rt::RtReport;
use crate::stats::HistogramSummary;
use crate::supervisor::SafetyEvent;
use crate::tick::TickCounters;
use crate::writer::WriteReport;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use trocar_controllers::ControllerName;
use trocar_sim::metrics::Stats;

/// The whole of `metrics.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunMetrics {
    pub controller: ControllerName,
    pub backend: Backend,
    pub wall_time_s: f64,
    /// The mode the loop ended in (`writer::mode_name`).
    pub final_mode: String,
    pub teleop: TeleopMetrics,
    #[serde(rename = "loop")]
    pub timing: LoopMetrics,
    pub torque: TorqueMetrics,
    pub link: TickCounters,
    /// Events by reason and by reaction (snake_case names, as in events.jsonl).
    pub events: BTreeMap<String, u64>,
    pub reactions: BTreeMap<String, u64>,
    /// The first events of the run whole (`writer::FIRST_EVENTS`; the rest are only counted).
    pub first_events: Vec<LoggedEvent>,
    pub registrations: Vec<RegistrationRecord>,
    pub blackbox_dumps: u32,
    /// Log records the loop dropped (ring full).
    pub log_dropped: u64,
    pub log_write: WriteReport,
    /// Rows of cycles.csv.
    pub logged_cycles: u64,
    /// The last stats line (`None` only if the writer never received one).
    pub stats: Option<StatsRecord>,
    pub rt: RtReport,
    /// `None` when the run had no transport (`run.transport = false`).
    pub transport_drops: Option<TransportDrops>,
    /// `None` when the run recorded no inputs (`run.record_inputs = false`).
    pub replay: Option<ReplayMetrics>,
    pub run_dir: String,
}

/// `teleop`: the teleoperation cycles (teleop mode before the stop ramp), from the logged ones.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TeleopMetrics {
    /// From the first to the last teleop cycle (0 without teleop).
    pub duration_s: f64,
    /// CLOCK_MONOTONIC of the first and the last teleop cycle (`None` without teleop): the
    /// window other processes' records are cut to.
    pub mono_ns: Option<[u64; 2]>,
    pub tip_error_m: Stats,
    pub rcm_error_m: Stats,
    /// `None` when no cycle followed a vision path.
    pub path_deviation_m: Option<Stats>,
}

/// `loop`: the loop's own timing.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopMetrics {
    pub compute_us: HistogramSummary,
    pub wakeup_jitter_us: HistogramSummary,
    pub missed_deadlines: u64,
    pub ticks: u64,
    pub vision_latency: VisionLatencyMetrics,
}

/// `loop.vision_latency`: capture → torque of the vision estimates used, by hop.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VisionLatencyMetrics {
    pub capture_to_torque_us: HistogramSummary,
    pub capture_to_publish_us: HistogramSummary,
    pub publish_to_tick_us: HistogramSummary,
    /// Estimates stamped ahead of this clock (a wrong clock offset): not counted above.
    pub future_stamps: u64,
    /// Estimates used in teleop whose stamps vision could not translate to this clock (no
    /// usable clock offset): not counted above, and not predicted.
    #[serde(default)]
    pub unsynchronised: u64,
}

/// `torque`: what the torque shaper saw.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TorqueMetrics {
    pub peak_abs_nm: f64,
    pub peak_step_nm: f64,
    pub rate_limit_step_nm: f64,
}

/// A safety event with the mode it happened in: a line of events.jsonl, an entry of
/// `first_events`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct LoggedEvent {
    #[serde(flatten)]
    pub event: SafetyEvent,
    /// `writer::mode_name`.
    pub mode: String,
}

/// `transport_drops`: messages each subscriber dropped, by drop reason
/// (`trocar_shared::drops::DropReason::name`; only reasons that happened).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransportDrops {
    pub trocar_estimate: BTreeMap<String, u64>,
    pub task_path: BTreeMap<String, u64>,
    pub master_state: BTreeMap<String, u64>,
    pub command: BTreeMap<String, u64>,
}

/// `replay`: the replay log (`inputs.bin`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayMetrics {
    pub file: String,
    pub records: u64,
    /// Records the loop dropped (ring full): a replay then stops at the first gap.
    pub dropped: u64,
    pub write_errors: u64,
}

impl RunMetrics {
    /// Parse `metrics.json`; an error names the JSON path of the value it is about, as in
    /// "loop.compute_us: missing field `p99_us` at line 20 column 5".
    pub fn from_json(text: &str) -> Result<Self> {
        serde_json::from_str(text).map_err(|e| {
            // serde_json reports a line and a column only: find the path they point into.
            let line_start: usize = text
                .split_inclusive('\n')
                .take(e.line().saturating_sub(1))
                .map(str::len)
                .sum();
            let path = json_path_at(text, line_start + e.column());
            anyhow::anyhow!("{}: {e}", if path.is_empty() { "(top level)" } else { &path })
        })
    }

    /// Read and parse a run's `metrics.json`; an error names the file and the JSON path.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
        Self::from_json(&text).with_context(|| path.display().to_string())
    }
}

/// The path (`loop.compute_us`, `first_events[2].mode`) of the value being read just before
/// byte `at` of JSON `text`.
fn json_path_at(text: &str, at: usize) -> String {
    enum Level<'a> {
        /// The current key, and whether the next string is a key.
        Object(&'a str, bool),
        Array(usize),
    }
    let bytes = text.as_bytes();
    let end = at.min(bytes.len());
    let mut stack = Vec::new();
    let mut i = 0;
    while i < end {
        match bytes[i] {
            b'"' => {
                let start = i + 1;
                i = start;
                while i < bytes.len() && bytes[i] != b'"' {
                    i += if bytes[i] == b'\\' { 2 } else { 1 };
                }
                if let Some(Level::Object(key, want_key @ true)) = stack.last_mut() {
                    *key = text.get(start..i).unwrap_or("?");
                    *want_key = false;
                }
            }
            b'{' => stack.push(Level::Object("", true)),
            b'[' => stack.push(Level::Array(0)),
            b'}' | b']' => {
                stack.pop();
            }
            b',' => match stack.last_mut() {
                Some(Level::Object(_, want_key)) => *want_key = true,
                Some(Level::Array(n)) => *n += 1,
                None => {}
            },
            _ => {}
        }
        i += 1;
    }
    let mut path = String::new();
    for level in &stack {
        match level {
            Level::Object(_, true) => break, // between entries: the object itself
            Level::Object(key, false) if path.is_empty() => path.push_str(key),
            Level::Object(key, false) => {
                path.push('.');
                path.push_str(key);
            }
            Level::Array(n) => path.push_str(&format!("[{n}]")),
        }
    }
    path
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervisor::{Reaction, Reason};
    use crate::DaemonConfig;
    use serde_json::Value;

    fn stats(x: f64) -> Stats {
        Stats {
            rmse: x,
            max: 3.0 * x,
            p95: 2.0 * x,
            mean: 0.5 * x,
        }
    }

    fn histogram(n: u64) -> HistogramSummary {
        HistogramSummary {
            count: n,
            mean_us: 12.5,
            p50_us: 11.0,
            p99_us: 40.0,
            p999_us: 90.0,
            max_us: 1234.567,
        }
    }

    /// Every optional part present, with the NaNs a faulty run writes as `null`.
    fn full_record() -> RunMetrics {
        let drops = |reason: &str, n| BTreeMap::from([(reason.to_string(), n)]);
        RunMetrics {
            controller: ControllerName::Ihrcc,
            backend: Backend::Fri,
            wall_time_s: 12.345678,
            final_mode: "safe_stop".into(),
            teleop: TeleopMetrics {
                duration_s: 9.5,
                mono_ns: Some([1_000_000_123, 10_500_000_456]),
                tip_error_m: stats(1e-4),
                rcm_error_m: stats(2e-4),
                path_deviation_m: Some(stats(3e-4)),
            },
            timing: LoopMetrics {
                compute_us: histogram(9500),
                wakeup_jitter_us: histogram(9501),
                missed_deadlines: 2,
                ticks: 9500,
                vision_latency: VisionLatencyMetrics {
                    capture_to_torque_us: histogram(300),
                    capture_to_publish_us: histogram(301),
                    publish_to_tick_us: histogram(302),
                    future_stamps: 1,
                    unsynchronised: 303,
                },
            },
            torque: TorqueMetrics {
                peak_abs_nm: 42.0,
                peak_step_nm: 0.75,
                rate_limit_step_nm: 1.0,
            },
            link: TickCounters {
                packets_lost: 3,
                gravity_mismatch_max_nm: 0.25,
                ..TickCounters::default()
            },
            events: BTreeMap::from([("non_finite_state".into(), 1)]),
            reactions: BTreeMap::from([("gravity_comp_hold".into(), 1)]),
            first_events: vec![LoggedEvent {
                event: SafetyEvent {
                    time_s: 1.5,
                    reason: Reason::NonFiniteState,
                    reaction: Reaction::GravityCompHold,
                    value: f64::NAN,
                    limit: 0.0,
                    joint: -1,
                },
                mode: "teleop".into(),
            }],
            registrations: vec![RegistrationRecord {
                time_s: 0.6,
                accepted: false,
                lines: 3,
                trocar_m: [0.0; 3],
                residual_rms_mm: f64::NAN,
                inliers: 0,
                spread_deg: f64::NAN,
            }],
            blackbox_dumps: 1,
            log_dropped: 4,
            log_write: WriteReport {
                errors: 1,
                last_error: Some("log.mcap: File too large".into()),
                mcap_segments: 2,
                ..WriteReport::default()
            },
            logged_cycles: 950,
            stats: Some(StatsRecord {
                ticks: 9500,
                krc_latency_ms: f64::NAN,
                ..StatsRecord::default()
            }),
            rt: RtReport {
                fifo_priority: Some(80),
                memory_locked: true,
                cpu: Some(1),
                warnings: vec!["rt.cpu: …".into()],
            },
            transport_drops: Some(TransportDrops {
                trocar_estimate: drops("bad_tag", 5),
                ..TransportDrops::default()
            }),
            replay: Some(ReplayMetrics {
                file: "inputs.bin".into(),
                records: 9600,
                dropped: 0,
                write_errors: 0,
            }),
            run_dir: "runs/daemon-2".into(),
        }
    }

    /// The JSON of `text` and of what `RunMetrics` read from it are the same: no key is left
    /// out or renamed on either side. (JSON, not `RunMetrics`, compared: NaN ≠ NaN.)
    fn assert_reads_whole(text: &str) -> RunMetrics {
        let read = RunMetrics::from_json(text).unwrap();
        let file: Value = serde_json::from_str(text).unwrap();
        assert_eq!(serde_json::to_value(&read).unwrap(), file);
        read
    }

    #[test]
    fn a_record_round_trips_through_json_nans_included() {
        let record = full_record();
        let text = serde_json::to_string_pretty(&record).unwrap();
        let read = assert_reads_whole(&text);
        assert!(read.first_events[0].event.value.is_nan());
        assert!(read.registrations[0].residual_rms_mm.is_nan());
        // Without the NaNs the records themselves are equal.
        let finite = |mut r: RunMetrics| {
            r.first_events[0].event.value = 0.0;
            r.registrations[0].residual_rms_mm = 0.0;
            r.registrations[0].spread_deg = 0.0;
            r.stats.as_mut().unwrap().krc_latency_ms = 0.0;
            r
        };
        assert_eq!(finite(read), finite(record));
        // The sections that are JSON `null` when absent.
        let mut empty = full_record();
        empty.teleop.mono_ns = None;
        empty.teleop.path_deviation_m = None;
        empty.stats = None;
        empty.transport_drops = None;
        empty.replay = None;
        let text = serde_json::to_string(&empty).unwrap();
        for key in ["\"mono_ns\":null", "\"path_deviation_m\":null", "\"replay\":null"] {
            assert!(text.contains(key), "{key} in {text}");
        }
        assert_reads_whole(&text);
    }

    #[test]
    fn a_read_error_names_the_json_path() {
        let error = |edit: fn(&mut Value)| {
            let mut v = serde_json::to_value(full_record()).unwrap();
            edit(&mut v);
            let text = serde_json::to_string_pretty(&v).unwrap();
            format!("{:#}", RunMetrics::from_json(&text).unwrap_err())
        };
        let e = error(|v| drop(v["loop"]["compute_us"].as_object_mut().unwrap().remove("p99_us")));
        assert!(e.starts_with("loop.compute_us: missing field `p99_us`"), "{e}");
        let e = error(|v| v["loop"]["ticks"] = (-1).into());
        assert!(e.starts_with("loop.ticks: invalid value"), "{e}");
        let e = error(|v| v["registrations"][0]["inliers"] = "none".into());
        assert!(e.starts_with("registrations[0].inliers: invalid type"), "{e}");
        let e = error(|v| drop(v.as_object_mut().unwrap().remove("run_dir")));
        assert!(e.starts_with("(top level): missing field `run_dir`"), "{e}");
    }

    #[test]
    fn the_metrics_json_of_a_real_run_reads_whole() {
        let dir = std::env::temp_dir().join(format!("trocar-metrics-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut config = DaemonConfig::in_process_teleop();
        config.robot.scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/001_teleop.toml");
        config.run.dir = dir.join("run");
        config.run.duration_s = Some(0.5);
        let summary = crate::run_daemon(&config, |_| {}).unwrap();
        let path = summary.dir.join("metrics.json");
        let read = assert_reads_whole(&std::fs::read_to_string(&path).unwrap());
        // What the run returned is what it wrote (the reader may differ in the last bit of a
        // float: serde_json parses without `float_roundtrip`), and it ran teleop.
        assert_eq!(serde_json::to_value(&summary.record).unwrap(), summary.metrics);
        assert_eq!(read.logged_cycles, summary.record.logged_cycles);
        assert_eq!(read.final_mode, "teleop");
        assert!(read.teleop.mono_ns.is_some() && read.timing.ticks > 100, "{read:?}");
        assert!(read.replay.is_some_and(|r| r.records > 100));
        assert_eq!(RunMetrics::read(&path).unwrap().run_dir, read.run_dir);
        let missing = RunMetrics::read(&dir.join("nothing.json")).unwrap_err();
        assert!(format!("{missing:#}").contains("nothing.json"), "{missing:#}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
