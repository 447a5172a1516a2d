//! The non-RT writer thread: drains the log ring into the run folder — `log.mcap` (Foxglove JSON
//! schemas), `events.jsonl`, `blackbox-<n>.jsonl` — prints the stats lines, and keeps the
//! decimated cycles for `metrics.json` and the plots.

use super::blackbox::CycleRecord;
use super::log::{LogRecord, RegistrationRecord, StatsRecord};
use super::supervisor::SafetyEvent;
use anyhow::{Context, Result};
use serde_json::json;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// What the writer collected, for metrics.json and the plots.
#[derive(Debug, Default)]
pub struct WriterOutput {
    pub cycles: Vec<CycleRecord>,
    pub events: Vec<(SafetyEvent, u32)>,
    pub stats: Option<StatsRecord>,
    pub registrations: Vec<RegistrationRecord>,
    pub mode_changes: Vec<(f64, u32, u32)>,
    pub blackbox_dumps: u32,
}

const POSE_SCHEMA: &str = r#"{"title":"foxglove.PoseInFrame","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_id":{"type":"string"},"pose":{"type":"object","properties":{"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}"#;
const JOINT_SCHEMA: &str = r#"{"title":"trocar.JointState","type":"object","properties":{"time_s":{"type":"number"},"q":{"type":"array","items":{"type":"number"}},"qd":{"type":"array","items":{"type":"number"}},"tau_cmd":{"type":"array","items":{"type":"number"}},"tau_sent":{"type":"array","items":{"type":"number"}},"tau_measured":{"type":"array","items":{"type":"number"}}}}"#;
const ERRORS_SCHEMA: &str = r#"{"title":"trocar.Errors","type":"object","properties":{"time_s":{"type":"number"},"tip_error_m":{"type":"number"},"rcm_error_m":{"type":"number"},"swivel_rad":{"type":"number"},"mode":{"type":"string"},"safety":{"type":"string"}}}"#;
const EVENT_SCHEMA: &str = r#"{"title":"trocar.SafetyEvent","type":"object","properties":{"time_s":{"type":"number"},"reason":{"type":"string"},"reaction":{"type":"string"},"value":{"type":"number"},"limit":{"type":"number"},"joint":{"type":"integer"},"mode":{"type":"string"}}}"#;
const STATS_SCHEMA: &str = r#"{"title":"trocar.LoopStats","type":"object"}"#;

pub fn mode_name(code: u32) -> &'static str {
    use trocar_shared::Mode;
    match Mode::from_code(code) {
        Some(Mode::Monitor) => "monitor",
        Some(Mode::HandsOn) => "hands_on",
        Some(Mode::RegisterTrocar) => "register_trocar",
        Some(Mode::Teleop) => "teleop",
        Some(Mode::SafeStop) => "safe_stop",
        None => "unknown",
    }
}

pub fn safety_name(code: u32) -> &'static str {
    use trocar_shared::SafetyState as S;
    match S::from_code(code) {
        Some(S::Ok) => "ok",
        Some(S::Hold) => "hold",
        Some(S::FreezeTrocar) => "freeze_trocar",
        Some(S::GravityHold) => "gravity_hold",
        Some(S::Stopped) => "stopped",
        Some(S::ShuttingDown) => "shutting_down",
        None => "unknown",
    }
}

fn pose(time_s: f64, p: &[f64; 3]) -> serde_json::Value {
    json!({
        "timestamp": {"sec": time_s.floor() as i64, "nsec": ((time_s.fract()) * 1e9) as i64},
        "frame_id": "lwr_base",
        "pose": {"position": {"x": p[0], "y": p[1], "z": p[2]}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
    })
}

struct Mcap {
    writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, u16>,
    sequence: u32,
    t0_ns: u64,
}

impl Mcap {
    fn create(path: &Path) -> Result<Self> {
        let file = File::create(path).with_context(|| format!("create {}", path.display()))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .create(BufWriter::new(file))?;
        let mut channels = BTreeMap::new();
        let meta = BTreeMap::new();
        let pose_schema = writer.add_schema("foxglove.PoseInFrame", "jsonschema", POSE_SCHEMA.as_bytes())?;
        for topic in ["/tip", "/tip_desired", "/trocar"] {
            channels.insert(topic, writer.add_channel(pose_schema, topic, "json", &meta)?);
        }
        for (topic, name, schema) in [
            ("/joint_state", "trocar.JointState", JOINT_SCHEMA),
            ("/errors", "trocar.Errors", ERRORS_SCHEMA),
            ("/safety_events", "trocar.SafetyEvent", EVENT_SCHEMA),
            ("/blackbox", "trocar.JointState", JOINT_SCHEMA),
            ("/stats", "trocar.LoopStats", STATS_SCHEMA),
        ] {
            let id = writer.add_schema(name, "jsonschema", schema.as_bytes())?;
            channels.insert(topic, writer.add_channel(id, topic, "json", &meta)?);
        }
        Ok(Self {
            writer,
            channels,
            sequence: 0,
            t0_ns: trocar_shared::clock::realtime_ns(),
        })
    }

    fn write(&mut self, topic: &'static str, time_s: f64, value: &serde_json::Value) -> Result<()> {
        self.sequence += 1;
        let t = self.t0_ns + (time_s.max(0.0) * 1e9) as u64;
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[topic],
            sequence: self.sequence,
            log_time: t,
            publish_time: t,
        };
        self.writer
            .write_to_known_channel(&header, value.to_string().as_bytes())?;
        Ok(())
    }
}

