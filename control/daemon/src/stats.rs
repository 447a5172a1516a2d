//! Self-measured loop statistics: fixed-bucket histograms (no allocation after construction,
//! O(1) record), missed deadlines, and percentiles read from the buckets; the teleop error
//! statistics of `metrics.json`, accumulated cycle by cycle in constant memory.

use crate::blackbox::CycleRecord;
use crate::metrics::{LoopMetrics, TeleopMetrics, VisionLatencyMetrics};
use trocar_shared::{Mode, SafetyState};
use trocar_sim::metrics::{round9, Stats};

/// Log-linear histogram of nanosecond durations: 1 µs buckets up to 2 ms, then 100 µs buckets up
/// to 100 ms, then one overflow bucket. Exact max and sum are kept beside the buckets.
#[derive(Clone, Debug)]
pub struct Histogram {
    fine: [u64; FINE],
    coarse: [u64; COARSE],
    overflow: u64,
    count: u64,
    sum_ns: u128,
    max_ns: u64,
}

const FINE: usize = 2000; // 1 µs each: 0..2 ms
const COARSE: usize = 980; // 100 µs each: 2..100 ms
const FINE_NS: u64 = 1_000;
const COARSE_NS: u64 = 100_000;
const FINE_END_NS: u64 = FINE as u64 * FINE_NS;

impl Default for Histogram {
    fn default() -> Self {
        Self {
            fine: [0; FINE],
            coarse: [0; COARSE],
            overflow: 0,
            count: 0,
            sum_ns: 0,
            max_ns: 0,
        }
    }
}

impl Histogram {
    pub fn record(&mut self, ns: u64) {
        if ns < FINE_END_NS {
            self.fine[(ns / FINE_NS) as usize] += 1;
        } else {
            let i = ((ns - FINE_END_NS) / COARSE_NS) as usize;
            match self.coarse.get_mut(i) {
                Some(b) => *b += 1,
                None => self.overflow += 1,
            }
        }
        self.count += 1;
        self.sum_ns += u128::from(ns);
        self.max_ns = self.max_ns.max(ns);
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    pub fn mean_ns(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_ns as f64 / self.count as f64
        }
    }

    /// Upper edge of the bucket holding the `p`-quantile (0..=1), ns; the exact max for p = 1.
    pub fn percentile_ns(&self, p: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((p.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, n) in self.fine.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return ((i as u64 + 1) * FINE_NS).min(self.max_ns);
            }
        }
        for (i, n) in self.coarse.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return (FINE_END_NS + (i as u64 + 1) * COARSE_NS).min(self.max_ns);
            }
        }
        self.max_ns
    }

    pub fn summary(&self) -> HistogramSummary {
        HistogramSummary {
            count: self.count,
            mean_us: self.mean_ns() / 1e3,
            p50_us: self.percentile_ns(0.5) as f64 / 1e3,
            p99_us: self.percentile_ns(0.99) as f64 / 1e3,
            p999_us: self.percentile_ns(0.999) as f64 / 1e3,
            max_us: self.max_ns as f64 / 1e3,
        }
    }
}

/// Percentiles in µs, for reports and metrics.json.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HistogramSummary {
    pub count: u64,
    pub mean_us: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

/// Everything the loop measures about itself.
#[derive(Clone, Debug, Default)]
pub struct LoopStats {
    /// Compute time of the tick body (robot sample in hand → torque written), ns.
    pub compute: Histogram,
    /// Wake-up lateness against the absolute deadline (sim) or the inter-packet period error
    /// (FRI), ns.
    pub wakeup: Histogram,
    /// Ticks whose compute ended after their deadline.
    pub missed_deadlines: u64,
    pub ticks: u64,
    pub last_compute_ns: u64,
    /// Vision samples from camera capture to the torque that used them.
    pub vision: VisionLatency,
}

