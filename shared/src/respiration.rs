//! Respiratory motion, shared by the two sides of the link and by the two simulators.
//!
//! * [`evaluate`]: the trocar a [`BreathingModel`] predicts `h` seconds after its estimate's
//!   capture, and its velocity — what the control daemon computes in its 1 ms tick (no
//!   allocation, no loop beyond the fixed [`MODEL_HARMONICS`]).
//! * [`Waveform`]: breathing that is not a sine — a seeded, deterministic, stateless
//!   displacement `s(t)` with cycle-to-cycle period and amplitude variability, sighs, slow
//!   baseline drift, a breath hold, and either the Lujan shape or a ventilator's square-ish
//!   flow. The simulator (`trocar_sim::breathing`) and the synthetic camera
//!   (`trocar_vision::phantom`) both use it, so both move the same way. Ranges and their
//!   sources: docs/vision.md, "Breathing that is not a sine".

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

pub use crate::messages::breathing_model::{
    BreathingModel, MAX_OMEGA_RAD_S, MIN_OMEGA_RAD_S, MODEL_CONSTANT_VELOCITY, MODEL_HARMONICS, MODEL_PERIODIC,
};

/// Position (m) and velocity (m/s) of the model `h` s after capture, and the 1-σ uncertainty
/// (m) there. `cos(kωh)`, `sin(kωh)` by the angle-addition recurrence: one `sin_cos` per call.
pub fn evaluate(model: &BreathingModel, h: f64) -> ([f64; 3], [f64; 3], f64) {
    let w = model.omega_rad_s;
    let (s1, c1) = (w * h).sin_cos();
    let (mut sk, mut ck) = (s1, c1);
    let mut p = [0.0; 3];
    let mut v = [0.0; 3];
    for i in 0..3 {
        p[i] = model.mean_m[i] + model.drift_mps[i] * h;
        v[i] = model.drift_mps[i];
    }
    for k in 0..(model.harmonics as usize).min(MODEL_HARMONICS) {
        let kw = (k + 1) as f64 * w;
        for i in 0..3 {
            let (a, b) = (model.cos_m[k][i], model.sin_m[k][i]);
            p[i] += a * ck + b * sk;
            v[i] += kw * (b * ck - a * sk);
        }
        // cos((k+1)x), sin((k+1)x) from cos(kx), sin(kx).
        (sk, ck) = (sk * c1 + ck * s1, ck * c1 - sk * s1);
    }
    (p, v, model.std_m + model.std_growth_mps * h.abs())
}

/// The harmonics of `model` alone: its constant and trend set to zero (the breath's own motion,
/// without the level it rides on).
pub fn periodic_part(model: &BreathingModel) -> BreathingModel {
    BreathingModel {
        mean_m: [0.0; 3],
        drift_mps: [0.0; 3],
        ..*model
    }
}

/// The breath's own motion from `h1` to `h2` (s after the model's capture) beyond what
/// constant velocity at `h1` predicts: `(P(h₂) − P(h₁) − P′(h₁)·(h₂ − h₁), P′(h₂) − P′(h₁))`, P
/// the harmonics of `model` alone ([`periodic_part`]) — the known input of vision's aided
/// filter and the curvature of the respiratory model's increment form.
pub fn periodic_curvature(model: &BreathingModel, h1: f64, h2: f64) -> ([f64; 3], [f64; 3]) {
    let periodic = periodic_part(model);
    let (p1, v1, _) = evaluate(&periodic, h1);
    let (p2, v2, _) = evaluate(&periodic, h2);
    let dt = h2 - h1;
    (
        std::array::from_fn(|i| p2[i] - p1[i] - v1[i] * dt),
        std::array::from_fn(|i| v2[i] - v1[i]),
    )
}

