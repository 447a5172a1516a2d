//! One time base for a recording: the wall clock at the process's start plus the time elapsed
//! on its monotonic clock. Every message's own timestamp and its MCAP log time come from here,
//! so the channels of one recording (and the daemon's and vision's recordings side by side)
//! share one clock.

use foxglove::messages::Timestamp;

/// The recording's time base: the wall clock and the monotonic clock read together at start.
#[derive(Clone, Copy, Debug)]
pub struct RunClock {
    start_wall_ns: u64,
    start_mono_ns: u64,
}

impl RunClock {
    /// Time 0 is now.
    pub fn starting_now() -> Self {
        Self {
            start_wall_ns: trocar_shared::clock::realtime_ns(),
            start_mono_ns: trocar_shared::clock::monotonic_ns(),
        }
    }

    /// Nanoseconds since the Unix epoch of run time `time_s` (seconds since the start; the
    /// daemon's tick time).
    pub fn ns(&self, time_s: f64) -> u64 {
        self.start_wall_ns + (time_s.max(0.0) * 1e9) as u64
    }

    /// Nanoseconds since the Unix epoch of a CLOCK_MONOTONIC reading of this host (a camera
    /// frame's capture time); readings before the start map to the start.
    pub fn ns_at_monotonic(&self, mono_ns: u64) -> u64 {
        self.start_wall_ns + mono_ns.saturating_sub(self.start_mono_ns)
    }

    /// Run time `time_s` as a Foxglove timestamp.
    pub fn stamp(&self, time_s: f64) -> Timestamp {
        timestamp(self.ns(time_s))
    }
}

/// Nanoseconds since the Unix epoch as a Foxglove timestamp.
pub fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_time_and_monotonic_readings_map_onto_the_same_instant() {
        let clock = RunClock {
            start_wall_ns: 1_700_000_000_000_000_000,
            start_mono_ns: 5_000_000_000,
        };
        assert_eq!(clock.ns(1.5), clock.ns_at_monotonic(6_500_000_000));
        assert_eq!(clock.ns_at_monotonic(1), clock.ns(0.0), "before the start: the start");
        let t = clock.stamp(2.25);
        assert_eq!(u64::from(t.sec()) * 1_000_000_000 + u64::from(t.nsec()), clock.ns(2.25));
    }
}