/// The end-to-end latency of the vision path, split into its hops, on this host's
/// `CLOCK_MONOTONIC`: vision's stamps as it translated them (one host: as they are; another
/// host: with the offset of its clock exchange with this daemon).
#[derive(Clone, Debug, Default)]
pub struct VisionLatency {
    /// Frame capture → the torque that first used the estimate left for the robot.
    pub capture_to_torque: Histogram,
    /// Capture → published (detection, pose, filter).
    pub capture_to_publish: Histogram,
    /// Published → the tick that read it (transport and waiting for the next cycle).
    pub publish_to_tick: Histogram,
    /// Capture stamps ahead of this machine's clock (a wrong offset): not counted.
    pub future_stamps: u64,
    /// Estimates whose stamps vision could not translate to this clock (no usable offset yet):
    /// not counted.
    pub unsynchronised: u64,
}

impl VisionLatency {
    /// One estimate: captured, published, read by the tick that started at `tick_ns`, its torque
    /// written at `written_ns`. A capture after its publication, or a publication after the
    /// torque that used it left, cannot be: a wrong clock offset, counted in `future_stamps`.
    /// A publication after the tick *started* can: the tick reads its inputs after it takes
    /// its time (under load, by up to its compute time), so that hop counts as 0.
    pub fn record(&mut self, capture_ns: u64, stamp_ns: u64, tick_ns: u64, written_ns: u64) {
        if capture_ns > stamp_ns || stamp_ns > written_ns {
            self.future_stamps += 1;
            return;
        }
        self.capture_to_torque.record(written_ns - capture_ns);
        self.capture_to_publish.record(stamp_ns - capture_ns);
        self.publish_to_tick.record(tick_ns.saturating_sub(stamp_ns));
    }

    /// metrics.json's `loop.vision_latency`.
    pub fn summary(&self) -> VisionLatencyMetrics {
        VisionLatencyMetrics {
            capture_to_torque_us: self.capture_to_torque.summary(),
            capture_to_publish_us: self.capture_to_publish.summary(),
            publish_to_tick_us: self.publish_to_tick.summary(),
            future_stamps: self.future_stamps,
            unsynchronised: self.unsynchronised,
        }
    }
}

impl LoopStats {
    pub fn record(&mut self, compute_ns: u64, wakeup_late_ns: u64, deadline_missed: bool) {
        self.compute.record(compute_ns);
        self.wakeup.record(wakeup_late_ns);
        self.missed_deadlines += u64::from(deadline_missed);
        self.ticks += 1;
        self.last_compute_ns = compute_ns;
    }

    /// metrics.json's `loop`.
    pub fn summary(&self) -> LoopMetrics {
        LoopMetrics {
            compute_us: self.compute.summary(),
            wakeup_jitter_us: self.wakeup.summary(),
            missed_deadlines: self.missed_deadlines,
            ticks: self.ticks,
            vision_latency: self.vision.summary(),
        }
    }

    /// The telemetry view.
    pub fn timing(&self) -> trocar_shared::TimingStats {
        trocar_shared::TimingStats {
            ticks: self.ticks,
            last_tick_ns: self.last_compute_ns,
            max_tick_ns: self.compute.max_ns().max(self.last_compute_ns),
            max_wakeup_jitter_ns: self.wakeup.max_ns(),
            missed_deadlines: self.missed_deadlines,
        }
    }
}

/// Octaves the error histogram covers: 2^-40 (≈ 1e-12) to 2^10 (1024).
const STREAM_MIN_EXP: i32 = -40;
const STREAM_OCTAVES: usize = 50;
/// Mantissa bits per bucket: 128 buckets per octave, each 2^-7 of its lower edge wide.
const STREAM_SUB_BITS: u32 = 7;
const STREAM_BUCKETS: usize = STREAM_OCTAVES << STREAM_SUB_BITS;

/// [`Stats`] (RMSE, max, p95, mean) of non-negative magnitudes, one value at a time, in constant
/// memory (one 51 KB histogram, allocated at construction).
///
/// RMSE, mean and max are exact: the same additions in the same order as `Stats::of`, so they
/// come out bit for bit equal. p95 is the nearest-rank bucket of a log histogram (128 buckets
/// per octave from 2^-40 to 2^10), reported at the bucket's middle and never above the max:
/// within 2^-8 ≈ 0.4 % (relative) of the exact nearest-rank value; values below 2^-40 m count
/// as 0, values from 2^10 up (and NaN) as the max.
#[derive(Clone, Debug)]
pub struct StreamStats {
    n: u64,
    sum: f64,
    sum_sq: f64,
    max: f64,
    buckets: Box<[u64]>,
    below: u64,
    above: u64,
}