/// The same trajectory with its time origin moved `dt` s later: `shift(m, dt)` at h equals
/// `m` at `h + dt` (a frame without a measurement republishes the last model on its capture).
pub fn shift(model: &BreathingModel, dt: f64) -> BreathingModel {
    let mut m = *model;
    let (s1, c1) = (model.omega_rad_s * dt).sin_cos();
    let (mut sk, mut ck) = (s1, c1);
    for i in 0..3 {
        m.mean_m[i] += model.drift_mps[i] * dt;
    }
    for k in 0..(model.harmonics as usize).min(MODEL_HARMONICS) {
        for i in 0..3 {
            let (a, b) = (model.cos_m[k][i], model.sin_m[k][i]);
            m.cos_m[k][i] = a * ck + b * sk;
            m.sin_m[k][i] = b * ck - a * sk;
        }
        (sk, ck) = (sk * c1 + ck * s1, ck * c1 - sk * s1);
    }
    m.std_m += model.std_growth_mps * dt.abs();
    m
}

/// The shape of one breath, on the cycle phase θ ∈ \[0, 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum BreathShape {
    /// Lujan et al. (Med. Phys. 1999): `1 − cos^{2n}(π θ)`; a sharp inhale and an end-exhale rest.
    Lujan {
        /// The exponent n (1..=6).
        n: u32,
    },
    /// A mechanical ventilator: inspiration for `1/(1 + ie_ratio)` of the cycle, filling with
    /// time constant `tau_fraction·T` (small: constant flow, a ramp; a pressure-controlled
    /// mode's decelerating flow for larger), then passive expiration with the same time constant.
    /// The flow (velocity) is square-ish: it jumps at both switch-overs.
    Ventilator {
        /// Expiration / inspiration time (1:2 is typical → 2.0).
        ie_ratio: f64,
        /// Time constant as a fraction of the period (0.02..=0.5).
        tau_fraction: f64,
    },
}

/// Breathing that is not a sine; `s(t)` is dimensionless, 1 = the nominal peak-to-peak
/// excursion (the caller scales it to metres along its axis).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Waveform {
    /// Mean period, s (ventilated: 3.75–6 s, 10–16 /min; free breathing 3–5 s).
    pub period_s: f64,
    /// Cycle-to-cycle coefficient of variation of the period (0..=0.3; free breathing 0.1–0.25,
    /// ventilated ≈ 0).
    pub period_cv: f64,
    /// Cycle-to-cycle coefficient of variation of the amplitude (0..=0.3).
    pub amplitude_cv: f64,
    /// The shape of one breath.
    pub shape: BreathShape,
    /// A breath is a sigh with probability `1/sigh_every` (0: never).
    pub sigh_every: u32,
    /// A sigh's amplitude relative to a normal breath (1..=4; physiological sighs ≈ 2).
    pub sigh_gain: f64,
    /// Amplitude of the slow baseline drift, same unit as `s` (peak).
    pub drift: f64,
    /// Period of the drift, s (≫ the breathing period).
    pub drift_period_s: f64,
    /// A breath hold (apnoea) starts here, s (ignored when `hold_s` is 0).
    pub hold_start_s: f64,
    /// Length of the hold, s; the motion stops where it was and then resumes.
    pub hold_s: f64,
    /// Where the random cycle-to-cycle variation comes from.
    pub seed: u64,
}

impl Default for Waveform {
    fn default() -> Self {
        Waveform {
            period_s: 4.0,
            period_cv: 0.0,
            amplitude_cv: 0.0,
            shape: BreathShape::Lujan { n: 3 },
            sigh_every: 0,
            sigh_gain: 2.0,
            drift: 0.0,
            drift_period_s: 60.0,
            hold_start_s: 0.0,
            hold_s: 0.0,
            seed: 0,
        }
    }
}

