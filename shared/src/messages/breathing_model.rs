//! `BreathingModel`: the respiratory motion predictor's state, published with every
//! [`super::TrocarEstimate`] so the control daemon can predict the trocar to its own tick.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use super::check;
use super::{ValidationError, SPEED_LIMIT_MPS, WORKSPACE_LIMIT_M};

/// Harmonics of the breathing frequency the model carries (fixed size: no allocation). Four
/// represent the Lujan profile up to n = 4 exactly (cos^{2n} has harmonics 1..n).
pub const MODEL_HARMONICS: usize = 4;

/// [`BreathingModel::kind`]: no periodic model; predict with the constant-velocity model.
pub const MODEL_CONSTANT_VELOCITY: u32 = 0;
/// [`BreathingModel::kind`]: a learned periodic model (a truncated Fourier series).
pub const MODEL_PERIODIC: u32 = 1;

/// Slowest breathing the model may describe, rad/s (2 breaths/min).
pub const MIN_OMEGA_RAD_S: f64 = std::f64::consts::TAU / 30.0;
/// Fastest, rad/s (60 breaths/min; the paper 000's 5 Hz sine is not breathing).
pub const MAX_OMEGA_RAD_S: f64 = std::f64::consts::TAU / 1.0;
/// Largest harmonic coefficient, m (a breath moves the wall by 5–15 mm).
const MAX_COEFFICIENT_M: f64 = 0.1;
/// Largest 1-σ model uncertainty, m, and its growth, m/s.
const MAX_MODEL_STD_M: f64 = 1.0;

/// The trocar as a function of the time `h` (s) since the estimate's `capture_ns`:
///
/// `p(h) = mean + drift·h + Σₖ cosₖ·cos(k ω h) + sinₖ·sin(k ω h)`, k = 1..=`harmonics`,
///
/// a truncated Fourier series on the breathing phase `ω h` with a local linear trend (the
/// baseline drift), fitted by vision to the recent measurements. Evaluated by
/// `trocar_shared::respiration::evaluate`; `kind` = [`MODEL_CONSTANT_VELOCITY`] means "no
/// periodic motion learned" and every other field is zero.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("trocar.BreathingModel.v1")]
pub struct BreathingModel {
    /// [`MODEL_CONSTANT_VELOCITY`] or [`MODEL_PERIODIC`].
    pub kind: u32,
    /// Harmonics used, `0..=MODEL_HARMONICS` (coefficients above it are zero).
    pub harmonics: u32,
    /// Breathing angular frequency ω, rad/s.
    pub omega_rad_s: f64,
    /// Constant term, m, robot base frame.
    pub mean_m: [f64; 3],
    /// Linear trend, m/s.
    pub drift_mps: [f64; 3],
    /// Cosine coefficients of harmonics 1..=4, m, per axis.
    pub cos_m: [[f64; 3]; MODEL_HARMONICS],
    /// Sine coefficients of harmonics 1..=4, m, per axis.
    pub sin_m: [[f64; 3]; MODEL_HARMONICS],
    /// 1-σ position uncertainty of `p(0)`, m (the fit's weighted residual).
    pub std_m: f64,
    /// Growth of that uncertainty with the horizon, m/s (`σ(h) = std_m + std_growth_mps·h`).
    pub std_growth_mps: f64,
}

impl BreathingModel {
    /// True when a periodic model was learned.
    pub fn is_periodic(&self) -> bool {
        self.kind == MODEL_PERIODIC
    }

    /// Finite and within range; unused harmonics zero; the constant-velocity kind all zero.
    /// Never allocates.
    pub fn validate(&self) -> Result<(), ValidationError> {
        let all = || {
            [self.omega_rad_s, self.std_m, self.std_growth_mps]
                .into_iter()
                .chain(self.mean_m)
                .chain(self.drift_mps)
                .chain(self.cos_m.into_iter().flatten())
                .chain(self.sin_m.into_iter().flatten())
        };
        check::require(all().all(f64::is_finite), "breathing", "must be finite")?;
        match self.kind {
            MODEL_CONSTANT_VELOCITY => check::require(
                self.harmonics == 0 && all().all(|x| x == 0.0),
                "breathing",
                "a constant-velocity model carries no coefficients (all must be 0)",
            ),
            MODEL_PERIODIC => {
                check::require(
                    self.harmonics as usize <= MODEL_HARMONICS,
                    "breathing.harmonics",
                    "must be <= MODEL_HARMONICS (4)",
                )?;
                check::in_range(
                    self.omega_rad_s,
                    MIN_OMEGA_RAD_S,
                    MAX_OMEGA_RAD_S,
                    "breathing.omega_rad_s",
                    "must be in 2π/30..=2π/1 rad/s (2–60 breaths/min)",
                )?;
                check::vec3(
                    &self.mean_m,
                    WORKSPACE_LIMIT_M,
                    ["breathing.mean_m[0]", "breathing.mean_m[1]", "breathing.mean_m[2]"],
                    "must be within ±3 m",
                )?;
                check::vec3(
                    &self.drift_mps,
                    SPEED_LIMIT_MPS,
                    [
                        "breathing.drift_mps[0]",
                        "breathing.drift_mps[1]",
                        "breathing.drift_mps[2]",
                    ],
                    "must be within ±5 m/s",
                )?;
                for (k, (c, s)) in self.cos_m.iter().zip(&self.sin_m).enumerate() {
                    let used = k < self.harmonics as usize;
                    for x in c.iter().chain(s) {
                        if used {
                            check::require(
                                x.abs() <= MAX_COEFFICIENT_M,
                                "breathing.cos_m/sin_m",
                                "must be within ±0.1 m",
                            )?;
                        } else {
                            check::require(*x == 0.0, "breathing.cos_m/sin_m", "must be 0 above `harmonics`")?;
                        }
                    }
                }
                check::in_range(
                    self.std_m,
                    0.0,
                    MAX_MODEL_STD_M,
                    "breathing.std_m",
                    "must be in 0..=1 m",
                )?;
                check::in_range(
                    self.std_growth_mps,
                    0.0,
                    MAX_MODEL_STD_M,
                    "breathing.std_growth_mps",
                    "must be in 0..=1 m/s",
                )
            }
            _ => Err(ValidationError {
                field: "breathing.kind",
                rule: "unknown code",
            }),
        }
    }
}
