//! One clock across two hosts (Breathing, item 3): the offset and drift between this host's
//! `CLOCK_MONOTONIC` and a peer's, from NTP-style four-timestamp exchanges, filtered.
//!
//! An exchange is t₁ (we send), t₂ (the peer receives), t₃ (the peer sends), t₄ (we receive);
//! t₁, t₄ on our clock, t₂, t₃ on the peer's. With θ = peer − ours and one-way delays d↑, d↓:
//!
//! ```text
//! θ̂ = ((t₂ − t₁) + (t₃ − t₄)) / 2 = θ + (d↑ − d↓) / 2,     δ = (t₄ − t₁) − (t₃ − t₂) = d↑ + d↓
//! ```
//!
//! so each exchange bounds the true offset within ±δ/2 (RFC 5905 §8), whatever the asymmetry.
//! The filter follows NTP's clock filter and Paxson's minimum-delay selection (Paxson, "On
//! calibrating measurements of packet transit times", SIGMETRICS 1998): of the last
//! [`WINDOW`] exchanges it keeps those whose delay is within `delay_margin_ns` of the smallest
//! (queueing only ever adds delay, and adds it asymmetrically), and fits θ(t) = θ₀ + ρ·(t − t_ref)
//! to them by least squares (ρ: the drift, ppm-scale). What it reports:
//!
//! * the offset at any time of ours, and the drift;
//! * `bound_ns`: half the smallest selected delay — the true offset at that exchange lies within
//!   it — plus the fit's residual spread, the uncertainty a consumer must add to every
//!   translated stamp;
//! * [`ClockSync::usable`]: enough exchanges, recent enough, and a bound small enough; without it
//!   a consumer must not use translated stamps (the daemon then predicts nothing and says so).
//!
//! Fixed-size state and no allocation: it can run in the control tick.

/// Exchanges kept (a ring): 64 at the 10 Hz of the link's probes is the last 6.4 s.
pub const WINDOW: usize = 64;

/// The four timestamps of one exchange (ns): t₁, t₄ ours, t₂, t₃ the peer's.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Exchange {
    /// We sent the probe (our clock).
    pub t1_ns: u64,
    /// The peer received it (its clock).
    pub t2_ns: u64,
    /// The peer sent the reply (its clock).
    pub t3_ns: u64,
    /// We received the reply (our clock).
    pub t4_ns: u64,
}

impl Exchange {
    /// θ̂ = ((t₂ − t₁) + (t₃ − t₄)) / 2, peer − ours (ns).
    pub fn offset_ns(&self) -> f64 {
        ((self.t2_ns as f64 - self.t1_ns as f64) + (self.t3_ns as f64 - self.t4_ns as f64)) / 2.0
    }

    /// δ = (t₄ − t₁) − (t₃ − t₂), the round trip without the peer's turnaround (ns); `None` for
    /// an exchange whose timestamps run backwards on either clock or whose peer turnaround
    /// exceeds the round trip (a forged or corrupted reply).
    pub fn delay_ns(&self) -> Option<u64> {
        let round_trip = self.t4_ns.checked_sub(self.t1_ns)?;
        let turnaround = self.t3_ns.checked_sub(self.t2_ns)?;
        round_trip.checked_sub(turnaround)
    }
}

/// Why an exchange was not taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejected {
    /// Timestamps that run backwards, or a turnaround longer than the round trip.
    Inconsistent,
    /// A round trip longer than `max_delay_ns`: it bounds the offset too loosely to help.
    TooSlow,
    /// t₁ not after the last exchange's: a replayed or reordered reply.
    NotNewer,
}

/// The filter's limits (`[udp.clock_sync]`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClockSyncConfig {
    /// Exchanges with a delay beyond this are dropped (ns). 5 ms: a LAN round trip is < 0.5 ms.
    pub max_delay_ns: u64,
    /// Exchanges within this of the smallest delay in the window are fitted (ns).
    pub delay_margin_ns: u64,
    /// Fewest selected exchanges before the offset is usable.
    pub min_exchanges: usize,
    /// Largest uncertainty (`bound_ns`) that is usable (ns). 0.2 ms: what the trocar prediction
    /// can absorb (15 mm/s × 0.2 ms = 3 µm).
    pub max_bound_ns: u64,
    /// Longest time since the newest exchange that is usable (ns): drift and a restarted peer
    /// make an old offset wrong.
    pub max_age_ns: u64,
}