impl Default for StreamStats {
    fn default() -> Self {
        Self {
            n: 0,
            sum: 0.0,
            sum_sq: 0.0,
            max: f64::NEG_INFINITY,
            buckets: vec![0; STREAM_BUCKETS].into_boxed_slice(),
            below: 0,
            above: 0,
        }
    }
}

impl StreamStats {
    /// Add one value (allocation-free).
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        self.sum += x;
        self.sum_sq += x * x;
        if self.n == 1 || x.total_cmp(&self.max).is_gt() {
            self.max = x;
        }
        match Self::bucket(x) {
            Ok(i) => self.buckets[i] += 1,
            Err(true) => self.above += 1,
            Err(false) => self.below += 1,
        }
    }

    pub fn count(&self) -> u64 {
        self.n
    }

    /// The bucket of `x`; `Err(above)` outside the histogram.
    fn bucket(x: f64) -> Result<usize, bool> {
        if x.is_nan() {
            return Err(true);
        }
        if x <= 0.0 {
            return Err(false);
        }
        let bits = x.to_bits();
        let octave = ((bits >> 52) & 0x7ff) as i32 - 1023 - STREAM_MIN_EXP;
        if octave < 0 {
            return Err(false);
        }
        if octave as usize >= STREAM_OCTAVES {
            return Err(true);
        }
        let sub = (bits >> (52 - STREAM_SUB_BITS)) & ((1 << STREAM_SUB_BITS) - 1);
        Ok(((octave as usize) << STREAM_SUB_BITS) | sub as usize)
    }

    /// The middle of bucket `i`.
    fn bucket_mid(i: usize) -> f64 {
        let exp = (i >> STREAM_SUB_BITS) as i32 + STREAM_MIN_EXP;
        let sub = (i & ((1 << STREAM_SUB_BITS) - 1)) as f64;
        let scale = 2f64.powi(exp);
        scale * (1.0 + (sub + 0.5) / f64::from(1u32 << STREAM_SUB_BITS))
    }

    /// The nearest-rank p-quantile (as `Stats::of`), from the buckets.
    fn quantile(&self, p: f64) -> f64 {
        let rank = ((p * self.n as f64).ceil() as u64).clamp(1, self.n);
        let mut seen = self.below;
        if seen >= rank {
            return 0.0;
        }
        for (i, &k) in self.buckets.iter().enumerate() {
            seen += k;
            if seen >= rank {
                return Self::bucket_mid(i).min(self.max);
            }
        }
        self.max
    }

    /// `Stats::of` of everything pushed (all zero when nothing was).
    pub fn stats(&self) -> Stats {
        if self.n == 0 {
            return Stats::of(&[]);
        }
        let n = self.n as f64;
        Stats {
            rmse: round9((self.sum_sq / n).sqrt()),
            max: round9(self.max),
            p95: round9(self.quantile(0.95)),
            mean: round9(self.sum / n),
        }
    }
}

/// The `teleop` section of metrics.json, accumulated from the logged cycles in constant memory
/// (the daemon keeps no per-cycle records: a day of cycles would be gigabytes).
#[derive(Clone, Debug, Default)]
pub struct TeleopStats {
    /// (time_s, mono_ns) of the first and the last teleop cycle.
    first: Option<(f64, u64)>,
    last: Option<(f64, u64)>,
    pub tip_error_m: StreamStats,
    pub rcm_error_m: StreamStats,
    /// Only cycles that followed a vision path (finite deviation).
    pub path_deviation_m: StreamStats,
}

impl TeleopStats {
    /// Whether a cycle counts as teleoperation: teleop ends where the stop ramp begins (the
    /// operator no longer commands the tip).
    pub fn is_teleop(c: &CycleRecord) -> bool {
        c.mode == Mode::Teleop.code() && c.safety != SafetyState::ShuttingDown.code()
    }

