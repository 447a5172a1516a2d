//! Recording and replaying a daemon run.
//!
//! The loop hands every [`ReplayRecord`] — the tick's whole input and the torque it commanded —
//! to a recorder thread through a bounded lock-free ring (full: dropped and counted, never
//! blocking the tick), which streams them to `inputs.bin` in the run folder:
//!
//! ```text
//! "TROCREPL" (8 bytes) | format version u32 LE | { record length u32 LE | bincode(ReplayRecord) }*
//! ```
//!
//! A write error never stops the recorder: the record is dropped (a gap in `seq`, where a replay
//! stops), counted, and its [`WriteHealth`] tells the loop (`log_write_failed`) until a later
//! flush succeeds.
//!
//! [`replay_run`] builds a fresh [`Tick`] from the run folder's own `config.toml` and
//! `scenario.toml`, feeds it the recorded inputs and compares every commanded torque bit for bit
//! (`f64::to_bits`), reporting the first divergence. A truncated last record (a killed daemon) ends
//! the log; a record dropped by a full ring makes the replay stop there and say so.

use crate::log::{log_ring, WriteHealth};
use crate::tick::Tick;
use crate::tick_io::ReplayRecord;
use crate::writer::WriteErrors;
use crate::DaemonConfig;
use anyhow::{bail, Context, Result};
use std::fs::File;
use std::io::{BufReader, BufWriter, ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use trocar_sim::Scenario;

/// The replay log's name in a run folder.
pub const REPLAY_FILE: &str = "inputs.bin";
const MAGIC: &[u8; 8] = b"TROCREPL";
/// 2: `TickInput::log_failing`; 3: the trocar estimate carries a breathing model.
const VERSION: u32 = 3;
/// Records in flight between the loop and the recorder thread (≈ 2 s at 1 kHz).
pub const REPLAY_RING: usize = 2048;

fn wire() -> impl bincode::config::Config {
    bincode::config::standard()
}

/// The loop's end of the recording ring.
pub struct ReplayProducer {
    tx: rtrb::Producer<ReplayRecord>,
    /// Records dropped because the ring was full (the replay can then only reach the first).
    pub dropped: u64,
    /// The recorder's writes (`inputs.bin`).
    pub health: Arc<WriteHealth>,
}

impl ReplayProducer {
    /// Never blocks, never allocates.
    pub fn push(&mut self, record: ReplayRecord) {
        if self.tx.push(record).is_err() {
            self.dropped += 1;
        }
    }
}

/// Start the recorder thread writing `dir/inputs.bin`; it ends when the producer is dropped
/// and returns the number of records written. Only creating the file can fail.
pub fn start_recorder(dir: &Path) -> Result<(ReplayProducer, std::thread::JoinHandle<Result<u64>>)> {
    let path = dir.join(REPLAY_FILE);
    // Room for the largest record (a TaskPath arrival), so each goes into the buffer whole.
    let mut file = BufWriter::with_capacity(
        1 << 16,
        File::create(&path).with_context(|| format!("create {}", path.display()))?,
    );
    let mut head = MAGIC.to_vec();
    head.extend_from_slice(&VERSION.to_le_bytes());
    file.write_all(&head)?;
    let health = Arc::new(WriteHealth::default());
    let mut errors = WriteErrors::new(health.clone());
    let (tx, mut rx) = rtrb::RingBuffer::<ReplayRecord>::new(REPLAY_RING);
    let handle = std::thread::Builder::new()
        .name("trocar-replay-recorder".into())
        .spawn(move || -> Result<u64> {
            let mut written = 0u64;
            let mut frame = Vec::new();
            let mut failed = false;
            loop {
                let mut drained = false;
                while let Ok(record) = rx.pop() {
                    drained = true;
                    let bytes = bincode::serde::encode_to_vec(record, wire())?;
                    // One write per record: a failed one drops it whole.
                    frame.clear();
                    frame.extend_from_slice(&(bytes.len() as u32).to_le_bytes());
                    frame.extend_from_slice(&bytes);
                    match file.write_all(&frame) {
                        Ok(()) => written += 1,
                        Err(e) => {
                            failed = true;
                            errors.report.dropped_records += 1;
                            errors.failed(&path, &e);
                        }
                    }
                }
                let done = rx.is_abandoned() && rx.is_empty();
                if !drained || done {
                    match file.flush() {
                        Ok(()) => failed = false,
                        Err(e) => {
                            failed = true;
                            errors.failed(&path, &e);
                        }
                    }
                }
                errors.shared.set_failing(failed);
                if done {
                    return Ok(written);
                }
                if !drained {
                    // Not synchronisation: the recorder polls its ring at a few hundred Hz.
                    std::thread::sleep(std::time::Duration::from_millis(2));
                }
            }
        })?;
    Ok((ReplayProducer { tx, dropped: 0, health }, handle))
}

/// Read every record of a replay log (a truncated last record ends it).
pub fn read_replay_log(path: &Path) -> Result<Vec<ReplayRecord>> {
    let file = File::open(path).with_context(|| format!("open {}", path.display()))?;
    let mut r = BufReader::new(file);
    let mut head = [0u8; 12];
    r.read_exact(&mut head)
        .with_context(|| format!("{}: shorter than its 12-byte header", path.display()))?;
    if &head[..8] != MAGIC {
        bail!(
            "{}: not a trocar replay log (bytes 0..8 are not \"TROCREPL\")",
            path.display()
        );
    }
    let version = u32::from_le_bytes(head[8..12].try_into().expect("4 bytes"));
    if version != VERSION {
        bail!(
            "{}: replay log version {version}, this build reads {VERSION}",
            path.display()
        );
    }
    let mut records = Vec::new();
    let mut buf = Vec::new();
    loop {
        let mut len = [0u8; 4];
        match r.read_exact(&mut len) {
            Ok(()) => {}
            Err(e) if e.kind() == ErrorKind::UnexpectedEof => break,
            Err(e) => return Err(e.into()),
        }
        buf.resize(u32::from_le_bytes(len) as usize, 0);
        match r.read_exact(&mut buf) {
            Ok(()) => {}
            Err(e) if e.kind() == ErrorKind::UnexpectedEof => break,
            Err(e) => return Err(e.into()),
        }
        let (record, used) = bincode::serde::decode_from_slice::<ReplayRecord, _>(&buf, wire())
            .with_context(|| format!("{}: record {} does not decode", path.display(), records.len()))?;
        if used != buf.len() {
            bail!(
                "{}: record {} is {} bytes but decodes from {used}",
                path.display(),
                records.len(),
                buf.len()
            );
        }
        records.push(record);
    }
    Ok(records)
}

/// Where a replay first differed from the recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Divergence {
    /// Index of the record (tick) in the log.
    pub record: usize,
    /// The tick's robot time (s).
    pub time_s: f64,
    /// Joint, or `None` when one run commanded a torque and the other none.
    pub joint: Option<usize>,
    pub recorded: Option<[f64; 7]>,
    pub replayed: Option<[f64; 7]>,
}

