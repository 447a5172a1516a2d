//! The vision host's side of one clock across PCs (the Breathing issue, item 3): a thread that
//! probes the control daemon's clock ([`trocar_shared::clock_link::ClockProber`]) and the
//! translation every published [`TrocarEstimate`] carries.
//!
//! Over iceoryx2 vision and control share one host's `CLOCK_MONOTONIC`: estimates say
//! `SameHost`. Over UDP the daemon may be on another host: an estimate says `Synchronised` with
//! the measured offset (control − vision at its capture) and its bound when the exchange filter
//! has a usable offset, and `Unsynchronised` otherwise — the daemon then predicts nothing and
//! says so. The daemon translates; vision's own stamps (its stats, its recording) stay on its
//! clock.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use trocar_shared::clock::monotonic_ns;
use trocar_shared::clock_link::{ClockProber, ClockThread, ProbeCounts};
use trocar_shared::clock_sync::{ClockSync, ClockSyncConfig};
use trocar_shared::{CaptureClock, TrocarEstimate};

/// Probe period once the offset is usable (10 Hz: 64 exchanges span 6.4 s).
const PROBE_PERIOD: Duration = Duration::from_millis(100);
/// Probe period until then, so the first estimates are already translated.
const FIRST_PROBE_PERIOD: Duration = Duration::from_millis(20);
/// Longest wait for a reply: a LAN round trip is < 0.5 ms, the filter takes ≤ 5 ms.
const REPLY_TIMEOUT: Duration = Duration::from_millis(5);

/// What the prober thread shares with the publisher.
#[derive(Clone)]
struct Shared {
    sync: ClockSync,
    counts: ProbeCounts,
}

/// The clock exchange with the daemon, run in its own thread while this lives.
pub struct ClockClient {
    shared: Arc<Mutex<Shared>>,
    _thread: ClockThread,
    report: ClockReport,
}

/// The run statistics of the clock exchange (`run --stats`, key `clock_sync`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClockReport {
    /// Estimates published with a usable offset.
    pub synchronised: u64,
    /// Estimates published without one.
    pub unsynchronised: u64,
    /// Smallest and largest offset published (control − vision, ns).
    pub offset_min_ns: Option<i64>,
    pub offset_max_ns: Option<i64>,
    /// Largest bound published (ns).
    pub bound_max_ns: Option<u64>,
    /// The filter at the end: offset (ns), drift (ppm), bound (ns), exchanges fitted.
    pub final_offset_ns: Option<f64>,
    pub final_drift_ppm: Option<f64>,
    pub final_bound_ns: Option<f64>,
    pub final_exchanges: Option<usize>,
    /// Probes sent, taken, refused, unanswered, mismatched.
    pub probes: ProbeCounts,
}

impl ClockClient {
    /// Starts the prober thread on `transport`'s UDP ports (`clock_probe` to the daemon,
    /// `clock_reply` bound here).
    pub fn start(transport: &trocar_shared::Transport, config: ClockSyncConfig) -> anyhow::Result<Self> {
        let prober = ClockProber::new(transport, config)
            .map_err(|e| anyhow::anyhow!("clock_reply port (the clock exchange with the daemon): {e}"))?;
        let shared = Arc::new(Mutex::new(Shared {
            sync: prober.sync().clone(),
            counts: prober.counts(),
        }));
        let thread_shared = shared.clone();
        let thread = ClockThread::spawn("vision-clock", move |stop| probe_until(prober, &thread_shared, stop))?;
        Ok(ClockClient {
            shared,
            _thread: thread,
            report: ClockReport::default(),
        })
    }

    /// Fills `msg`'s clock fields for a receiver on another host, from the offset usable now.
    pub fn stamp(&mut self, msg: &mut TrocarEstimate) {
        let usable = self
            .shared
            .lock()
            .map(|s| s.sync.usable(monotonic_ns()))
            .unwrap_or(None);
        translate(msg, usable.as_ref());
        let r = &mut self.report;
        if msg.clock == CaptureClock::Synchronised.code() {
            r.synchronised += 1;
            r.offset_min_ns = Some(
                r.offset_min_ns
                    .map_or(msg.clock_offset_ns, |m| m.min(msg.clock_offset_ns)),
            );
            r.offset_max_ns = Some(
                r.offset_max_ns
                    .map_or(msg.clock_offset_ns, |m| m.max(msg.clock_offset_ns)),
            );
            r.bound_max_ns = Some(r.bound_max_ns.map_or(msg.clock_bound_ns, |m| m.max(msg.clock_bound_ns)));
        } else {
            r.unsynchronised += 1;
        }
    }