    /// Add one logged cycle (allocation-free).
    pub fn push(&mut self, c: &CycleRecord) {
        if !Self::is_teleop(c) {
            return;
        }
        self.first.get_or_insert((c.time_s, c.mono_ns));
        self.last = Some((c.time_s, c.mono_ns));
        self.tip_error_m.push(c.tip_error_m);
        self.rcm_error_m.push(c.rcm_error_m);
        if c.path_deviation_m.is_finite() {
            self.path_deviation_m.push(c.path_deviation_m);
        }
    }

    /// metrics.json's `teleop`.
    pub fn summary(&self) -> TeleopMetrics {
        let (duration_s, mono_ns) = match (self.first, self.last) {
            (Some(a), Some(b)) => (b.0 - a.0, Some([a.1, b.1])),
            _ => (0.0, None),
        };
        let path = &self.path_deviation_m;
        TeleopMetrics {
            duration_s,
            mono_ns,
            tip_error_m: self.tip_error_m.stats(),
            rcm_error_m: self.rcm_error_m.stats(),
            path_deviation_m: (path.count() > 0).then(|| path.stats()),
        }
    }

    /// [`TeleopStats::summary`] as JSON, for readers that index it by key.
    pub fn json(&self) -> serde_json::Value {
        serde_json::to_value(self.summary()).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn an_estimate_published_while_the_tick_read_its_inputs_is_measured_a_wrong_offset_is_not() {
        let mut v = VisionLatency::default();
        // Captured at 100 ms, published at 120 ms, 0.3 ms after the tick took its time (the
        // tick read it later in its body), torque out at 120.5 ms: possible, hop 0.
        v.record(100 * MS, 120 * MS, 120 * MS - 300_000, 120 * MS + 500_000);
        assert_eq!((v.future_stamps, v.capture_to_torque.count()), (0, 1));
        assert_eq!(v.capture_to_torque.max_ns(), 20 * MS + 500_000);
        assert_eq!(v.publish_to_tick.max_ns(), 0);
        // Published after the torque that used it left, or captured after it was published:
        // only a wrong clock offset does that.
        v.record(100 * MS, 122 * MS, 120 * MS, 121 * MS);
        v.record(125 * MS, 121 * MS, 121 * MS, 122 * MS);
        assert_eq!((v.future_stamps, v.capture_to_torque.count()), (2, 1));
    }

    #[test]
    fn percentiles_come_from_the_buckets_and_max_is_exact() {
        let mut h = Histogram::default();
        for us in 1..=100 {
            h.record(us * 1000 + 500);
        }
        h.record(50_000_000);
        assert_eq!(h.count(), 101);
        // The 51st of 101 values is 51.5 µs; its bucket is 51..52 µs, reported by its upper edge.
        assert_eq!(h.percentile_ns(0.5), 52_000);
        assert_eq!(h.max_ns(), 50_000_000);
        assert_eq!(h.percentile_ns(1.0), 50_000_000);
        h.record(10_000_000_000);
        assert_eq!(h.percentile_ns(1.0), 10_000_000_000);
    }
    #[test]
    fn streamed_stats_match_the_batch_ones_and_p95_within_its_bound() {
        // Errors spanning the decades a run sees (µm to cm), with exact zeros.
        let mut xs = Vec::new();
        let mut state = 12345u64;
        for k in 0..20_000 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (state >> 11) as f64 / (1u64 << 53) as f64;
            xs.push(if k % 97 == 0 { 0.0 } else { 1e-6 * 10f64.powf(4.0 * u) });
        }
        let mut s = StreamStats::default();
        for &x in &xs {
            s.push(x);
        }
        let (a, b) = (s.stats(), Stats::of(&xs));
        assert_eq!((a.rmse, a.mean, a.max), (b.rmse, b.mean, b.max));
        assert!(
            (a.p95 - b.p95).abs() <= b.p95 / 256.0 + 1e-9,
            "p95 {} vs exact {}",
            a.p95,
            b.p95
        );
        assert_eq!(StreamStats::default().stats(), Stats::of(&[]));
        // Every bucket's middle is inside the bucket (so the bound above is the bucket's).
        for i in [0, 1, 127, 128, STREAM_BUCKETS - 1] {
            assert_eq!(StreamStats::bucket(StreamStats::bucket_mid(i)), Ok(i));
        }
    }
}
