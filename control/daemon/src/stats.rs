//! Self-measured loop statistics: fixed-bucket histograms (no allocation after construction,
//! O(1) record), missed deadlines, and percentiles read from the buckets.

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
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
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

/// The end-to-end latency of the vision path, split into its hops (all `CLOCK_MONOTONIC`, so
/// valid when vision and control share a clock: one machine, or PTP-synchronised machines).
#[derive(Clone, Debug, Default)]
pub struct VisionLatency {
    /// Frame capture → the torque that first used the estimate left for the robot.
    pub capture_to_torque: Histogram,
    /// Capture → published (detection, pose, filter).
    pub capture_to_publish: Histogram,
    /// Published → the tick that read it (transport and waiting for the next cycle).
    pub publish_to_tick: Histogram,
    /// Capture stamps ahead of this machine's clock (another clock domain): not counted.
    pub future_stamps: u64,
}

impl VisionLatency {
    pub fn record(&mut self, capture_ns: u64, stamp_ns: u64, tick_ns: u64, written_ns: u64) {
        if capture_ns > written_ns || stamp_ns > tick_ns || capture_ns > stamp_ns {
            self.future_stamps += 1;
            return;
        }
        self.capture_to_torque.record(written_ns - capture_ns);
        self.capture_to_publish.record(stamp_ns - capture_ns);
        self.publish_to_tick.record(tick_ns - stamp_ns);
    }

    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "capture_to_torque_us": self.capture_to_torque.summary(),
            "capture_to_publish_us": self.capture_to_publish.summary(),
            "publish_to_tick_us": self.publish_to_tick.summary(),
            "future_stamps": self.future_stamps,
        })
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