/// What a replay found.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayReport {
    pub run_dir: PathBuf,
    pub records: usize,
    /// Ticks that commanded a torque (compared bit for bit).
    pub torques: usize,
    pub divergence: Option<Divergence>,
}

/// Re-run the tick of the run in `dir` on its recorded inputs.
pub fn replay_run(dir: &Path) -> Result<ReplayReport> {
    let config = DaemonConfig::load(&dir.join("config.toml")).context("the run's config.toml")?;
    let scenario_path = dir.join("scenario.toml");
    let text = std::fs::read_to_string(&scenario_path).with_context(|| format!("read {}", scenario_path.display()))?;
    // Paths inside the scenario are relative to where it was loaded from when it ran.
    let base = config
        .robot
        .scenario
        .parent()
        .filter(|p| p.is_dir())
        .map(Path::to_path_buf)
        .unwrap_or_else(|| dir.to_path_buf());
    let scenario =
        Scenario::from_toml_str(&text, &base).map_err(|e| anyhow::anyhow!("{}: {e}", scenario_path.display()))?;
    let records = read_replay_log(&dir.join(REPLAY_FILE))?;
    let (log, _sink) = log_ring(config.run.log_ring_capacity);
    let dt = 1.0 / scenario.spec.rates.control_hz;
    let mut tick = Tick::new(&config, &scenario, log, dt)?;
    let mut torques = 0;
    for (k, record) in records.iter().enumerate() {
        if record.seq != k as u64 {
            bail!(
                "{}: tick {k} is missing from the log (the recording ring overflowed); the replay cannot go past it",
                dir.display()
            );
        }
        let replayed = tick.step(&record.input).torque.map(<[f64; 7]>::from);
        if replayed.is_some() {
            torques += 1;
        }
        let joint = match (record.torque, replayed) {
            (Some(a), Some(b)) => (0..7).find(|&i| a[i].to_bits() != b[i].to_bits()).map(Some),
            (None, None) => None,
            _ => Some(None),
        };
        if let Some(joint) = joint {
            return Ok(ReplayReport {
                run_dir: dir.to_path_buf(),
                records: records.len(),
                torques,
                divergence: Some(Divergence {
                    record: k,
                    time_s: tick.time_s(),
                    joint,
                    recorded: record.torque,
                    replayed,
                }),
            });
        }
    }
    Ok(ReplayReport {
        run_dir: dir.to_path_buf(),
        records: records.len(),
        torques,
        divergence: None,
    })
}

/// `replay RUN_DIR`: print the result; an error when the replay diverged.
pub fn run_cli(dir: &Path) -> Result<()> {
    let report = replay_run(dir)?;
    match &report.divergence {
        None => {
            println!(
                "replay of {}: {} ticks, {} commanded torques reproduced bit for bit",
                dir.display(),
                report.records,
                report.torques
            );
            Ok(())
        }
        Some(d) => bail!(
            "replay of {} diverged at record {} (t = {:.4} s){}: recorded {:?}, replayed {:?}",
            dir.display(),
            d.record,
            d.time_s,
            d.joint.map(|j| format!(", joint A{}", j + 1)).unwrap_or_default(),
            d.recorded,
            d.replayed
        ),
    }
}
