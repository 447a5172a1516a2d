//! The non-RT writer thread: drains the log ring into the run folder as the records arrive —
//! `log.mcap` (Foxglove's standard schemas and typed JSON records: `channels`, `scene`,
//! `trocar_recording`; also served live with `run.live`), `events.jsonl`, `blackbox-<n>.jsonl`, `cycles.csv` (the
//! logged cycles, streamed) — prints the stats lines, and accumulates what `metrics.json` needs
//! in constant memory (no per-cycle record is kept).
//!
//! Records that survive (docs/operations.md § Records):
//! - event lines and black-box records reach the kernel every batch (what the ring held when
//!   the writer woke, every ≤ 2 ms): a daemon killed right after a stop leaves them on disk;
//! - every [`SYNC_EVERY`] the current MCAP chunk is finished and `log.mcap`, `events.jsonl`,
//!   `cycles.csv` (and an open black box) are fsynced: a killed daemon, or a power loss, leaves
//!   an MCAP readable to within about a second (no footer: read it tolerating the end magic);
//! - a write error never ends the thread. The record is dropped and counted and later writes
//!   are tried again: a line file keeps what it could not write in its buffer and retries it;
//!   an MCAP file that failed is left as it is (readable up to its last finished chunk) and the
//!   log goes on in `log-2.mcap`, `log-3.mcap`, … opened after 1 s, doubling up to 60 s while
//!   opening fails. While any file is failing the loop sees it ([`WriteHealth`]) and raises
//!   `log_write_failed`. Stderr is written the same way (an error there is ignored, never a panic).

use super::blackbox::CycleRecord;
use super::channels::{self, CycleErrors, JointStates, RobotDescription};
use super::log::{LogRecord, RegistrationRecord, StatsRecord, WriteHealth};
use super::metrics::LoggedEvent;
use super::scene::RobotScene;
use super::stats::TeleopStats;
use super::supervisor::Reaction;
use anyhow::{Context, Result};
use foxglove::messages::{log::Level, Log, Timestamp};
use serde_json::json;
use std::collections::BTreeMap;
use std::fmt::Display;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
use trocar_recording::{Recording, RecordingInfo, RunClock};

/// How often the MCAP chunk is finished and the files are fsynced.
pub const SYNC_EVERY: Duration = Duration::from_secs(1);
/// Events kept whole for metrics.json's `first_events` (the rest are counted).
const FIRST_EVENTS: usize = 20;