/// splitmix64: a uniform number in \[0, 1) from (seed, cycle, stream), so every cycle's
/// randomness is a pure function of its index (stateless, seekable, deterministic).
fn uniform(seed: u64, k: i64, stream: u64) -> f64 {
    let mut z = seed
        .wrapping_add((k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add(stream.wrapping_mul(0xD1B5_4A32_D192_ED03));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

impl Waveform {
    /// Checks the documented ranges; the error names the field under `prefix`.
    pub fn validate(&self, prefix: &str) -> Result<(), crate::FieldError> {
        let bad = |field: &str, rule: &str, v: f64| {
            crate::field_error::fail(format!("{prefix}.{field}"), format!("{rule} (got {v})"))
        };
        let inr = |field: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                bad(field, &format!("must be in {lo}..={hi}"), v)
            }
        };
        inr("period_s", self.period_s, 1.0, 30.0)?;
        inr("period_cv", self.period_cv, 0.0, 0.3)?;
        inr("amplitude_cv", self.amplitude_cv, 0.0, 0.3)?;
        inr("sigh_gain", self.sigh_gain, 1.0, 4.0)?;
        inr("drift", self.drift.abs(), 0.0, 10.0)?;
        inr("drift_period_s", self.drift_period_s, 2.0 * self.period_s, 3600.0)?;
        inr("hold_start_s", self.hold_start_s, 0.0, 1e6)?;
        inr("hold_s", self.hold_s, 0.0, 600.0)?;
        match self.shape {
            BreathShape::Lujan { n } => inr("shape.n", f64::from(n), 1.0, 6.0),
            BreathShape::Ventilator { ie_ratio, tau_fraction } => {
                inr("shape.ie_ratio", ie_ratio, 0.5, 4.0)?;
                inr("shape.tau_fraction", tau_fraction, 0.02, 0.5)
            }
        }
    }

    /// Start of cycle k: `k T + δₖ`, δₖ uniform of width `j T` with `j = cv·√6`, so the period
    /// `T + δₖ₊₁ − δₖ` has the coefficient of variation `cv` and stays ≥ (1 − j) T > 0.
    fn cycle_start(&self, k: i64) -> f64 {
        let j = self.period_cv.min(0.3) * 6f64.sqrt();
        self.period_s * (k as f64 + j * (uniform(self.seed, k, 1) - 0.5))
    }

    /// Peak-to-peak of cycle k (relative): amplitude variability (uniform, CV `amplitude_cv`)
    /// times `sigh_gain` for a sigh.
    fn cycle_amplitude(&self, k: i64) -> f64 {
        let a = 1.0 + self.amplitude_cv * 12f64.sqrt() * (uniform(self.seed, k, 2) - 0.5);
        let sigh = self.sigh_every > 0 && uniform(self.seed, k, 3) < 1.0 / f64::from(self.sigh_every);
        if sigh {
            a * self.sigh_gain
        } else {
            a
        }
    }

    /// `s(t)` and `ds/dt` (1/s). Continuous in `s`; the ventilator's `ds/dt` jumps.
    pub fn displacement(&self, t: f64) -> (f64, f64) {
        // The hold freezes the breathing clock; the drift's clock keeps running.
        let (tb, running) = if self.hold_s > 0.0 && t >= self.hold_start_s {
            if t < self.hold_start_s + self.hold_s {
                (self.hold_start_s, false)
            } else {
                (t - self.hold_s, true)
            }
        } else {
            (t, true)
        };
        let k0 = (tb / self.period_s).floor() as i64;
        let k = [k0 - 1, k0, k0 + 1]
            .into_iter()
            .find(|&k| self.cycle_start(k) <= tb && tb < self.cycle_start(k + 1))
            .unwrap_or(k0);
        let start = self.cycle_start(k);
        let period = self.cycle_start(k + 1) - start;
        let amp = self.cycle_amplitude(k);
        let (s, ds) = shape(self.shape, (tb - start) / period, period);
        let wd = std::f64::consts::TAU / self.drift_period_s;
        let phase = std::f64::consts::TAU * uniform(self.seed, 0, 4);
        let (dsn, dcs) = (wd * t + phase).sin_cos();
        let drift = self.drift * (dsn - phase.sin());
        let rate = if running { amp * ds } else { 0.0 };
        (amp * s + drift, rate + self.drift * wd * dcs)
    }
}

/// One breath of unit peak-to-peak on the phase θ ∈ \[0, 1) of a cycle of `period` s: (s, ds/dt).
fn shape(shape: BreathShape, theta: f64, period: f64) -> (f64, f64) {
    match shape {
        BreathShape::Lujan { n } => {
            let n = 2 * n.clamp(1, 6) as i32;
            let (sn, cs) = (PI * theta).sin_cos();
            (1.0 - cs.powi(n), f64::from(n) * cs.powi(n - 1) * sn * PI / period)
        }
        BreathShape::Ventilator { ie_ratio, tau_fraction } => {
            let ti = period / (1.0 + ie_ratio);
            let te = period - ti;
            let tau = tau_fraction * period;
            let t = theta * period;
            if t < ti {
                let d = 1.0 - (-ti / tau).exp();
                ((1.0 - (-t / tau).exp()) / d, (-t / tau).exp() / (tau * d))
            } else {
                let d = 1.0 - (-te / tau).exp();
                let e = (-(t - ti) / tau).exp();
                ((e - (-te / tau).exp()) / d, -e / (tau * d))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evaluate_matches_the_series_and_its_derivative() {
        let mut m = BreathingModel {
            kind: MODEL_PERIODIC,
            harmonics: 3,
            omega_rad_s: 1.7,
            mean_m: [0.1, 0.2, 0.3],
            drift_mps: [0.001, 0.0, -0.002],
            std_m: 1e-4,
            std_growth_mps: 1e-3,
            ..Default::default()
        };
        for k in 0..3 {
            m.cos_m[k] = [0.001 * k as f64, 0.002, -0.003 / (k + 1) as f64];
            m.sin_m[k] = [0.0005, -0.001 * k as f64, 0.004 / (k + 1) as f64];
        }
        m.validate().unwrap();
        for &h in &[0.0, 0.013, 0.7, 3.1] {
            let (p, v, s) = evaluate(&m, h);
            for i in 0..3 {
                let mut direct = m.mean_m[i] + m.drift_mps[i] * h;
                for k in 0..3 {
                    let a = (k + 1) as f64 * m.omega_rad_s * h;
                    direct += m.cos_m[k][i] * a.cos() + m.sin_m[k][i] * a.sin();
                }
                assert!((p[i] - direct).abs() < 1e-15, "h {h} axis {i}");
                let e = 1e-6;
                let num = (evaluate(&m, h + e).0[i] - evaluate(&m, h - e).0[i]) / (2.0 * e);
                assert!((v[i] - num).abs() < 1e-8, "velocity h {h} axis {i}");
            }
            assert!((s - (1e-4 + 1e-3 * h)).abs() < 1e-15);
            // The curvature ignores the constant and the trend, and is what is left of the
            // series after its value and slope at h.
            let (dp, dv) = periodic_curvature(&m, h, h + 0.4);
            let (p2, v2, _) = evaluate(&m, h + 0.4);
            for i in 0..3 {
                let cv = p[i] + v[i] * 0.4;
                assert!((dp[i] - (p2[i] - cv)).abs() < 1e-15, "curvature at {h}");
                assert!((dv[i] - (v2[i] - v[i])).abs() < 1e-15, "velocity change at {h}");
            }
            let moved = shift(&m, 0.4);
            let (pm, vm, _) = evaluate(&moved, h);
            let (pd, vd, _) = evaluate(&m, h + 0.4);
            for i in 0..3 {
                assert!(
                    (pm[i] - pd[i]).abs() < 1e-15 && (vm[i] - vd[i]).abs() < 1e-14,
                    "shift at {h}"
                );
            }
        }
    }

    #[test]
    fn a_model_out_of_range_names_its_field() {
        let periodic = BreathingModel {
            kind: MODEL_PERIODIC,
            harmonics: 2,
            omega_rad_s: 1.5,
            ..Default::default()
        };
        periodic.validate().unwrap();
        BreathingModel::default().validate().unwrap();
        let cases = [
            (BreathingModel { kind: 7, ..periodic }, "breathing.kind"),
            (
                BreathingModel {
                    harmonics: 5,
                    ..periodic
                },
                "breathing.harmonics",
            ),
            (
                BreathingModel {
                    omega_rad_s: 50.0,
                    ..periodic
                },
                "breathing.omega_rad_s",
            ),
            (
                BreathingModel {
                    std_m: -1.0,
                    ..periodic
                },
                "breathing.std_m",
            ),
            (
                BreathingModel {
                    omega_rad_s: f64::NAN,
                    ..periodic
                },
                "breathing",
            ),
            (
                BreathingModel {
                    omega_rad_s: 1.0,
                    ..BreathingModel::default()
                },
                "breathing",
            ),
        ];
        for (m, field) in cases {
            assert_eq!(m.validate().unwrap_err().field, field, "{m:?}");
        }
        let mut above = periodic;
        above.cos_m[3][0] = 0.001;
        assert_eq!(above.validate().unwrap_err().rule, "must be 0 above `harmonics`");
    }

    fn irregular() -> Waveform {
        Waveform {
            period_cv: 0.2,
            amplitude_cv: 0.15,
            sigh_every: 8,
            drift: 0.1,
            drift_period_s: 40.0,
            hold_start_s: 30.0,
            hold_s: 6.0,
            seed: 11,
            ..Waveform::default()
        }
    }

    #[test]
    fn the_waveform_is_continuous_its_rate_is_its_derivative_and_it_is_deterministic() {
        for w in [
            irregular(),
            Waveform {
                shape: BreathShape::Ventilator {
                    ie_ratio: 2.0,
                    tau_fraction: 0.05,
                },
                ..irregular()
            },
        ] {
            w.validate("breathing.waveform").unwrap();
            let mut t = 1e-4;
            let mut boundaries = 0;
            let mut cycle = 0;
            while t < 60.0 {
                let (s, ds) = w.displacement(t);
                // Continuous: over 1 µs it moves by less than the steepest flow allows (≪ a
                // breath); at a cycle boundary a discontinuity would be a whole breath.
                let next = w.displacement(t + 1e-6).0;
                assert!((next - s).abs() < 1e-4, "jump at {t}: {s} → {next}");
                let k = (0..20).rev().find(|&k| w.cycle_start(k) <= t).unwrap_or(0);
                if k != cycle {
                    boundaries += 1;
                    cycle = k;
                    let b = w.cycle_start(k) + if t > w.hold_start_s { w.hold_s } else { 0.0 };
                    let (l, r) = (w.displacement(b - 1e-9).0, w.displacement(b + 1e-9).0);
                    assert!((l - r).abs() < 1e-6, "jump at the cycle start {b}: {l} → {r}");
                }
                let e = 1e-7;
                let num = (w.displacement(t + e).0 - w.displacement(t - e).0) / (2.0 * e);
                // Away from the ventilator's switch-overs the rate is the derivative.
                if (num - ds).abs() > 1e-4 * (1.0 + ds.abs()) {
                    assert!(
                        matches!(w.shape, BreathShape::Ventilator { .. }),
                        "rate at {t}: {ds} vs {num}"
                    );
                }
                t += 3.7e-3;
            }
            assert!(boundaries > 10, "only {boundaries} cycle boundaries crossed");
            assert_eq!(w.displacement(17.3), w.displacement(17.3));
        }
    }

    #[test]
    fn the_period_varies_by_its_cv_sighs_happen_and_the_hold_holds() {
        let w = Waveform {
            hold_s: 0.0,
            sigh_every: 0,
            ..irregular()
        };
        let periods: Vec<f64> = (0..400).map(|k| w.cycle_start(k + 1) - w.cycle_start(k)).collect();
        let n = periods.len() as f64;
        let mean = periods.iter().sum::<f64>() / n;
        let cv = (periods.iter().map(|p| (p - mean).powi(2)).sum::<f64>() / n).sqrt() / mean;
        // 400 cycles: the sample CV is within 15 % of 0.2.
        assert!((cv - 0.2).abs() < 0.03, "period cv {cv}");
        assert!(periods.iter().all(|&p| p > 0.3 * w.period_s));
        let with_sighs = irregular();
        let sighs = (0..400).filter(|&k| with_sighs.cycle_amplitude(k) > 1.6).count();
        // 1 in 8 on average: 50 expected.
        assert!((30..75).contains(&sighs), "{sighs} sighs in 400 breaths");
        let h = irregular();
        let (a, _) = h.displacement(31.0);
        let (b, rate) = h.displacement(34.0);
        let drift = h.drift * (std::f64::consts::TAU / 40.0) * 3.0;
        assert!((a - b).abs() <= drift + 1e-9, "held {a} → {b}");
        assert!(rate.abs() <= h.drift * std::f64::consts::TAU / 40.0 + 1e-12);
    }
}
