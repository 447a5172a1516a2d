//! Breathing: the trocar's rest position `r(t) = r₀ + â s(t)` moves along a unit axis â.
//!
//! Profiles of the displacement `s(t)` (m):
//! - `Sine`: `A sin(2π f t)` — 000 Sec. 3 uses A = 0.05 m, f = 5 Hz along z. That is 300
//!   breaths per minute with a peak speed 2πfA = 1.57 m/s and a peak acceleration
//!   (2πf)²A = 49 m/s² (5 g): far outside physiology (12–20 breaths/min, 5–15 mm) and beyond what
//!   a tool held through the wall can follow; we keep it only to reproduce the paper.
//! - `Harmonics`: `Σₖ aₖ cos(k ω t + φₖ)` with ω = 2π/T, plus an offset so that s(0) = 0.
//! - `Lujan`: the standard breathing-motion model of Lujan et al. (Med. Phys. 1999),
//!   `s(t) = A (1 − cos^{2n}(π t / T))`: exhale-to-inhale excursion A (peak to peak), period T
//!   (≈ 4 s), a longer end-exhale rest for larger n. It is a finite sum of harmonics
//!   (n = 2: `A (5/8 − ½ cos ωt − ⅛ cos 2ωt)`), evaluated in closed form here.
//! - `Waveform`: breathing that is not a sine — `A w(t)` with `w` a
//!   [`trocar_shared::respiration::Waveform`]: cycle-to-cycle period and amplitude variability,
//!   sighs, baseline drift, a breath hold, the Lujan shape or a ventilator's square-ish flow;
//!   seeded and deterministic, the same generator the synthetic camera's phantom uses
//!   (ranges and sources: docs/vision.md, "Breathing that is not a sine").

use nalgebra::Vector3;
use std::f64::consts::{PI, TAU};
use trocar_shared::respiration::Waveform;

/// At most this many harmonics (fixed size: no allocation on the hot path).
pub const MAX_HARMONICS: usize = 8;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BreathingProfile {
    None,
    Sine {
        amplitude: f64,
        frequency: f64,
    },
    Lujan {
        amplitude: f64,
        period: f64,
        exponent: u32,
    },
    Harmonics {
        period: f64,
        count: usize,
        amplitude: [f64; MAX_HARMONICS],
        phase: [f64; MAX_HARMONICS],
    },
    /// `amplitude · w(t)`: nominal peak-to-peak excursion (m) times the irregular waveform.
    Waveform {
        amplitude: f64,
        waveform: Waveform,
    },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Breathing {
    pub profile: BreathingProfile,
    /// Unit axis â (base frame).
    pub axis: Vector3<f64>,
}

impl Breathing {
    pub fn none() -> Self {
        Self {
            profile: BreathingProfile::None,
            axis: Vector3::z(),
        }
    }

    /// Displacement s(t) (m) and its rate ṡ(t) (m/s).
    pub fn displacement(&self, t: f64) -> (f64, f64) {
        match self.profile {
            BreathingProfile::None => (0.0, 0.0),
            BreathingProfile::Sine { amplitude, frequency } => {
                let w = TAU * frequency;
                let (s, c) = (w * t).sin_cos();
                (amplitude * s, amplitude * w * c)
            }
            BreathingProfile::Lujan {
                amplitude,
                period,
                exponent,
            } => {
                let x = PI * t / period;
                let (s, c) = x.sin_cos();
                let n = 2 * exponent as i32;
                let cn = c.powi(n);
                // d/dt cos^{2n}(x) = −2n cos^{2n−1}(x) sin(x) π/T
                let rate = amplitude * f64::from(n) * c.powi(n - 1) * s * PI / period;
                (amplitude * (1.0 - cn), rate)
            }
            BreathingProfile::Harmonics {
                period,
                count,
                amplitude,
                phase,
            } => {
                let w = TAU / period;
                let (mut s, mut v, mut s0) = (0.0, 0.0, 0.0);
                for k in 0..count {
                    let kw = (k + 1) as f64 * w;
                    let (sn, cs) = (kw * t + phase[k]).sin_cos();
                    s += amplitude[k] * cs;
                    v -= amplitude[k] * kw * sn;
                    s0 += amplitude[k] * phase[k].cos();
                }
                (s - s0, v)
            }
            BreathingProfile::Waveform { amplitude, waveform } => {
                let (s, v) = waveform.displacement(t);
                (amplitude * s, amplitude * v)
            }
        }
    }

    /// Rest position and velocity given the rest position `r0` at t = 0.
    pub fn rest(&self, r0: &Vector3<f64>, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let (s, v) = self.displacement(t);
        (r0 + self.axis * s, self.axis * v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use trocar_shared::respiration::BreathShape;

    #[test]
    fn an_irregular_waveform_moves_the_rest_position_along_the_axis_with_its_rate() {
        let waveform = Waveform {
            period_cv: 0.2,
            amplitude_cv: 0.1,
            sigh_every: 5,
            drift: 0.1,
            shape: BreathShape::Lujan { n: 2 },
            seed: 3,
            ..Waveform::default()
        };
        let b = Breathing {
            profile: BreathingProfile::Waveform {
                amplitude: 0.012,
                waveform,
            },
            axis: Vector3::new(0.0, 0.6, 0.8),
        };
        let r0 = Vector3::new(0.1, 0.2, 0.3);
        let mut excursion: f64 = 0.0;
        for k in 1..400 {
            let t = k as f64 * 0.1;
            let (r, v) = b.rest(&r0, t);
            let (s, _) = waveform.displacement(t);
            assert!((r - (r0 + b.axis * 0.012 * s)).norm() < 1e-15);
            let h = 1e-6;
            let num = (b.rest(&r0, t + h).0 - b.rest(&r0, t - h).0) / (2.0 * h);
            assert!((num - v).norm() < 1e-7, "rate at {t}: {v} vs {num}");
            excursion = excursion.max((r - r0).norm());
        }
        // Precondition: it breathes (a sigh reaches beyond the nominal 12 mm).
        assert!(excursion > 0.012, "excursion {excursion}");
    }
}