/// A line on stderr that never panics (a full disk may hold the journal file too).
macro_rules! note {
    ($($arg:tt)*) => {{
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

/// Transforms and the scene are published at most this often (s): 50 Hz is smooth in the 3D
/// panel, and the 1 kHz loop's log rate would only make the recording bigger.
const SCENE_PERIOD_S: f64 = 0.02;

/// What the recording and the live view get besides the run folder's files.
#[derive(Default)]
pub struct WriterSetup {
    /// Write `log.mcap`.
    pub mcap: bool,
    /// Serve the messages live (Foxglove WebSocket) on this address.
    pub live: Option<SocketAddr>,
    /// The robot drawn from its URDF (transforms, poses, scene); without it the recording has
    /// joint states, errors, events and statistics only.
    pub scene: Option<RobotScene>,
    /// MCAP metadata and attachments.
    pub info: RecordingInfo,
}

impl WriterSetup {
    /// Only the MCAP log (or nothing), without the robot's scene.
    pub fn mcap_only(mcap: bool) -> Self {
        Self {
            mcap,
            ..Self::default()
        }
    }
}

/// What the writer collected, for metrics.json: constant size but for the registrations and
/// mode changes (one per operator action or stop).
#[derive(Debug, Default)]
pub struct WriterOutput {
    pub teleop: TeleopStats,
    /// Logged cycles (rows of cycles.csv).
    pub cycles: u64,
    /// Events by reason and by reaction (snake_case names, as in events.jsonl).
    pub events_by_reason: BTreeMap<String, u64>,
    pub events_by_reaction: BTreeMap<String, u64>,
    /// The first 20 events with the mode they happened in.
    pub first_events: Vec<LoggedEvent>,
    pub stats: Option<StatsRecord>,
    pub registrations: Vec<RegistrationRecord>,
    pub mode_changes: Vec<(f64, u32, u32)>,
    pub blackbox_dumps: u32,
    pub io: WriteReport,
}

/// How the writing went (`metrics.json` `log_write`).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WriteReport {
    /// Failed writes, flushes and fsyncs.
    pub errors: u64,
    /// Records (or MCAP messages) that could not be written.
    pub dropped_records: u64,
    pub last_error: Option<String>,
    /// MCAP files written (1: `log.mcap` only).
    pub mcap_segments: u32,
    /// The periodic chunk finish + fsync: how many, and its cost on the writer thread.
    pub syncs: u64,
    pub sync_mean_ms: f64,
    pub sync_max_ms: f64,
}

/// A writer thread's error bookkeeping: counts, the shared [`WriteHealth`], a throttled note.
pub(crate) struct WriteErrors {
    pub shared: Arc<WriteHealth>,
    pub report: WriteReport,
    last_note: Option<Instant>,
}

impl WriteErrors {
    pub fn new(shared: Arc<WriteHealth>) -> Self {
        Self {
            shared,
            report: WriteReport::default(),
            last_note: None,
        }
    }

    /// A write to `path` failed: count it and say so on stderr (at most once per second).
    pub fn failed(&mut self, path: &Path, e: &dyn Display) {
        self.report.errors += 1;
        self.shared.count_error();
        let text = format!("{}: {e}", path.display());
        if self.last_note.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
            self.last_note = Some(Instant::now());
            note!(
                "log: write {text} ({} write errors so far): records are dropped and later writes retried",
                self.report.errors
            );
        }
        self.report.last_error = Some(text);
    }
}

impl trocar_recording::ErrorSink for WriteErrors {
    fn failed(&mut self, path: &Path, error: &dyn Display) {
        WriteErrors::failed(self, path, error);
    }
    fn dropped(&mut self) {
        self.report.dropped_records += 1;
    }
}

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

/// A line-oriented file (`events.jsonl`, `cycles.csv`, a black box): whole lines into a
/// buffer, so a failed write drops a line whole and the buffered bytes are retried in order.
struct LineFile {
    path: PathBuf,
    out: BufWriter<File>,
    /// The last write or flush failed.
    failed: bool,
    /// Lines written since the last flush.
    dirty: bool,
}

impl LineFile {
    fn create(path: PathBuf) -> std::io::Result<Self> {
        Ok(Self {
            out: BufWriter::new(File::create(&path)?),
            path,
            failed: false,
            dirty: false,
        })
    }

    /// `line` must end with its newline.
    fn line(&mut self, line: &str, errors: &mut WriteErrors) {
        self.dirty = true;
        if let Err(e) = self.out.write_all(line.as_bytes()) {
            self.failed = true;
            errors.report.dropped_records += 1;
            errors.failed(&self.path, &e);
        }
    }

    /// To the kernel, if anything was written or is waiting for a retry.
    fn flush(&mut self, errors: &mut WriteErrors) {
        if !(self.dirty || self.failed) {
            return;
        }
        self.dirty = false;
        match self.out.flush() {
            Ok(()) => self.failed = false,
            Err(e) => {
                self.failed = true;
                errors.failed(&self.path, &e);
            }
        }
    }

    /// Flush, then fsync.
    fn sync(&mut self, errors: &mut WriteErrors) {
        self.flush(errors);
        if self.failed {
            return;
        }
        if let Err(e) = self.out.get_ref().sync_data() {
            self.failed = true;
            errors.failed(&self.path, &e);
        }
    }
}

/// The header of `cycles.csv`.
pub const CYCLES_CSV_HEADER: &str =
    "time_s,mono_ns,mode,safety,tip_x,tip_y,tip_z,tip_desired_x,tip_desired_y,tip_desired_z,\
trocar_x,trocar_y,trocar_z,tip_error_m,rcm_error_m,path_deviation_m,swivel_rad\n";

/// One row of `cycles.csv` (the logged cycles, every `run.log_every`-th; `mono_ns` is
/// CLOCK_MONOTONIC, to align with other processes' records), with its newline.
pub fn cycle_row(c: &CycleRecord) -> String {
    let v = |a: &[f64; 3]| format!("{:.7},{:.7},{:.7}", a[0], a[1], a[2]);
    format!(
        "{:.4},{},{},{},{},{},{},{:.8},{:.8},{:.8},{:.6}\n",
        c.time_s,
        c.mono_ns,
        mode_name(c.mode),
        safety_name(c.safety),
        v(&c.tip_m),
        v(&c.tip_desired_m),
        v(&c.trocar_m),
        c.tip_error_m,
        c.rcm_error_m,
        c.path_deviation_m,
        c.swivel_rad
    )
}

/// The writer thread's state.
pub struct Writer {
    dir: PathBuf,
    recording: Recording,
    clock: RunClock,
    scene: Option<RobotScene>,
    joint_names: Vec<String>,
    next_scene_s: f64,
    events: LineFile,
    cycles: LineFile,
    /// The black box being written: (dump number, its file); `None` between dumps (or while
    /// its file cannot be created).
    blackbox: Option<(u32, LineFile)>,
    errors: WriteErrors,
    out: WriterOutput,
    next_sync: Instant,
    sync_total: Duration,
}

impl Writer {
    /// Create the run folder's log files; an error here refuses the start (it names the file).
    pub fn create(dir: &Path, setup: WriterSetup, health: Arc<WriteHealth>) -> Result<Self> {
        let line_file = |name: &str| {
            let path = dir.join(name);
            LineFile::create(path.clone()).with_context(|| format!("create {}", path.display()))
        };
        let mut errors = WriteErrors::new(health);
        let mut cycles = line_file("cycles.csv")?;
        cycles.line(CYCLES_CSV_HEADER, &mut errors);
        let clock = RunClock::starting_now();
        let mcap = dir.join("log.mcap");
        let mut recording = Recording::create(
            setup.mcap.then_some(mcap.as_path()),
            setup.live,
            "trocar-daemon",
            setup.info,
        )?;
        let joint_names = match &setup.scene {
            Some(scene) => {
                let description = RobotDescription {
                    data: scene.urdf.clone(),
                };
                recording.publish(channels::ROBOT_DESCRIPTION, &description, clock.ns(0.0), &mut errors);
                scene.joint_names()
            }
            None => (1..=7).map(|k| format!("joint_{k}")).collect(),
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            recording,
            clock,
            scene: setup.scene,
            joint_names,
            next_scene_s: 0.0,
            events: line_file("events.jsonl")?,
            cycles,
            blackbox: None,
            errors,
            out: WriterOutput::default(),
            next_sync: Instant::now() + SYNC_EVERY,
            sync_total: Duration::ZERO,
        })
    }

    /// Drain `rx` until the loop is gone and the ring is empty, then finish the files. Write
    /// errors are counted, never fatal.
    pub fn run(mut self, mut rx: rtrb::Consumer<LogRecord>) -> WriterOutput {
        loop {
            let mut drained = 0;
            while let Ok(record) = rx.pop() {
                drained += 1;
                self.record(record);
            }
            if drained > 0 {
                // Events and black boxes to the kernel now: they must survive a kill.
                self.events.flush(&mut self.errors);
                if let Some((_, f)) = self.blackbox.as_mut() {
                    f.flush(&mut self.errors);
                }
            }
            if Instant::now() >= self.next_sync {
                self.sync();
            }
            self.publish_health();
            if drained == 0 {
                if rx.is_abandoned() && rx.is_empty() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        self.finish()
    }

    /// The live server's address, if it runs.
    pub fn live_url(&self) -> Option<String> {
        self.recording.live_url()
    }

    fn publish<M: foxglove::Encode>(&mut self, topic: &'static str, time_s: f64, message: &M) {
        let t = self.clock.ns(time_s);
        self.recording.publish(topic, message, t, &mut self.errors);
    }

    fn log_line(&mut self, time_s: f64, level: Level, name: &str, message: String) {
        let log = Log {
            timestamp: Some(self.clock.stamp(time_s)),
            level: level as i32,
            message,
            name: name.into(),
            file: String::new(),
            line: 0,
        };
        self.publish(channels::LOG, time_s, &log);
    }

    fn joint_states(&self, r: &CycleRecord, stamp: Timestamp) -> JointStates {
        JointStates {
            timestamp: stamp.into(),
            time_s: r.time_s,
            name: self.joint_names.clone(),
            position: r.q.to_vec(),
            velocity: r.qd.to_vec(),
            effort: r.tau_measured.to_vec(),
            effort_commanded: r.tau_cmd.to_vec(),
            effort_sent: r.tau_sent.to_vec(),
            effort_external: r.tau_ext_nm.to_vec(),
        }
    }

    /// Every channel of one logged cycle.
    fn publish_cycle(&mut self, r: &CycleRecord) {
        let stamp = self.clock.stamp(r.time_s);
        let joints = self.joint_states(r, stamp);
        self.publish(channels::JOINT_STATES, r.time_s, &joints);
        let out = self.scene.as_mut().map(|scene| scene.cycle(r, stamp));
        let errors = CycleErrors {
            timestamp: stamp.into(),
            time_s: r.time_s,
            tip_error_m: r.tip_error_m,
            rcm_error_m: r.rcm_error_m,
            path_deviation_m: Some(r.path_deviation_m).filter(|d| d.is_finite()),
            swivel_rad: r.swivel_rad,
            wall_force_estimate_n: out.as_ref().and_then(|o| o.wall_force_n).map(|f| f.norm()),
            mode: mode_name(r.mode).into(),
            safety: safety_name(r.safety).into(),
        };
        self.publish(channels::ERRORS, r.time_s, &errors);
        let Some(out) = out else {
            return;
        };
        let with_scene = r.time_s >= self.next_scene_s;
        self.publish(channels::TIP, r.time_s, &out.tip);
        self.publish(channels::TIP_DESIRED, r.time_s, &out.tip_desired);
        self.publish(channels::TROCAR, r.time_s, &out.trocar);
        self.publish(channels::RCM, r.time_s, &out.rcm);
        if with_scene {
            self.next_scene_s = r.time_s + SCENE_PERIOD_S;
            self.publish(channels::TF, r.time_s, &out.transforms);
            self.publish(channels::SCENE, r.time_s, &out.scene);
        }
    }

    fn record(&mut self, record: LogRecord) {
        match record {
            LogRecord::Cycle(r) => {
                self.publish_cycle(&r);
                self.cycles.line(&cycle_row(&r), &mut self.errors);
                self.out.teleop.push(&r);
                self.out.cycles += 1;
            }
            LogRecord::Event { event, mode } => {
                let logged = LoggedEvent {
                    event,
                    mode: mode_name(mode).to_string(),
                };
                let v = json!(logged);
                self.events.line(&format!("{v}\n"), &mut self.errors);
                note!(
                    "safety: t={:.3}s {:?} → {:?} (value {:.4}, limit {:.4}, joint {})",
                    event.time_s,
                    event.reason,
                    event.reaction,
                    event.value,
                    event.limit,
                    event.joint
                );
                self.publish(channels::SAFETY_EVENTS, event.time_s, &logged);
                let level = match event.reaction {
                    Reaction::Warn => Level::Warning,
                    _ => Level::Error,
                };
                self.log_line(
                    event.time_s,
                    level,
                    "supervisor",
                    format!(
                        "{:?} → {:?} (value {:.4}, limit {:.4}, joint {}) in {}",
                        event.reason, event.reaction, event.value, event.limit, event.joint, logged.mode
                    ),
                );
                let name = |v: serde_json::Value| v.as_str().unwrap_or("?").to_string();
                *self.out.events_by_reason.entry(name(json!(event.reason))).or_default() += 1;
                *self
                    .out
                    .events_by_reaction
                    .entry(name(json!(event.reaction)))
                    .or_default() += 1;
                if self.out.first_events.len() < FIRST_EVENTS {
                    self.out.first_events.push(logged);
                }
            }
            LogRecord::BlackBox { dump, record, last } => {
                self.blackbox_record(dump, &record, last);
                let stamp = self.clock.stamp(record.time_s);
                let joints = self.joint_states(&record, stamp);
                self.publish(channels::BLACKBOX, record.time_s, &joints);
            }
            LogRecord::Stats(s) => {
                note!(
                    "stats: t={:.1}s ticks={} compute p50/p99/max={:.1}/{:.1}/{:.1} µs wake-up p99/max={:.1}/{:.1} µs missed={} lost={} rejected={} log-dropped={}",
                    s.time_s, s.ticks, s.compute_p50_us, s.compute_p99_us, s.compute_max_us, s.wakeup_p99_us,
                    s.wakeup_max_us, s.missed_deadlines, s.packets_lost, s.datagrams_rejected, s.log_dropped
                );
                self.publish(channels::STATS, s.time_s, &s);
                self.out.stats = Some(s);
            }
            LogRecord::Registration(r) => {
                note!(
                    "registration: {} trocar {:?} residual {:.2} mm, {} inliers of {}, spread {:.1}°",
                    if r.accepted { "accepted" } else { "refused" },
                    r.trocar_m,
                    r.residual_rms_mm,
                    r.inliers,
                    r.lines,
                    r.spread_deg
                );
                self.log_line(
                    r.time_s,
                    if r.accepted { Level::Info } else { Level::Warning },
                    "registration",
                    format!(
                        "trocar registration {}: {:?} m, residual {:.2} mm, {} inliers of {} lines",
                        if r.accepted { "accepted" } else { "refused" },
                        r.trocar_m,
                        r.residual_rms_mm,
                        r.inliers,
                        r.lines
                    ),
                );
                self.out.registrations.push(r);
            }
            LogRecord::ModeChange { time_s, from, to } => {
                note!("mode: t={time_s:.3}s {} → {}", mode_name(from), mode_name(to));
                self.log_line(
                    time_s,
                    Level::Info,
                    "mode",
                    format!("mode {} → {}", mode_name(from), mode_name(to)),
                );
                self.out.mode_changes.push((time_s, from, to));
            }
        }
    }

    /// One record of black box `dump` into `blackbox-<dump>.jsonl` (a new dump replaces an
    /// unfinished one: the tick re-freezes the ring on a second stop).
    fn blackbox_record(&mut self, dump: u32, record: &CycleRecord, last: bool) {
        if self.blackbox.as_ref().is_some_and(|(d, _)| *d != dump) {
            if let Some((_, mut f)) = self.blackbox.take() {
                f.sync(&mut self.errors);
            }
        }
        if self.blackbox.is_none() {
            let path = self.dir.join(format!("blackbox-{dump}.jsonl"));
            match LineFile::create(path.clone()) {
                Ok(f) => self.blackbox = Some((dump, f)),
                Err(e) => {
                    // Retried with the dump's next record.
                    self.errors.report.dropped_records += 1;
                    self.errors.failed(&path, &e);
                    return;
                }
            }
        }
        let Some((_, file)) = self.blackbox.as_mut() else {
            return;
        };
        let line = match serde_json::to_string(record) {
            Ok(l) => l + "\n",
            Err(e) => {
                self.errors.failed(&file.path, &e);
                return;
            }
        };
        file.line(&line, &mut self.errors);
        if last {
            file.sync(&mut self.errors);
            self.blackbox = None;
            self.out.blackbox_dumps = self.out.blackbox_dumps.max(dump);
            note!("safety: black box dump {dump} written");
        }
    }

    /// Finish the MCAP chunk and fsync every file (the periodic sync), timed.
    fn sync(&mut self) {
        let t0 = Instant::now();
        self.recording.sync(&mut self.errors);
        self.events.sync(&mut self.errors);
        self.cycles.sync(&mut self.errors);
        if let Some((_, f)) = self.blackbox.as_mut() {
            f.sync(&mut self.errors);
        }
        let took = t0.elapsed();
        let r = &mut self.errors.report;
        r.syncs += 1;
        self.sync_total += took;
        r.sync_mean_ms = self.sync_total.as_secs_f64() * 1e3 / r.syncs as f64;
        r.sync_max_ms = r.sync_max_ms.max(took.as_secs_f64() * 1e3);
        self.next_sync = Instant::now() + SYNC_EVERY;
    }

    fn publish_health(&self) {
        let failing = self.events.failed
            || self.cycles.failed
            || self.blackbox.as_ref().is_some_and(|(_, f)| f.failed)
            || self.recording.failing();
        self.errors.shared.set_failing(failing);
    }

    fn finish(mut self) -> WriterOutput {
        self.sync();
        let recording = std::mem::replace(&mut self.recording, Recording::none());
        self.errors.report.mcap_segments = recording.finish(&mut self.errors);
        self.publish_health();
        self.out.io = self.errors.report.clone();
        self.out
    }
}