    /// The statistics so far, with the filter's final state.
    pub fn report(&self) -> ClockReport {
        let mut r = self.report.clone();
        if let Ok(s) = self.shared.lock() {
            r.probes = s.counts;
            if let Some(e) = s.sync.estimate() {
                r.final_offset_ns = Some(e.offset_ns);
                r.final_drift_ppm = Some(e.drift * 1e6);
                r.final_bound_ns = Some(e.bound_ns);
                r.final_exchanges = Some(e.exchanges);
            }
        }
        r
    }
}

/// The clock fields of an estimate for another host: `Synchronised` with the offset at its
/// capture (rounded to ns) and the bound (rounded up) when `usable`, else `Unsynchronised`.
pub fn translate(msg: &mut TrocarEstimate, usable: Option<&trocar_shared::clock_sync::ClockEstimate>) {
    match usable {
        Some(e) => {
            msg.clock = CaptureClock::Synchronised.code();
            msg.clock_offset_ns = e.offset_at(msg.capture_ns).round() as i64;
            msg.clock_bound_ns = e.bound_ns.ceil() as u64;
        }
        None => {
            msg.clock = CaptureClock::Unsynchronised.code();
            msg.clock_offset_ns = 0;
            msg.clock_bound_ns = 0;
        }
    }
}

fn probe_until(mut prober: ClockProber, shared: &Mutex<Shared>, stop: &AtomicBool) {
    while !stop.load(Ordering::Relaxed) {
        let started = std::time::Instant::now();
        if let Err(e) = prober.exchange(REPLY_TIMEOUT) {
            // The daemon not up yet (connection refused on loopback): try again next period.
            tracing::debug!("clock probe: {e}");
        }
        let usable = {
            let Ok(mut s) = shared.lock() else { return };
            // The prober owns the filter; the publisher reads a copy (a few kB, 10 times a second).
            s.sync = prober.sync().clone();
            s.counts = prober.counts();
            s.sync.usable(monotonic_ns()).is_some()
        };
        let period = if usable { PROBE_PERIOD } else { FIRST_PROBE_PERIOD };
        // Pacing, not synchronisation: the next probe is due one period after this one.
        std::thread::sleep(period.saturating_sub(started.elapsed()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use trocar_shared::clock_sync::ClockEstimate;
    use trocar_shared::messages::Message;

    fn estimate() -> TrocarEstimate {
        TrocarEstimate {
            header: trocar_shared::Header {
                seq: 1,
                stamp_ns: 2_000,
            },
            capture_ns: 1_000_000_000,
            status: trocar_shared::EstimateStatus::Tracking.code(),
            ..Default::default()
        }
    }

    #[test]
    fn a_usable_offset_is_carried_at_the_capture_and_validates() {
        let e = ClockEstimate {
            offset_ns: -300e9,
            reference_ns: 0,
            drift: 10e-6,
            bound_ns: 40_000.4,
            exchanges: 8,
            newest_ns: 0,
        };
        let mut m = estimate();
        translate(&mut m, Some(&e));
        assert_eq!(m.clock(), Some(CaptureClock::Synchronised));
        // −300 s plus 10 ppm of the second since the reference.
        assert_eq!(m.clock_offset_ns, -300_000_000_000 + 10_000);
        assert_eq!(m.clock_bound_ns, 40_001);
        assert_eq!(m.validate(), Ok(()));
        translate(&mut m, None);
        assert_eq!(m.clock(), Some(CaptureClock::Unsynchronised));
        assert_eq!((m.clock_offset_ns, m.clock_bound_ns), (0, 0));
        assert_eq!(m.capture_on_receiver_ns(), None);
    }
}
