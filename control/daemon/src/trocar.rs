//! The trocar the tick uses. Vision's estimates pass a gate (its own quality report, a speed
//! limit and a step limit: faster than breathing can move a trocar is rejected), the last good
//! one is kept and frozen when the input goes stale, and a fresh one is predicted to the tick
//! over a horizon measured on one clock at a time (docs/safety.md, "Vision input").
//!
//! The horizon of a vision sample is `now − capture` on this host's clock. Vision says on which
//! clock its capture stamp can be read here (`TrocarEstimate::clock`, the Breathing issue's "one
//! clock across PCs"): on one host it is ours; from another host vision adds the offset its clock
//! exchange with this daemon measured (`trocar_shared::clock_link`), within a bound of 0.2 ms;
//! without a usable offset the stamp is on a clock we cannot read, and the sample is **not
//! predicted at all** (the trocar is where the camera saw it) and the tick says so
//! (`clock_unsynchronised`). Never a difference of two hosts' clocks.
//!
//! Prediction over that horizon: with vision's respiratory motion model
//! ([`trocar_shared::respiration`], a Fourier series on the breathing phase learned online,
//! docs/vision.md "Respiratory motion predictor") the trocar is the model evaluated at the
//! horizon; without one (start-up, a cough, apnoea: vision publishes the constant-velocity
//! kind), or when the model disagrees with the constant-velocity prediction by more than
//! `gate.max_step_m` (a model vision should not have published), it is `p + v·horizon`.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use trocar_shared::messages::BreathingModel;
use trocar_shared::respiration;
use trocar_shared::{EstimateStatus, TrocarEstimate};

/// The gate's limits (`[trocar.gate]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrocarGateConfig {
    /// Largest 1-σ position uncertainty vision may report, any axis (m). An estimate less
    /// certain than the RCM error allowed (3 mm max) cannot keep that goal.
    pub max_std_m: f64,
    /// Fewest markers a measured (`Tracking`) estimate may use (vision's own default is 3).
    pub min_markers: u32,
    /// Largest mean reprojection error of a measured estimate (px; vision rejects above 2).
    pub max_reprojection_px: f64,
    /// Fastest trocar motion accepted (m/s), on vision's velocity and between samples.
    /// Breathing moves the abdominal wall at ≤ 15 mm/s (10 mm at 0.25 Hz, Lujan profile).
    pub max_speed_mps: f64,
    /// Largest step from where the last good sample predicts the trocar, beyond what
    /// `max_speed_mps` allows in the time between the two captures (m): noise and the
    /// constant-velocity model's error.
    pub max_step_m: f64,
    /// After a gap longer than `trocar.max_age_ms` (vision restarted, markers hidden), the
    /// farthest a new estimate may be from the last good one (m): a breath's excursion. Further
    /// is a jump (a wrong board, a re-initialised filter, the patient moved): never accepted,
    /// so the trocar freezes and then stops the arm (`trocar.stop_age_ms`).
    pub max_reacquire_m: f64,
}

impl Default for TrocarGateConfig {
    fn default() -> Self {
        Self {
            max_std_m: 0.003,
            min_markers: 3,
            max_reprojection_px: 2.0,
            max_speed_mps: 0.05,
            max_step_m: 0.005,
            max_reacquire_m: 0.012,
        }
    }
}

/// What vision says about its own estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VisionQuality {
    pub status: EstimateStatus,
    /// Largest 1-σ position uncertainty over the axes (m).
    pub std_max_m: f64,
    pub markers: u32,
    pub reprojection_px: f64,
}

/// Why the gate refused a candidate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rejection {
    /// Vision says the track is lost (not followed, not an event: the input goes stale).
    Lost,
    /// One of vision's own quality figures is out of bounds: (value, limit).
    Quality { value: f64, limit: f64 },
    /// Faster than a trocar moves: (speed m/s, limit).
    Speed { value: f64, limit: f64 },
    /// Too far from where the last good sample predicts it: (distance m, allowed).
    Step { value: f64, limit: f64 },
}

/// How usable the trocar is this tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TrocarStatus {
    Fresh,
    /// Older than `max_age` (or lost): the last good value is used.
    Frozen {
        age_s: f64,
    },
    /// Older than `stop_age`.
    Timeout {
        age_s: f64,
    },
    /// A candidate with NaN/Inf (never used).
    NonFinite,
    /// Nothing good received yet.
    Missing,
}