impl Default for ClockSyncConfig {
    fn default() -> Self {
        Self {
            max_delay_ns: 5_000_000,
            delay_margin_ns: 100_000,
            min_exchanges: 4,
            max_bound_ns: 200_000,
            max_age_ns: 2_000_000_000,
        }
    }
}

impl ClockSyncConfig {
    /// Every limit positive, the exchanges within the window, the margin below the delay limit.
    pub fn validate(&self) -> Result<(), crate::FieldError> {
        let field = |name: &str, rule: &str| Err(crate::FieldError::new(format!("udp.clock_sync.{name}"), rule));
        if self.max_delay_ns == 0 || self.max_delay_ns > 1_000_000_000 {
            return field("max_delay_ns", "must be 1..=1000000000 (1 s)");
        }
        if self.delay_margin_ns > self.max_delay_ns {
            return field("delay_margin_ns", "must be <= max_delay_ns");
        }
        if !(1..=WINDOW).contains(&self.min_exchanges) {
            return field("min_exchanges", "must be 1..=64 (the window)");
        }
        if self.max_bound_ns == 0 || self.max_bound_ns > 1_000_000_000 {
            return field("max_bound_ns", "must be 1..=1000000000 (1 s)");
        }
        if self.max_age_ns == 0 {
            return field("max_age_ns", "must be > 0");
        }
        Ok(())
    }
}

/// The filtered offset at a reference time, with drift and uncertainty.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClockEstimate {
    /// Peer − ours at `reference_ns` (ns).
    pub offset_ns: f64,
    /// Our time the offset refers to (ns).
    pub reference_ns: u64,
    /// d(offset)/dt, dimensionless (1e-6 = 1 ppm).
    pub drift: f64,
    /// Uncertainty of a translated stamp (ns): half the smallest selected delay plus the fit's
    /// largest residual.
    pub bound_ns: f64,
    /// Exchanges the fit used.
    pub exchanges: usize,
    /// Our time of the newest exchange's reply (ns).
    pub newest_ns: u64,
}

impl ClockEstimate {
    /// Peer − ours at our time `at_ns`.
    pub fn offset_at(&self, at_ns: u64) -> f64 {
        self.offset_ns + self.drift * (at_ns as f64 - self.reference_ns as f64)
    }

    /// A stamp of the peer's clock on ours (ns, rounded; 0 if it would be before our zero).
    pub fn to_ours(&self, peer_ns: u64) -> u64 {
        // The offset at the stamp's own time: one fixed-point step is exact to drift², ~1e-12.
        let approx = peer_ns as f64 - self.offset_ns;
        let ours = peer_ns as f64 - self.offset_at(approx.max(0.0) as u64);
        ours.round().max(0.0) as u64
    }
}

/// The filter: a ring of the last [`WINDOW`] exchanges and the fit over the selected ones.
#[derive(Clone, Debug)]
pub struct ClockSync {
    config: ClockSyncConfig,
    ring: [(Exchange, u64); WINDOW],
    len: usize,
    next: usize,
    last_t1_ns: Option<u64>,
    estimate: Option<ClockEstimate>,
}

impl ClockSync {
    /// An empty filter.
    pub fn new(config: ClockSyncConfig) -> Self {
        Self {
            config,
            ring: [(Exchange::default(), 0); WINDOW],
            len: 0,
            next: 0,
            last_t1_ns: None,
            estimate: None,
        }
    }

    /// Take one exchange; on success the estimate is refitted.
    pub fn add(&mut self, e: Exchange) -> Result<(), Rejected> {
        let delay = e.delay_ns().ok_or(Rejected::Inconsistent)?;
        if delay > self.config.max_delay_ns {
            return Err(Rejected::TooSlow);
        }
        if self.last_t1_ns.is_some_and(|t| e.t1_ns <= t) {
            return Err(Rejected::NotNewer);
        }
        self.last_t1_ns = Some(e.t1_ns);
        self.ring[self.next] = (e, delay);
        self.next = (self.next + 1) % WINDOW;
        self.len = (self.len + 1).min(WINDOW);
        self.estimate = self.fit();
        Ok(())
    }

    /// Forget every exchange (the peer restarted: its clock's zero moved).
    pub fn reset(&mut self) {
        *self = Self::new(self.config);
    }

    /// The current estimate, usable or not.
    pub fn estimate(&self) -> Option<ClockEstimate> {
        self.estimate
    }

