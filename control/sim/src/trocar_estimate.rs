//! The trocar estimate the controller is given: the true trocar as a camera pipeline would
//! deliver it — sampled at a frame rate, late by its latency, with noise — instead of the truth
//! every cycle (`[trocar] estimate_rate_hz`, `estimate_delay_ms`, `estimate_noise_m`).
//!
//! Why: the controllers close a loop through the trocar estimate (002 eq. 3 aims the tool at it,
//! 001's RCM task pulls the shaft to it), and on the real stack that estimate is vision's, 20–50
//! ms late at 30 fps, of a wall the shaft itself pushes. A controller that is stable on the truth
//! can oscillate on that (docs/controllers.md, "The goals"). With rate and delay 0 (the default)
//! the estimate is the truth of this cycle plus noise, as before.
//!
//! `estimate_predict` adds what the daemon does with every vision sample by default
//! (`control/daemon/src/trocar.rs`): the constant-velocity prediction from the capture to this
//! cycle, p + v·(now − capture), with the velocity seen at the capture.

use nalgebra::Vector3;

use super::krc::NormalSource;
use trocar_controllers::interface::TrocarMotion;

/// Control cycles of history kept: 200 ms at up to 5 kHz.
const HISTORY: usize = 1024;

/// Longest latency a scenario may ask for (ms).
pub const MAX_DELAY_MS: f64 = 200.0;

/// A frame-sampled, delayed, noisy view of the true trocar.
#[derive(Clone, Debug)]
pub struct TrocarEstimator {
    /// True (position, velocity) of the last `HISTORY` cycles, ring-indexed by cycle.
    history: Box<[(Vector3<f64>, Vector3<f64>); HISTORY]>,
    delay_cycles: usize,
    /// Cycles between frames; 0 = a new estimate every cycle.
    frame_cycles: u64,
    noise_m: f64,
    noise: NormalSource,
    /// Predict each held frame to the current cycle (p + v·age).
    predict: bool,
    control_dt: f64,
    held: TrocarMotion,
    /// The cycle whose truth the held frame shows.
    captured_at: u64,
}

impl TrocarEstimator {
    /// `rate_hz` 0 = every cycle; `delay_s` ≤ [`MAX_DELAY_MS`]; `control_dt` the cycle (s).
    pub fn new(rate_hz: f64, delay_s: f64, noise_m: f64, control_dt: f64, noise: NormalSource) -> Self {
        let delay_cycles = ((delay_s / control_dt).round() as usize).min(HISTORY - 1);
        let frame_cycles = if rate_hz > 0.0 {
            ((1.0 / (rate_hz * control_dt)).round() as u64).max(1)
        } else {
            0
        };
        Self {
            history: Box::new([(Vector3::zeros(), Vector3::zeros()); HISTORY]),
            delay_cycles,
            frame_cycles,
            noise_m,
            noise,
            predict: false,
            control_dt,
            held: TrocarMotion {
                position: Vector3::zeros(),
                velocity: Vector3::zeros(),
            },
            captured_at: 0,
        }
    }

    /// With `predict`, each frame predicted to the cycle with the daemon's constant-velocity
    /// model (module docs).
    pub fn predicting(mut self, predict: bool) -> Self {
        self.predict = predict;
        self
    }

    /// The estimate at control cycle `cycle` (counting from 0) given the truth now.
    pub fn observe(&mut self, cycle: u64, position: Vector3<f64>, velocity: Vector3<f64>) -> TrocarMotion {
        self.history[(cycle as usize) % HISTORY] = (position, velocity);
        let new_frame = self.frame_cycles == 0 || cycle.is_multiple_of(self.frame_cycles);
        if new_frame {
            // Before the history is filled the oldest truth is the first one.
            let back = (self.delay_cycles as u64).min(cycle) as usize;
            let (mut p, v) = self.history[((cycle as usize) + HISTORY - back) % HISTORY];
            if self.noise_m > 0.0 {
                for i in 0..3 {
                    p[i] += self.noise_m * self.noise.sample();
                }
            }
            self.held = TrocarMotion {
                position: p,
                velocity: v,
            };
            self.captured_at = cycle - back as u64;
        }
        if self.predict {
            let age = (cycle - self.captured_at) as f64 * self.control_dt;
            return TrocarMotion {
                position: self.held.position + self.held.velocity * age,
                velocity: self.held.velocity,
            };
        }
        self.held
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(cycle: u64) -> Vector3<f64> {
        Vector3::new(cycle as f64 * 1e-3, 0.0, 0.0)
    }

    #[test]
    fn without_rate_or_delay_the_estimate_is_this_cycles_truth() {
        let mut e = TrocarEstimator::new(0.0, 0.0, 0.0, 1e-3, NormalSource::new(1));
        for c in 0..50 {
            assert_eq!(e.observe(c, ramp(c), Vector3::x()).position, ramp(c));
        }
    }

    #[test]
    fn frames_are_held_between_captures_and_show_the_truth_of_one_latency_ago() {
        // 1 kHz control, 40 Hz frames (every 25 cycles), 30 ms late.
        let mut e = TrocarEstimator::new(40.0, 0.030, 0.0, 1e-3, NormalSource::new(1));
        for c in 0..200u64 {
            let p = e.observe(c, ramp(c), Vector3::x()).position;
            let frame = c - c % 25;
            let seen = frame.saturating_sub(30);
            assert_eq!(p, ramp(seen), "cycle {c}");
        }
    }

    #[test]
    fn with_prediction_a_constant_velocity_trocar_is_seen_where_it_is_now() {
        let mut e = TrocarEstimator::new(30.0, 0.035, 0.0, 1e-3, NormalSource::new(1)).predicting(true);
        for c in 0..300u64 {
            let seen = e.observe(c, ramp(c), Vector3::new(1.0, 0.0, 0.0));
            // Each frame shows a capture up to 35 ms old; predicted to now with the capture's
            // velocity, a constant-velocity trocar is seen exactly where it is.
            assert!((seen.position - ramp(c)).norm() < 1e-12, "cycle {c}: {}", seen.position);
        }
        let mut held = TrocarEstimator::new(30.0, 0.035, 0.0, 1e-3, NormalSource::new(1));
        assert!((held.observe(0, ramp(0), Vector3::x()).position - ramp(0)).norm() < 1e-15);
        let late = (36..300).map(|c| (held.observe(c, ramp(c), Vector3::x()).position - ramp(c)).norm());
        assert!(
            late.fold(0.0, f64::max) > 0.035,
            "without it the frame lags ≥ 35 ms of motion"
        );
    }

    #[test]
    fn noise_is_drawn_once_per_frame() {
        let mut e = TrocarEstimator::new(100.0, 0.0, 1e-4, 1e-3, NormalSource::new(7));
        let frames: Vec<Vector3<f64>> = (0..30)
            .map(|c| e.observe(c, Vector3::zeros(), Vector3::zeros()).position)
            .collect();
        for c in 0..30 {
            assert_eq!(frames[c], frames[c - c % 10], "held within a frame at cycle {c}");
        }
        assert_ne!(frames[0], frames[10]);
        assert!(frames.iter().all(|p| p.norm() < 1e-3 && p.norm() > 0.0));
    }
}