/// A trocar candidate: position, velocity, and the `CLOCK_MONOTONIC` stamp its age counts from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrocarCandidate {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    /// When it arrived, on this host's clock (its age counts from here).
    pub stamp_ns: u64,
    /// When the position was true (a camera frame's capture; `stamp_ns` for other sources), on
    /// our clock if `synchronised`, else on the sender's.
    pub capture_ns: u64,
    /// When the sender published it (its header stamp; `stamp_ns` for others), on the same clock
    /// as `capture_ns`.
    pub published_ns: u64,
    /// `capture_ns` and `published_ns` are on this host's clock (one host, or vision translated
    /// them with a usable offset). False: the sender's clock, which we cannot read.
    pub synchronised: bool,
    /// Vision's own quality report (`None`: a trusted source — the simulator, a registration).
    pub quality: Option<VisionQuality>,
    /// Vision's respiratory motion model, time origin `capture_ns` (the constant-velocity kind
    /// for other sources).
    pub breathing: BreathingModel,
}

impl TrocarCandidate {
    /// The candidate of a vision estimate that arrived at `arrival_ns` (our clock): its stamps
    /// translated to our clock where vision says they can be.
    pub fn from_estimate(e: &TrocarEstimate, arrival_ns: u64) -> Self {
        let capture_ours = e.capture_on_receiver_ns();
        let (capture_ns, published_ns) = match capture_ours {
            Some(capture) => (
                capture,
                capture.saturating_add(e.header.stamp_ns.saturating_sub(e.capture_ns)),
            ),
            None => (e.capture_ns, e.header.stamp_ns),
        };
        TrocarCandidate {
            position: Vector3::from(e.position_m),
            velocity: Vector3::from(e.velocity_mps),
            stamp_ns: arrival_ns,
            capture_ns,
            published_ns,
            synchronised: capture_ours.is_some(),
            breathing: e.breathing,
            quality: Some(VisionQuality {
                // A validated message's code decodes; a bad one counts as lost.
                status: e.status().unwrap_or(EstimateStatus::Lost),
                std_max_m: e.position_std_m.iter().copied().fold(0.0, f64::max),
                markers: e.markers_used,
                reprojection_px: e.reprojection_error_px,
            }),
        }
    }

    /// A trusted sample known now (the simulator, a fixed or registered trocar).
    pub fn at(position: Vector3<f64>, velocity: Vector3<f64>, now_ns: u64) -> Self {
        TrocarCandidate {
            position,
            velocity,
            stamp_ns: now_ns,
            capture_ns: now_ns,
            published_ns: now_ns,
            synchronised: true,
            quality: None,
            breathing: BreathingModel::default(),
        }
    }
}

/// The last good trocar sample.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Good {
    position: Vector3<f64>,
    velocity: Vector3<f64>,
    stamp_ns: u64,
    capture_ns: u64,
    published_ns: u64,
    synchronised: bool,
    breathing: BreathingModel,
}

/// How a fresh sample is predicted to the tick (`trocar.predict`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prediction {
    /// The sample as it is (no latency compensation).
    Off,
    /// `p + v·horizon`, ignoring vision's respiratory model.
    ConstantVelocity,
    /// Vision's respiratory model where it has one, else constant velocity.
    Breathing,
}

/// This tick's trocar.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrocarUpdate {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub status: TrocarStatus,
    /// A new candidate was refused this tick, and why.
    pub rejected: Option<Rejection>,
    /// The trocar in use is fresh but its capture is on a clock this host cannot read (vision
    /// on another host without a usable offset): it is not predicted.
    pub unsynchronised: bool,
}

/// Keeps the last good trocar and freezes at it when the input goes stale; optionally
/// extrapolates a fresh sample to now with its velocity (latency compensation).
#[derive(Clone, Debug)]
pub struct TrocarTracker {
    good: Option<Good>,
    /// The arrival stamp of the last candidate judged (each is judged once).
    judged_ns: Option<u64>,
    /// The last good sample bounds the next one's step (false after
    /// [`TrocarTracker::reacquire_anywhere`]).
    step_anchor: bool,
    max_age_ns: u64,
    stop_age_ns: u64,
    prediction: Prediction,
    gate: TrocarGateConfig,
    /// Ticks predicted with the respiratory model, and ticks where its prediction was refused
    /// (further than `gate.max_step_m` from the constant-velocity one).
    pub model_ticks: u64,
    pub model_refused: u64,
    /// Set when an update accepted a new sample, taken by the loop to measure the
    /// capture-to-torque latency.
    pub new_sample: Option<NewSample>,
}