    /// The estimate if it may be used at our time `now_ns`: at least `min_exchanges` fitted,
    /// `bound_ns` within `max_bound_ns`, the newest exchange within `max_age_ns`.
    pub fn usable(&self, now_ns: u64) -> Option<ClockEstimate> {
        self.estimate.filter(|e| {
            e.exchanges >= self.config.min_exchanges
                && e.bound_ns <= self.config.max_bound_ns as f64
                && now_ns.saturating_sub(e.newest_ns) <= self.config.max_age_ns
        })
    }

    fn kept(&self) -> impl Iterator<Item = &(Exchange, u64)> {
        self.ring[..self.len].iter()
    }

    /// Least squares θ = θ₀ + ρ (t₄ − t_ref) over the exchanges within the delay margin of the
    /// smallest, t_ref the newest reply; a single exchange (or all at one time) fits θ₀ only.
    fn fit(&self) -> Option<ClockEstimate> {
        let min_delay = self.kept().map(|&(_, d)| d).min()?;
        let newest_ns = self.kept().map(|(e, _)| e.t4_ns).max()?;
        let limit = min_delay.saturating_add(self.config.delay_margin_ns);
        let selected = || self.kept().filter(move |&&(_, d)| d <= limit);
        let (mut n, mut st, mut so) = (0.0, 0.0, 0.0);
        for (e, _) in selected() {
            n += 1.0;
            st += e.t4_ns as f64 - newest_ns as f64;
            so += e.offset_ns();
        }
        let (mean_t, mean_o) = (st / n, so / n);
        let (mut stt, mut sto) = (0.0, 0.0);
        for (e, _) in selected() {
            let dt = e.t4_ns as f64 - newest_ns as f64 - mean_t;
            stt += dt * dt;
            sto += dt * (e.offset_ns() - mean_o);
        }
        // Drift needs a second of span: over less, the delay noise swamps a ppm-level slope.
        let drift = if stt > 0.0 && n >= 3.0 && stt / n > 0.25e18 {
            sto / stt
        } else {
            0.0
        };
        let offset_ns = mean_o - drift * mean_t;
        let residual = selected()
            .map(|(e, _)| (e.offset_ns() - offset_ns - drift * (e.t4_ns as f64 - newest_ns as f64)).abs())
            .fold(0.0, f64::max);
        Some(ClockEstimate {
            offset_ns,
            reference_ns: newest_ns,
            drift,
            bound_ns: min_delay as f64 / 2.0 + residual,
            exchanges: n as usize,
            newest_ns,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A peer whose clock is ours · (1 + drift) + offset, reached with the given one-way delays.
    struct Peer {
        offset_ns: f64,
        drift: f64,
    }

    impl Peer {
        fn clock(&self, ours_ns: f64) -> u64 {
            (ours_ns * (1.0 + self.drift) + self.offset_ns).round() as u64
        }

        /// True peer − ours at our time t.
        fn offset_at(&self, ours_ns: f64) -> f64 {
            ours_ns * self.drift + self.offset_ns
        }

        fn exchange(&self, t1: f64, up_ns: f64, turnaround_ns: f64, down_ns: f64) -> Exchange {
            let t2 = t1 + up_ns;
            let t3 = t2 + turnaround_ns;
            Exchange {
                t1_ns: t1 as u64,
                t2_ns: self.clock(t2),
                t3_ns: self.clock(t3),
                t4_ns: (t3 + down_ns) as u64,
            }
        }
    }

    /// A deterministic pseudo-random sequence in [0, 1) (splitmix64).
    fn uniform(state: &mut u64) -> f64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn one_exchange_bounds_the_offset_by_half_its_delay_whatever_the_asymmetry() {
        let peer = Peer {
            offset_ns: 300e9,
            drift: 0.0,
        };
        // All of a 400 µs round trip on the way up: the worst asymmetry.
        let e = peer.exchange(1e9, 400e3, 50e3, 0.0);
        assert_eq!(e.delay_ns(), Some(400_000));
        let err = e.offset_ns() - 300e9;
        assert!((err - 200e3).abs() < 2.0, "{err}");
        let mut sync = ClockSync::new(ClockSyncConfig::default());
        sync.add(e).unwrap();
        let est = sync.estimate().unwrap();
        assert!((est.offset_ns - 300e9).abs() <= est.bound_ns + 1.0);
    }

    #[test]
    fn queueing_delays_do_not_bias_the_fit_and_the_drift_is_recovered() {
        // 50 s of vision's CLOCK_MONOTONIC ahead (a time namespace) and 20 ppm fast; 10 Hz
        // probes over 6 s, each leg 60 µs plus, in one of three, up to 2 ms of one-sided queueing.
        let peer = Peer {
            offset_ns: 50e9,
            drift: 20e-6,
        };
        let mut sync = ClockSync::new(ClockSyncConfig::default());
        let mut rng = 7;
        let mut t = 100e9;
        for i in 0..60 {
            let queue = if i % 3 == 0 { 2e6 * uniform(&mut rng) } else { 0.0 };
            let jitter = 20e3 * uniform(&mut rng);
            sync.add(peer.exchange(t, 60e3 + queue, 30e3, 60e3 + jitter)).unwrap();
            t += 100e6;
        }
        let now = t as u64;
        let est = sync.usable(now).expect("usable after 6 s of exchanges");
        let err = est.offset_at(now) - peer.offset_at(now as f64);
        // The margin: the symmetric part of the delay cancels; what is left is the jitter's
        // asymmetry (≤ 10 µs) and the bound covers it.
        assert!(err.abs() < 15e3, "offset error {err} ns");
        assert!(
            err.abs() <= est.bound_ns,
            "error {err} outside the bound {}",
            est.bound_ns
        );
        assert!(est.bound_ns < 0.2e6, "bound {} ns", est.bound_ns);
        assert!((est.drift - 20e-6).abs() < 5e-6, "drift {}", est.drift);
        // A peer stamp translated: a capture 30 ms ago on the peer's clock.
        let capture_ours = now - 30_000_000;
        let translated = est.to_ours(peer.clock(capture_ours as f64));
        assert!((translated as f64 - capture_ours as f64).abs() < 15e3);
    }

    #[test]
    fn forged_replayed_and_slow_exchanges_are_refused_and_change_nothing() {
        let peer = Peer {
            offset_ns: -2e9,
            drift: 0.0,
        };
        let mut sync = ClockSync::new(ClockSyncConfig::default());
        for i in 0..5 {
            sync.add(peer.exchange(10e9 + i as f64 * 1e8, 50e3, 10e3, 50e3))
                .unwrap();
        }
        let before = sync.estimate();
        let good = peer.exchange(11e9, 50e3, 10e3, 50e3);
        // A reply whose turnaround exceeds the round trip, one whose stamps run backwards.
        let forged = Exchange {
            t3_ns: good.t2_ns + 10_000_000,
            ..good
        };
        assert_eq!(sync.add(forged), Err(Rejected::Inconsistent));
        let backwards = Exchange {
            t4_ns: good.t1_ns - 1,
            ..good
        };
        assert_eq!(sync.add(backwards), Err(Rejected::Inconsistent));
        assert_eq!(sync.add(peer.exchange(11e9, 4e6, 10e3, 2e6)), Err(Rejected::TooSlow));
        assert_eq!(sync.estimate(), before);
        sync.add(good).unwrap();
        assert_eq!(sync.add(good), Err(Rejected::NotNewer), "a replayed reply");
    }

    #[test]
    fn the_offset_is_unusable_before_enough_exchanges_when_old_and_when_loose() {
        let peer = Peer {
            offset_ns: 1e9,
            drift: 0.0,
        };
        let config = ClockSyncConfig::default();
        let mut sync = ClockSync::new(config);
        let mut t = 5e9;
        for _ in 0..config.min_exchanges - 1 {
            sync.add(peer.exchange(t, 50e3, 10e3, 50e3)).unwrap();
            t += 1e8;
        }
        assert!(sync.usable(t as u64).is_none(), "too few exchanges");
        sync.add(peer.exchange(t, 50e3, 10e3, 50e3)).unwrap();
        assert!(sync.usable(t as u64).is_some());
        assert!(
            sync.usable(t as u64 + config.max_age_ns + 1_000_000).is_none(),
            "too old"
        );
        // Only slow exchanges (1 ms round trips): the bound (0.5 ms) is too loose to use.
        let mut loose = ClockSync::new(config);
        for i in 0..8 {
            loose
                .add(peer.exchange(t + i as f64 * 1e8, 500e3, 10e3, 500e3))
                .unwrap();
        }
        let e = loose.estimate().unwrap();
        assert!(e.bound_ns > config.max_bound_ns as f64);
        assert!(loose.usable(t as u64 + 8e8 as u64).is_none());
    }
}
