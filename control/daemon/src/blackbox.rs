//! The black box: the last cycles, frozen on every stop and handed to the writer a few records
//! per tick — on silent cycles too, so a dump after a dead link reaches disk without the link —
//! and whatever is left at the end of the run (libfranka keeps the last states for its reflex
//! exceptions the same way).

use super::log::{LogProducer, LogRecord};
use serde::{Deserialize, Serialize};

/// One black-box entry: the compact state of one cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CycleRecord {
    pub time_s: f64,
    pub mode: u32,
    pub safety: u32,
    pub q: [f64; 7],
    pub qd: [f64; 7],
    /// Controller output τ_cmd before shaping, and the torque sent.
    pub tau_cmd: [f64; 7],
    pub tau_sent: [f64; 7],
    pub tau_measured: [f64; 7],
    /// The KRC's estimate of the external joint torque (the environment on the arm).
    pub tau_ext_nm: [f64; 7],
    pub tip_m: [f64; 3],
    pub tip_desired_m: [f64; 3],
    pub trocar_m: [f64; 3],
    pub tip_error_m: f64,
    pub rcm_error_m: f64,
    pub swivel_rad: f64,
    /// CLOCK_MONOTONIC at the tick's start (aligns the log with other processes).
    pub mono_ns: u64,
    /// Distance from the tip to the followed vision path (m; NaN without one).
    pub path_deviation_m: f64,
    /// 1-σ per axis of the vision estimate behind `trocar_m` (m; zeros for a trocar that is
    /// not measured by vision).
    pub trocar_std_m: [f64; 3],
    /// The swivel band the supervisor holds ψ in, [min, max] (rad).
    pub swivel_band_rad: [f64; 2],
}

/// The last N cycles, dumped on every safety stop (libfranka's "last N states" with a reflex).
/// The ring and the snapshot are allocated once; the RT loop only copies.
#[derive(Clone, Debug)]
pub struct BlackBox {
    ring: Box<[CycleRecord]>,
    head: usize,
    filled: usize,
    snapshot: Box<[CycleRecord]>,
    snapshot_len: usize,
    /// Next snapshot entry to hand to the log ring.
    drain_at: usize,
    /// Dumps started.
    pub dumps: u32,
}

impl BlackBox {
    pub fn new(cycles: usize) -> Self {
        Self {
            ring: vec![CycleRecord::default(); cycles].into_boxed_slice(),
            head: 0,
            filled: 0,
            snapshot: vec![CycleRecord::default(); cycles].into_boxed_slice(),
            snapshot_len: 0,
            drain_at: 0,
            dumps: 0,
        }
    }

    pub fn push(&mut self, r: &CycleRecord) {
        self.ring[self.head] = *r;
        self.head = (self.head + 1) % self.ring.len();
        self.filled = (self.filled + 1).min(self.ring.len());
    }

    /// Freeze the ring (oldest first) for dumping; a dump in progress is replaced.
    pub fn trigger(&mut self) {
        let n = self.ring.len();
        let start = (self.head + n - self.filled) % n;
        for k in 0..self.filled {
            self.snapshot[k] = self.ring[(start + k) % n];
        }
        self.snapshot_len = self.filled;
        self.drain_at = 0;
        self.dumps += 1;
    }

    /// Up to `max` frozen records to hand on this tick (spreads a dump over many ticks so the
    /// bounded log ring is not flooded in one). Returns (dump number, records, is_last).
    pub fn drain(&mut self, max: usize) -> Option<(u32, &[CycleRecord], bool)> {
        if self.drain_at >= self.snapshot_len {
            return None;
        }
        let end = (self.drain_at + max).min(self.snapshot_len);
        let slice = &self.snapshot[self.drain_at..end];
        self.drain_at = end;
        Some((self.dumps, slice, end == self.snapshot_len))
    }

    /// Frozen records not yet handed on.
    pub fn pending(&self) -> usize {
        self.snapshot_len - self.drain_at
    }

    /// Push up to `max` frozen records into the log ring (the writer's `blackbox-<n>.jsonl`);
    /// the last record of a dump carries `last`. Allocation-free; the caller checks the ring's
    /// free space (a full ring drops and counts, as every log push).
    pub fn drain_into(&mut self, log: &mut LogProducer, max: usize) {
        if let Some((dump, records, last)) = self.drain(max) {
            let n = records.len();
            for (k, r) in records.iter().enumerate() {
                log.push(LogRecord::BlackBox {
                    dump,
                    record: *r,
                    last: last && k + 1 == n,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn black_box_dumps_the_last_cycles_oldest_first() {
        let mut b = BlackBox::new(4);
        for k in 0..10 {
            b.push(&CycleRecord {
                time_s: f64::from(k),
                ..CycleRecord::default()
            });
        }
        b.trigger();
        let (_, first, last) = b.drain(3).unwrap();
        assert_eq!(first.iter().map(|r| r.time_s).collect::<Vec<_>>(), vec![6.0, 7.0, 8.0]);
        assert!(!last);
        let (_, rest, last) = b.drain(3).unwrap();
        assert_eq!(rest[0].time_s, 9.0);
        assert!(last);
        assert!(b.drain(3).is_none());
    }

    #[test]
    fn drain_into_hands_a_dump_to_the_ring_and_marks_its_last_record() {
        let mut b = BlackBox::new(5);
        for k in 0..5 {
            b.push(&CycleRecord {
                time_s: f64::from(k),
                ..CycleRecord::default()
            });
        }
        b.trigger();
        let (mut log, mut rx) = crate::log::log_ring(64);
        b.drain_into(&mut log, 3);
        assert_eq!(b.pending(), 2);
        b.drain_into(&mut log, 3);
        assert_eq!(b.pending(), 0);
        let mut seen = Vec::new();
        while let Ok(LogRecord::BlackBox { dump, record, last }) = rx.pop() {
            seen.push((dump, record.time_s, last));
        }
        assert_eq!(
            seen,
            vec![
                (1, 0.0, false),
                (1, 1.0, false),
                (1, 2.0, false),
                (1, 3.0, false),
                (1, 4.0, true)
            ]
        );
    }
}