/// A sample an update accepted, as the loop's latency measurement sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NewSample {
    /// Its stamps are on our clock.
    OnOurClock { capture_ns: u64, published_ns: u64 },
    /// Its stamps are on a clock we cannot read: no latency for it.
    Unsynchronised,
}

impl TrocarTracker {
    pub fn new(max_age_ms: f64, stop_age_ms: f64, predict: bool, gate: TrocarGateConfig) -> Self {
        Self {
            good: None,
            judged_ns: None,
            step_anchor: true,
            max_age_ns: (max_age_ms * 1e6) as u64,
            stop_age_ns: (stop_age_ms * 1e6) as u64,
            prediction: if predict {
                Prediction::Breathing
            } else {
                Prediction::Off
            },
            gate,
            model_ticks: 0,
            model_refused: 0,
            new_sample: None,
        }
    }

    /// The same tracker predicting the other way (the side-by-side measurement of the
    /// Breathing issue runs one of each on the same recorded inputs).
    pub fn with_prediction(mut self, prediction: Prediction) -> Self {
        self.prediction = prediction;
        self
    }

    /// Seed with a known-good value (fixed or registered trocar, or the start of a run).
    pub fn seed(&mut self, position: Vector3<f64>, now_ns: u64) {
        // A candidate from before the seed is older than it: never taken.
        self.judged_ns = Some(now_ns);
        self.good = Some(Good {
            position,
            velocity: Vector3::zeros(),
            stamp_ns: now_ns,
            capture_ns: now_ns,
            published_ns: now_ns,
            synchronised: true,
            breathing: BreathingModel::default(),
        });
    }

    /// Forget the last good sample's claim on the next one (an operator re-enabled the arm
    /// after a stop: the next estimate is taken wherever it is, if vision vouches for it).
    pub fn reacquire_anywhere(&mut self) {
        self.step_anchor = false;
    }

    /// Vision's quality figures against the gate.
    fn judge_quality(&self, q: &VisionQuality) -> Option<Rejection> {
        let g = &self.gate;
        let out = |value: f64, limit: f64| Some(Rejection::Quality { value, limit });
        match q.status {
            EstimateStatus::Lost => return Some(Rejection::Lost),
            EstimateStatus::Tracking => {
                if q.markers < g.min_markers {
                    return out(q.markers as f64, g.min_markers as f64);
                }
                // NaN fails too.
                if q.reprojection_px.is_nan() || q.reprojection_px > g.max_reprojection_px {
                    return out(q.reprojection_px, g.max_reprojection_px);
                }
            }
            // Coasting: markers and reprojection describe the frame that failed.
            EstimateStatus::Predicted => {}
        }
        if q.std_max_m.is_nan() || q.std_max_m > g.max_std_m {
            return out(q.std_max_m, g.max_std_m);
        }
        None
    }

    /// Speed and step against the last good sample (vision sources only).
    fn judge_motion(&self, c: &TrocarCandidate) -> Option<Rejection> {
        let g = &self.gate;
        let speed = c.velocity.norm();
        if speed > g.max_speed_mps {
            return Some(Rejection::Speed {
                value: speed,
                limit: g.max_speed_mps,
            });
        }
        let last = self.good.filter(|_| self.step_anchor)?;
        // Both captures on one clock (either ours, or the sender's). A gap longer than max_age,
        // a capture older than the last, or a change of clock (vision's offset became usable
        // or was lost) is a re-acquisition: bounded by a breath's excursion, not extrapolated
        // with a velocity that old.
        let dt_ns = c
            .capture_ns
            .checked_sub(last.capture_ns)
            .filter(|&d| d <= self.max_age_ns && c.synchronised == last.synchronised);
        let (expected, allowed) = match dt_ns {
            Some(d) => {
                let dt = d as f64 * 1e-9;
                (last.position + last.velocity * dt, g.max_step_m + g.max_speed_mps * dt)
            }
            None => (last.position, g.max_reacquire_m),
        };
        let step = (c.position - expected).norm();
        (step > allowed).then_some(Rejection::Step {
            value: step,
            limit: allowed,
        })
    }

