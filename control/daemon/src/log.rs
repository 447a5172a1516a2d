//! RT → non-RT logging: `Copy` records through a bounded lock-free SPSC ring (`rtrb`). The loop
//! only ever `push`es; a full ring drops the record and counts it — logging never blocks or
//! allocates in the tick. The writer thread (`writer.rs`) drains it and reports whether its
//! files are being written through a [`WriteHealth`] the loop's driver reads once per cycle.

use super::blackbox::CycleRecord;
use super::supervisor::SafetyEvent;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// A writer thread's state as the loop sees it: set by the writer (`writer.rs`, the replay
/// recorder), read by `run::cycle` into `TickInput::log_failing` — the tick never reads it
/// itself, so a replay sees the recorded value. Lock-free (two atomics).
#[derive(Debug, Default)]
pub struct WriteHealth {
    failing: AtomicBool,
    errors: AtomicU64,
}

impl WriteHealth {
    /// The last write or flush of one of the writer's files failed (cleared when they all
    /// succeed again).
    pub fn failing(&self) -> bool {
        self.failing.load(Ordering::Relaxed)
    }

    /// Failed writes and flushes so far.
    pub fn errors(&self) -> u64 {
        self.errors.load(Ordering::Relaxed)
    }

    /// Writer side: one write or flush failed.
    pub fn count_error(&self) {
        self.errors.fetch_add(1, Ordering::Relaxed);
    }

    /// Writer side: whether its files are failing now.
    pub fn set_failing(&self, failing: bool) {
        self.failing.store(failing, Ordering::Relaxed);
    }
}

/// Loop statistics snapshot, logged every `run.stats_every_s` and at exit.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct StatsRecord {
    pub time_s: f64,
    pub ticks: u64,
    pub compute_p50_us: f64,
    pub compute_p99_us: f64,
    pub compute_max_us: f64,
    pub wakeup_p50_us: f64,
    pub wakeup_p99_us: f64,
    pub wakeup_max_us: f64,
    pub missed_deadlines: u64,
    pub packets_lost: u64,
    pub packets_duplicate: u64,
    pub datagrams_rejected: u64,
    pub recv_timeouts: u64,
    pub log_dropped: u64,
    // The KRC's own numbers, NaN if it sent NaN (JSON `null`).
    #[serde(deserialize_with = "trocar_shared::serde_nan::nan_if_null")]
    pub krc_latency_ms: f64,
    #[serde(deserialize_with = "trocar_shared::serde_nan::nan_if_null")]
    pub krc_jitter_ms: f64,
    #[serde(deserialize_with = "trocar_shared::serde_nan::nan_if_null")]
    pub krc_miss_rate: f64,
}

/// Outcome of a trocar registration.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RegistrationRecord {
    pub time_s: f64,
    pub accepted: bool,
    pub lines: usize,
    pub trocar_m: [f64; 3],
    /// NaN (JSON `null`) when too few lines were recorded to solve.
    #[serde(deserialize_with = "trocar_shared::serde_nan::nan_if_null")]
    pub residual_rms_mm: f64,
    pub inliers: usize,
    #[serde(deserialize_with = "trocar_shared::serde_nan::nan_if_null")]
    pub spread_deg: f64,
}

/// Everything the loop hands to the writer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LogRecord {
    Cycle(CycleRecord),
    Event { event: SafetyEvent, mode: u32 },
    BlackBox { dump: u32, record: CycleRecord, last: bool },
    Stats(StatsRecord),
    Registration(RegistrationRecord),
    ModeChange { time_s: f64, from: u32, to: u32 },
}

/// The loop's end of the ring.
pub struct LogProducer {
    tx: rtrb::Producer<LogRecord>,
    pub dropped: u64,
    /// The writer's health (the writer holds the other `Arc`).
    pub health: Arc<WriteHealth>,
}

impl LogProducer {
    /// Never blocks: a full ring drops `record` and counts it.
    pub fn push(&mut self, record: LogRecord) {
        if self.tx.push(record).is_err() {
            self.dropped += 1;
        }
    }

    /// Free slots now.
    pub fn free(&self) -> usize {
        self.tx.slots()
    }
}

/// A ring of `capacity` records (allocated here, once).
pub fn log_ring(capacity: usize) -> (LogProducer, rtrb::Consumer<LogRecord>) {
    let (tx, rx) = rtrb::RingBuffer::new(capacity);
    let health = Arc::new(WriteHealth::default());
    (LogProducer { tx, dropped: 0, health }, rx)
}