fn joint_json(r: &CycleRecord) -> serde_json::Value {
    json!({"time_s": r.time_s, "q": r.q, "qd": r.qd, "tau_cmd": r.tau_cmd, "tau_sent": r.tau_sent, "tau_measured": r.tau_measured})
}

/// Drain `rx` until the producer is gone and the ring is empty.
pub fn run_writer(mut rx: rtrb::Consumer<LogRecord>, dir: PathBuf, mcap_enabled: bool) -> Result<WriterOutput> {
    let mut out = WriterOutput::default();
    let mut mcap = if mcap_enabled {
        Some(Mcap::create(&dir.join("log.mcap"))?)
    } else {
        None
    };
    let mut events = BufWriter::new(File::create(dir.join("events.jsonl"))?);
    let mut blackbox: Option<BufWriter<File>> = None;
    loop {
        let mut drained = 0;
        while let Ok(record) = rx.pop() {
            drained += 1;
            match record {
                LogRecord::Cycle(r) => {
                    if let Some(m) = mcap.as_mut() {
                        m.write("/joint_state", r.time_s, &joint_json(&r))?;
                        m.write("/tip", r.time_s, &pose(r.time_s, &r.tip_m))?;
                        m.write("/tip_desired", r.time_s, &pose(r.time_s, &r.tip_desired_m))?;
                        m.write("/trocar", r.time_s, &pose(r.time_s, &r.trocar_m))?;
                        m.write(
                            "/errors",
                            r.time_s,
                            &json!({"time_s": r.time_s, "tip_error_m": r.tip_error_m, "rcm_error_m": r.rcm_error_m,
                                    "swivel_rad": r.swivel_rad, "mode": mode_name(r.mode), "safety": safety_name(r.safety)}),
                        )?;
                    }
                    out.cycles.push(r);
                }
                LogRecord::Event { event, mode } => {
                    let mut v = serde_json::to_value(event)?;
                    v["mode"] = json!(mode_name(mode));
                    writeln!(events, "{v}")?;
                    events.flush()?;
                    eprintln!(
                        "safety: t={:.3}s {:?} → {:?} (value {:.4}, limit {:.4}, joint {})",
                        event.time_s, event.reason, event.reaction, event.value, event.limit, event.joint
                    );
                    if let Some(m) = mcap.as_mut() {
                        m.write("/safety_events", event.time_s, &v)?;
                    }
                    out.events.push((event, mode));
                }
                LogRecord::BlackBox { dump, record, last } => {
                    let file = match blackbox.as_mut() {
                        Some(f) => f,
                        None => blackbox.insert(BufWriter::new(File::create(
                            dir.join(format!("blackbox-{dump}.jsonl")),
                        )?)),
                    };
                    writeln!(file, "{}", serde_json::to_string(&record)?)?;
                    if let Some(m) = mcap.as_mut() {
                        m.write("/blackbox", record.time_s, &joint_json(&record))?;
                    }
                    if last {
                        file.flush()?;
                        blackbox = None;
                        out.blackbox_dumps = out.blackbox_dumps.max(dump);
                        eprintln!("safety: black box dump {dump} written");
                    }
                }
                LogRecord::Stats(s) => {
                    eprintln!(
                        "stats: t={:.1}s ticks={} compute p50/p99/max={:.1}/{:.1}/{:.1} µs wake-up p99/max={:.1}/{:.1} µs missed={} lost={} rejected={} log-dropped={}",
                        s.time_s, s.ticks, s.compute_p50_us, s.compute_p99_us, s.compute_max_us, s.wakeup_p99_us,
                        s.wakeup_max_us, s.missed_deadlines, s.packets_lost, s.datagrams_rejected, s.log_dropped
                    );
                    if let Some(m) = mcap.as_mut() {
                        m.write("/stats", s.time_s, &serde_json::to_value(s)?)?;
                    }
                    out.stats = Some(s);
                }
                LogRecord::Registration(r) => {
                    eprintln!(
                        "registration: {} trocar {:?} residual {:.2} mm, {} inliers of {}, spread {:.1}°",
                        if r.accepted { "accepted" } else { "refused" },
                        r.trocar_m,
                        r.residual_rms_mm,
                        r.inliers,
                        r.lines,
                        r.spread_deg
                    );
                    out.registrations.push(r);
                }
                LogRecord::ModeChange { time_s, from, to } => {
                    eprintln!("mode: t={time_s:.3}s {} → {}", mode_name(from), mode_name(to));
                    out.mode_changes.push((time_s, from, to));
                }
            }
        }
        if drained == 0 {
            if rx.is_abandoned() && rx.is_empty() {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    events.flush()?;
    if let Some(mut m) = mcap {
        m.writer.finish()?;
    }
    Ok(out)
}