    /// The trocar to use this tick.
    pub fn update(&mut self, candidate: Option<TrocarCandidate>, now_ns: u64) -> TrocarUpdate {
        let mut non_finite = false;
        let mut rejected = None;
        if let Some(c) = candidate {
            let finite = c.position.iter().chain(c.velocity.iter()).all(|x| x.is_finite());
            non_finite = !finite;
            let new = self.judged_ns.is_none_or(|s| c.stamp_ns > s);
            if finite && new {
                self.judged_ns = Some(c.stamp_ns);
                rejected = c
                    .quality
                    .and_then(|q| self.judge_quality(&q).or_else(|| self.judge_motion(&c)));
                if rejected.is_none() {
                    self.good = Some(Good {
                        position: c.position,
                        velocity: c.velocity,
                        stamp_ns: c.stamp_ns,
                        capture_ns: c.capture_ns,
                        published_ns: c.published_ns,
                        synchronised: c.synchronised,
                        breathing: c.breathing,
                    });
                    self.new_sample = Some(if c.synchronised {
                        NewSample::OnOurClock {
                            capture_ns: c.capture_ns,
                            published_ns: c.published_ns,
                        }
                    } else {
                        NewSample::Unsynchronised
                    });
                    self.step_anchor = true;
                }
            }
        }
        let done = |position, velocity, status, unsynchronised| TrocarUpdate {
            position,
            velocity,
            status,
            rejected,
            unsynchronised,
        };
        let Some(g) = self.good else {
            let status = if non_finite {
                TrocarStatus::NonFinite
            } else {
                TrocarStatus::Missing
            };
            return done(Vector3::zeros(), Vector3::zeros(), status, false);
        };
        let age = now_ns.saturating_sub(g.stamp_ns);
        let age_s = age as f64 * 1e-9;
        let status = if non_finite {
            TrocarStatus::NonFinite
        } else if age > self.stop_age_ns {
            TrocarStatus::Timeout { age_s }
        } else if age > self.max_age_ns {
            TrocarStatus::Frozen { age_s }
        } else {
            TrocarStatus::Fresh
        };
        // The trocar in use is still the capture on a clock we cannot read while it is frozen:
        // a late frame does not end an unsynchronised episode (said once, not once per gap).
        let unsynchronised = !g.synchronised;
        // A frozen trocar does not move: its last velocity would extrapolate it away.
        if status != TrocarStatus::Fresh {
            return done(g.position, Vector3::zeros(), status, unsynchronised);
        }
        // Where the trocar is now, not where the camera saw it: on our clock (module doc), and
        // no further than max_age. A capture on a clock we cannot read is not predicted.
        if self.prediction == Prediction::Off || unsynchronised {
            return done(g.position, g.velocity, status, unsynchronised);
        }
        let horizon = now_ns.saturating_sub(g.capture_ns).min(self.max_age_ns) as f64 * 1e-9;
        let constant_velocity = g.position + g.velocity * horizon;
        if self.prediction == Prediction::Breathing && g.breathing.is_periodic() {
            let (p, v, _) = respiration::evaluate(&g.breathing, horizon);
            let (p, v) = (Vector3::from(p), Vector3::from(v));
            if (p - constant_velocity).norm() <= self.gate.max_step_m {
                self.model_ticks += 1;
                return done(p, v, status, false);
            }
            self.model_refused += 1;
        }
        done(constant_velocity, g.velocity, status, false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use trocar_shared::CaptureClock;

    const MS: u64 = 1_000_000;
    /// The vision host's clock runs 100 s ahead of ours (another PC).
    const SKEW_NS: u64 = 100_000 * MS;

    /// A vision estimate captured at `t_ms` of ours on a host whose clock runs `SKEW_NS` ahead,
    /// published 20 ms later, with `clock` as vision reports it (offset −skew when synchronised).
    fn estimate(t_ms: f64, position: Vector3<f64>, velocity: Vector3<f64>, clock: CaptureClock) -> TrocarEstimate {
        let capture = (t_ms * 1e6) as u64 + SKEW_NS;
        TrocarEstimate {
            header: trocar_shared::Header {
                seq: 1,
                stamp_ns: capture + 20 * MS,
            },
            capture_ns: capture,
            position_m: position.into(),
            velocity_mps: velocity.into(),
            position_std_m: [0.0005; 3],
            reprojection_error_px: 0.3,
            markers_used: 4,
            status: EstimateStatus::Tracking.code(),
            clock: clock.code(),
            clock_offset_ns: if clock == CaptureClock::Synchronised {
                -(SKEW_NS as i64)
            } else {
                0
            },
            clock_bound_ns: 50_000,
            ..Default::default()
        }
    }

    /// That estimate, synchronised, arriving 0.5 ms after its publication on our clock.
    fn sample(t_ms: f64, position: Vector3<f64>, velocity: Vector3<f64>) -> TrocarCandidate {
        let e = estimate(t_ms, position, velocity, CaptureClock::Synchronised);
        TrocarCandidate::from_estimate(&e, (t_ms * 1e6) as u64 + 20 * MS + MS / 2)
    }

    fn tracker() -> TrocarTracker {
        TrocarTracker::new(100.0, 500.0, true, TrocarGateConfig::default())
    }

    /// The Lujan breathing profile of the demo (10 mm, 4 s), as a trocar height and its rate.
    fn breathing(t_s: f64) -> (Vector3<f64>, Vector3<f64>) {
        let w = std::f64::consts::PI / 4.0;
        let c = (w * t_s).cos();
        let z = 0.010 * (1.0 - c.powi(6));
        let vz = 0.010 * 6.0 * c.powi(5) * (w * t_s).sin() * w;
        (Vector3::new(0.0, 0.0, z), Vector3::new(0.0, 0.0, vz))
    }

    #[test]
    fn breathing_at_30_fps_with_measurement_noise_is_accepted_throughout() {
        let mut t = tracker();
        let mut noise = 0.0003_f64;
        for k in 0..600 {
            let t_ms = k as f64 * 33.3;
            let (p, v) = breathing(t_ms * 1e-3);
            noise = -noise; // ±0.3 mm, alternating: the worst case for a step check
            let c = sample(t_ms, p + Vector3::new(noise, 0.0, noise), v);
            let u = t.update(Some(c), c.stamp_ns);
            assert_eq!(u.rejected, None, "frame {k} at {t_ms} ms refused");
            assert_eq!(u.status, TrocarStatus::Fresh);
        }
    }

    #[test]
    fn a_15_mm_jump_is_never_accepted_so_the_trocar_freezes_then_times_out() {
        let mut t = tracker();
        let p0 = Vector3::new(0.1, 0.2, 0.3);
        let mut now = 0;
        for k in 0..30 {
            let c = sample(k as f64 * 33.3, p0, Vector3::zeros());
            now = c.stamp_ns;
            assert_eq!(t.update(Some(c), now).rejected, None);
        }
        let jumped = p0 + Vector3::new(0.015, 0.0, 0.0);
        let mut statuses = Vec::new();
        for k in 30..60 {
            let c = sample(k as f64 * 33.3, jumped, Vector3::zeros());
            now = c.stamp_ns;
            let u = t.update(Some(c), now);
            assert!(
                matches!(u.rejected, Some(Rejection::Step { value, .. }) if (value - 0.015).abs() < 1e-9),
                "frame {k}: {u:?}"
            );
            // The trocar used stays where it was.
            assert_eq!(u.position, p0);
            statuses.push(u.status);
        }
        assert!(statuses.iter().any(|s| matches!(s, TrocarStatus::Frozen { .. })));
        assert!(
            matches!(statuses.last(), Some(TrocarStatus::Timeout { .. })),
            "{statuses:?}"
        );
        let _ = now;
        // After an operator re-enabled the arm, the new place is taken.
        t.reacquire_anywhere();
        let c = sample(61.0 * 33.3, jumped, Vector3::zeros());
        let u = t.update(Some(c), c.stamp_ns);
        assert_eq!(u.rejected, None);
        assert_eq!(u.status, TrocarStatus::Fresh);
    }

    #[test]
    fn after_a_gap_a_breaths_excursion_is_reacquired_and_more_is_not() {
        let p0 = Vector3::new(0.1, 0.2, 0.3);
        for (offset, accepted) in [(0.010, true), (0.014, false)] {
            let mut t = tracker();
            let c = sample(0.0, p0, Vector3::zeros());
            t.update(Some(c), c.stamp_ns);
            // Vision restarted 2 s later; the wall breathed meanwhile.
            let c = sample(2000.0, p0 + Vector3::new(0.0, 0.0, offset), Vector3::zeros());
            let u = t.update(Some(c), c.stamp_ns);
            assert_eq!(u.rejected.is_none(), accepted, "{offset} m after the gap: {u:?}");
        }
    }

    #[test]
    fn quality_figures_and_speed_beyond_the_gate_are_refused() {
        let p0 = Vector3::new(0.1, 0.2, 0.3);
        type Case = (&'static str, fn(&mut TrocarCandidate), bool);
        let cases: [Case; 7] = [
            ("σ 4 mm", |c| c.quality.as_mut().unwrap().std_max_m = 0.004, false),
            ("2 markers", |c| c.quality.as_mut().unwrap().markers = 2, false),
            ("2.5 px", |c| c.quality.as_mut().unwrap().reprojection_px = 2.5, false),
            (
                "NaN px",
                |c| c.quality.as_mut().unwrap().reprojection_px = f64::NAN,
                false,
            ),
            ("0.2 m/s", |c| c.velocity = Vector3::new(0.2, 0.0, 0.0), false),
            (
                "coasting with no markers",
                |c| {
                    let q = c.quality.as_mut().unwrap();
                    q.status = EstimateStatus::Predicted;
                    q.markers = 0;
                },
                true,
            ),
            ("a good fit", |_| {}, true),
        ];
        for (what, edit, accepted) in cases {
            let mut t = tracker();
            let c = sample(0.0, p0, Vector3::zeros());
            t.update(Some(c), c.stamp_ns);
            let mut c = sample(33.3, p0, Vector3::zeros());
            edit(&mut c);
            let u = t.update(Some(c), c.stamp_ns);
            assert_eq!(u.rejected.is_none(), accepted, "{what}: {u:?}");
            if !accepted {
                // Judged once: the same sample again raises nothing new.
                assert_eq!(t.update(Some(c), c.stamp_ns + MS).rejected, None, "{what}");
            }
        }
    }

    #[test]
    fn the_horizon_runs_from_the_capture_translated_to_our_clock_hop_included() {
        // Sender's clock 100 s ahead: untranslated, (now − capture) would be clamped to 0 or to
        // max_age. Translated, it is 20 ms in vision + 0.5 ms on the link + 2 ms since arrival.
        let mut t = tracker();
        let p = Vector3::new(0.1, 0.2, 0.3);
        let v = Vector3::new(0.0, 0.0, 0.01);
        let c = sample(1000.0, p, v);
        assert!(c.synchronised);
        assert_eq!(c.capture_ns, 1000 * MS);
        let now = c.stamp_ns + 2 * MS;
        let u = t.update(Some(c), now);
        let expected = p + v * 0.0225;
        assert!((u.position - expected).norm() < 1e-12, "{} vs {}", u.position, expected);
        assert!(!u.unsynchronised);
        // The latency sample is on our clock: capture → published is vision's 20 ms.
        assert_eq!(
            t.new_sample,
            Some(NewSample::OnOurClock {
                capture_ns: 1000 * MS,
                published_ns: 1020 * MS
            })
        );
    }

    #[test]
    fn without_a_usable_offset_nothing_is_predicted_and_the_update_says_so() {
        let mut t = tracker();
        let p = Vector3::new(0.1, 0.2, 0.3);
        let v = Vector3::new(0.0, 0.0, 0.01);
        let e = estimate(1000.0, p, v, CaptureClock::Unsynchronised);
        let c = TrocarCandidate::from_estimate(&e, 1020 * MS + MS / 2);
        assert!(!c.synchronised);
        let u = t.update(Some(c), c.stamp_ns + 2 * MS);
        assert_eq!(u.status, TrocarStatus::Fresh);
        // Where the camera saw it: no horizon can be measured across the two clocks.
        assert_eq!(u.position, p);
        assert!(u.unsynchronised);
        assert_eq!(t.new_sample, Some(NewSample::Unsynchronised));
        // A late frame freezes that trocar; it is still the unsynchronised capture, so the
        // episode (and its one `clock_unsynchronised` event) does not end with the gap.
        let frozen = t.update(None, c.stamp_ns + t.max_age_ns + 3 * MS);
        assert!(
            matches!(frozen.status, TrocarStatus::Frozen { .. }),
            "{:?}",
            frozen.status
        );
        assert!(frozen.unsynchronised);
        // Once vision's offset is usable, the next frame (captured 33 ms later) is predicted
        // again, its step checked as a re-acquisition (the clocks changed).
        let c = sample(1033.0, p + v * 0.033, v);
        let u = t.update(Some(c), c.stamp_ns + 2 * MS);
        assert_eq!(u.rejected, None);
        assert!(!u.unsynchronised);
        assert!((u.position - (p + v * (0.033 + 0.0225))).norm() < 1e-12);
    }

    /// A model of the demo's Lujan breathing as vision would publish it at capture time
    /// `t_s`: the exact series of `breathing` (cos⁶ = harmonics 1..3), phase-shifted to `t_s`.
    fn lujan_model(t_s: f64) -> BreathingModel {
        // 0.010·(1 − cos⁶(πt/4)) = 0.010·(1 − (10 + 15 cos ωt + 6 cos 2ωt + cos 3ωt)/32), ω = π/2.
        let w = std::f64::consts::FRAC_PI_2;
        let mut m = BreathingModel {
            kind: trocar_shared::respiration::MODEL_PERIODIC,
            harmonics: 3,
            omega_rad_s: w,
            mean_m: [0.0, 0.0, 0.010 * (1.0 - 10.0 / 32.0)],
            std_m: 1e-4,
            ..Default::default()
        };
        for (k, a) in [15.0, 6.0, 1.0].into_iter().enumerate() {
            let phase = (k + 1) as f64 * w * t_s;
            // cos(kω(t_s + h)) = cos(kωt_s) cos(kωh) − sin(kωt_s) sin(kωh)
            m.cos_m[k][2] = -0.010 * a / 32.0 * phase.cos();
            m.sin_m[k][2] = 0.010 * a / 32.0 * phase.sin();
        }
        m
    }

    #[test]
    fn with_a_breathing_model_the_sharp_inhale_is_predicted_where_constant_velocity_overshoots() {
        // Capture at 1.5 s (the inhale's steepest curvature), horizon 22.5 ms. Vision's
        // constant-velocity Kalman filter lags on the curve: its position and velocity are
        // about those of 60 ms earlier (the model does not use them).
        let t_ms = 1500.0;
        let (p, v) = breathing(t_ms * 1e-3 - 0.060);
        let mut c = sample(t_ms, p, v);
        c.breathing = lujan_model(t_ms * 1e-3);
        let now = c.stamp_ns + 2 * MS;
        let (truth, _) = breathing(t_ms * 1e-3 + 0.0225);
        let mut model = tracker();
        let mut cv = tracker().with_prediction(Prediction::ConstantVelocity);
        let um = model.update(Some(c), now);
        let uc = cv.update(Some(c), now);
        let (em, ec) = ((um.position - truth).norm(), (uc.position - truth).norm());
        // Precondition: constant velocity is off here (> 10 µm; 22 µm measured); the model is exact.
        assert!(ec > 1e-5, "constant velocity error {ec} m: not a curved stretch");
        assert!(em < 1e-9, "model error {em} m");
        assert_eq!((model.model_ticks, cv.model_ticks), (1, 0));
    }

    #[test]
    fn a_model_far_from_the_constant_velocity_prediction_is_refused() {
        let p = Vector3::new(0.1, 0.2, 0.3);
        let mut c = sample(1000.0, p, Vector3::zeros());
        c.breathing = BreathingModel {
            kind: trocar_shared::respiration::MODEL_PERIODIC,
            omega_rad_s: 1.0,
            mean_m: [0.1, 0.2, 0.31],
            ..Default::default()
        };
        let mut t = tracker();
        let u = t.update(Some(c), c.stamp_ns + MS);
        // 10 mm away > max_step_m (5 mm): the constant-velocity trocar (v = 0) is used.
        assert_eq!(u.position, p);
        assert_eq!((t.model_ticks, t.model_refused), (0, 1));
    }
}
