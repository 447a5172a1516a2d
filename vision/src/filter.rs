//! Constant-velocity Kalman filter for the trocar position, with Mahalanobis outlier gating.
//!
//! Why a Kalman filter and not a one-euro filter (Casiez et al., CHI 2012): the control daemon
//! needs *velocity* (to extrapolate the 30–60 Hz estimate to its 1 kHz tick) and an
//! *uncertainty* (to decide whether to trust it), and the vision side needs a *statistical
//! gate* to drop a flipped or mis-detected pose. The one-euro filter gives none of the three: its
//! derivative is a side product low-passed by a fixed cutoff, it has no covariance, and an
//! outlier can only be clipped by an ad-hoc threshold. The CV Kalman filter is a type-2 tracker
//! (a ramp is followed without bias), so on a 0.25 Hz breathing sine its position *and*
//! velocity error is second order in ω/ω_n (ω_n ≈ (q/(σ²·Δt))^¼ the filter bandwidth), and each
//! measurement enters with its own covariance from the PnP Jacobian.
//!
//! Model (x = [p; v] ∈ ℝ⁶, continuous white-noise acceleration of spectral density q):
//! x⁺ = F x, F = [I Δt·I; 0 I], Q = q·[Δt³/3·I Δt²/2·I; Δt²/2·I Δt·I]; z = p + n, n ~ N(0, R).
//! Gate: d² = yᵀ S⁻¹ y with y = z − p̂, S = P_pp + R; reject if d² > `gate_chi2` (χ²₃; 16.27 is the
//! 99.9 % quantile). After `max_consecutive_rejects` rejects in a row the filter re-initialises on
//! the measurement: a real jump (the board was re-taped) must not be gated out forever.

use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use trocar_shared::field_error::fail;
use trocar_shared::FieldError;

/// Tuning of [`TrocarFilter`]; defaults are the ones the breathing test is run with.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Spectral density q of the white-noise acceleration, m²/s³.
    pub process_noise: f64,
    /// Lower bound on the measurement standard deviation per axis, m (the PnP covariance
    /// ignores calibration error, so it is floored).
    pub measurement_std_floor_m: f64,
    /// χ²₃ threshold on the innovation's squared Mahalanobis distance.
    pub gate_chi2: f64,
    /// Re-initialise after this many consecutive gated measurements.
    pub max_consecutive_rejects: u32,
    /// An estimate older than this (no accepted measurement) is reported lost, s.
    pub max_coast_s: f64,
    /// Initial velocity standard deviation, m/s.
    pub initial_velocity_std_mps: f64,
    /// The respiratory motion predictor fed by the accepted measurements
    /// (`[filter.breathing]`, [`crate::respiration`]).
    pub breathing: crate::respiration::PredictorConfig,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            process_noise: 2e-5,
            measurement_std_floor_m: 5e-5,
            gate_chi2: 16.27,
            max_consecutive_rejects: 5,
            max_coast_s: 0.25,
            initial_velocity_std_mps: 0.05,
            breathing: Default::default(),
        }
    }
}

impl FilterConfig {
    /// Checks ranges; the error names the field (`filter.<key>`).
    pub fn validate(&self) -> Result<(), FieldError> {
        let pos = |v: f64, name: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                fail(format!("filter.{name}"), format!("must be finite and > 0 (got {v})"))
            }
        };
        pos(self.process_noise, "process_noise")?;
        pos(self.measurement_std_floor_m, "measurement_std_floor_m")?;
        pos(self.gate_chi2, "gate_chi2")?;
        pos(self.max_coast_s, "max_coast_s")?;
        pos(self.initial_velocity_std_mps, "initial_velocity_std_mps")?;
        if self.max_consecutive_rejects == 0 {
            return fail("filter.max_consecutive_rejects", "must be >= 1");
        }
        self.breathing.validate()
    }
}

/// What happened to one measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UpdateOutcome {
    /// First measurement (or re-initialisation after repeated rejects).
    Initialized,
    Accepted {
        mahalanobis2: f64,
    },
    /// Outside the gate: the state was only predicted.
    Rejected {
        mahalanobis2: f64,
    },
    /// Timestamp not after the previous one.
    OutOfOrder,
}

/// Filtered trocar state at a capture time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilteredEstimate {
    pub capture_ns: u64,
    pub position_m: Vector3<f64>,
    pub velocity_mps: Vector3<f64>,
    pub position_cov: Matrix3<f64>,
    pub velocity_cov: Matrix3<f64>,
}

impl FilteredEstimate {
    pub fn position_std_m(&self) -> Vector3<f64> {
        self.position_cov.diagonal().map(|v| v.max(0.0).sqrt())
    }
}

/// The filter state (x, P) and its last time stamp.
#[derive(Debug, Clone)]
pub struct TrocarFilter {
    config: FilterConfig,
    x: Vector6<f64>,
    p: Matrix6<f64>,
    last_ns: Option<u64>,
    last_accepted_ns: Option<u64>,
    consecutive_rejects: u32,
}

impl TrocarFilter {
    pub fn new(config: FilterConfig) -> Self {
        TrocarFilter {
            config,
            x: Vector6::zeros(),
            p: Matrix6::identity(),
            last_ns: None,
            last_accepted_ns: None,
            consecutive_rejects: 0,
        }
    }

    pub fn config(&self) -> &FilterConfig {
        &self.config
    }

    /// Forgets everything (next measurement initialises).
    pub fn reset(&mut self) {
        *self = TrocarFilter::new(self.config);
    }

    fn floored(&self, r: &Matrix3<f64>) -> Matrix3<f64> {
        let f = self.config.measurement_std_floor_m.powi(2);
        let mut r = (r + r.transpose()) * 0.5;
        for i in 0..3 {
            if !r[(i, i)].is_finite() || r[(i, i)] < f {
                r[(i, i)] = f;
            }
        }
        if r.iter().any(|v| !v.is_finite()) {
            return Matrix3::identity() * f;
        }
        r
    }

    fn initialize(&mut self, t_ns: u64, z: &Vector3<f64>, r: &Matrix3<f64>) {
        self.x = Vector6::new(z.x, z.y, z.z, 0.0, 0.0, 0.0);
        self.p = Matrix6::zeros();
        self.p.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
        let vv = self.config.initial_velocity_std_mps.powi(2);
        self.p
            .fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * vv));
        self.last_ns = Some(t_ns);
        self.last_accepted_ns = Some(t_ns);
        self.consecutive_rejects = 0;
    }

    fn predicted(&self, dt: f64) -> (Vector6<f64>, Matrix6<f64>) {
        let mut f = Matrix6::identity();
        f.fixed_view_mut::<3, 3>(0, 3).copy_from(&(Matrix3::identity() * dt));
        let q = self.config.process_noise;
        let i = Matrix3::<f64>::identity();
        let mut qm = Matrix6::zeros();
        qm.fixed_view_mut::<3, 3>(0, 0).copy_from(&(i * (q * dt.powi(3) / 3.0)));
        qm.fixed_view_mut::<3, 3>(0, 3).copy_from(&(i * (q * dt.powi(2) / 2.0)));
        qm.fixed_view_mut::<3, 3>(3, 0).copy_from(&(i * (q * dt.powi(2) / 2.0)));
        qm.fixed_view_mut::<3, 3>(3, 3).copy_from(&(i * (q * dt)));
        (f * self.x, f * self.p * f.transpose() + qm)
    }

    /// Predicts to `t_ns` and fuses the measurement `z` (m) with covariance `r` (m²).
    pub fn update(&mut self, t_ns: u64, z: &Vector3<f64>, r: &Matrix3<f64>) -> UpdateOutcome {
        let r = self.floored(r);
        if !z.iter().all(|v| v.is_finite()) {
            return UpdateOutcome::Rejected {
                mahalanobis2: f64::INFINITY,
            };
        }
        let Some(last) = self.last_ns else {
            self.initialize(t_ns, z, &r);
            return UpdateOutcome::Initialized;
        };
        if t_ns <= last {
            return UpdateOutcome::OutOfOrder;
        }
        let dt = (t_ns - last) as f64 * 1e-9;
        let (x, p) = self.predicted(dt);
        let y = z - x.fixed_rows::<3>(0);
        let s = p.fixed_view::<3, 3>(0, 0) + r;
        let Some(s_inv) = s.try_inverse() else {
            self.initialize(t_ns, z, &r);
            return UpdateOutcome::Initialized;
        };
        let d2 = (y.transpose() * s_inv * y)[(0, 0)];
        self.last_ns = Some(t_ns);
        if d2 > self.config.gate_chi2 {
            self.x = x;
            self.p = p;
            self.consecutive_rejects += 1;
            if self.consecutive_rejects >= self.config.max_consecutive_rejects {
                self.initialize(t_ns, z, &r);
                return UpdateOutcome::Initialized;
            }
            return UpdateOutcome::Rejected { mahalanobis2: d2 };
        }
        // K = P Hᵀ S⁻¹ (6×3); Joseph form keeps P symmetric positive definite.
        let k: SMatrix<f64, 6, 3> = p.fixed_view::<6, 3>(0, 0) * s_inv;
        self.x = x + k * y;
        let mut h = SMatrix::<f64, 3, 6>::zeros();
        h.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
        let ikh = Matrix6::identity() - k * h;
        self.p = ikh * p * ikh.transpose() + k * r * k.transpose();
        self.last_accepted_ns = Some(t_ns);
        self.consecutive_rejects = 0;
        UpdateOutcome::Accepted { mahalanobis2: d2 }
    }

    /// Where the filter predicts the trocar at `t_ns` from its last state (`p + v·Δt`), without
    /// changing it: the constant-velocity rival of the respiratory predictor.
    pub fn predicted_position(&self, t_ns: u64) -> Option<Vector3<f64>> {
        let last = self.last_ns?;
        let dt = t_ns.saturating_sub(last) as f64 * 1e-9;
        Some(self.x.fixed_rows::<3>(0) + self.x.fixed_rows::<3>(3) * dt)
    }

    /// Advances the time without a measurement (a frame with no usable pose).
    pub fn predict_to(&mut self, t_ns: u64) {
        if let Some(last) = self.last_ns {
            if t_ns > last {
                let (x, p) = self.predicted((t_ns - last) as f64 * 1e-9);
                self.x = x;
                self.p = p;
                self.last_ns = Some(t_ns);
            }
        }
    }

    /// The current state, or None if never initialised or the last accepted measurement is
    /// older than `max_coast_s` at `now_ns` (the caller then publishes "lost").
    pub fn estimate(&self, now_ns: u64) -> Option<FilteredEstimate> {
        let last = self.last_ns?;
        let accepted = self.last_accepted_ns?;
        if now_ns.saturating_sub(accepted) as f64 * 1e-9 > self.config.max_coast_s {
            return None;
        }
        Some(FilteredEstimate {
            capture_ns: last,
            position_m: self.x.fixed_rows::<3>(0).into_owned(),
            velocity_mps: self.x.fixed_rows::<3>(3).into_owned(),
            position_cov: self.p.fixed_view::<3, 3>(0, 0).into_owned(),
            velocity_cov: self.p.fixed_view::<3, 3>(3, 3).into_owned(),
        })
    }
}

/// Amplitude and phase of the least-squares fit a·sin(ωt) + b·cos(ωt) + c (used to measure
/// lag and velocity amplitude of a tracked breathing sine).
pub fn fit_sine(t: &[f64], y: &[f64], omega: f64) -> (f64, f64) {
    let mut ata = Matrix3::<f64>::zeros();
    let mut aty = Vector3::<f64>::zeros();
    for (&ti, &yi) in t.iter().zip(y) {
        let row = Vector3::new((omega * ti).sin(), (omega * ti).cos(), 1.0);
        ata += row * row.transpose();
        aty += row * yi;
    }
    let c = ata.try_inverse().map(|i| i * aty).unwrap_or_else(Vector3::zeros);
    ((c.x * c.x + c.y * c.y).sqrt(), c.y.atan2(c.x))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr_like::normal;

    /// Box–Muller so the test needs no extra crate.
    mod rand_distr_like {
        use rand::Rng;
        pub fn normal(rng: &mut impl Rng) -> f64 {
            let u1: f64 = rng.random_range(1e-12..1.0);
            let u2: f64 = rng.random_range(0.0..1.0);
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
    }

    struct Track {
        rms_mm: f64,
        lag_ms: f64,
        vel_amp_ratio: f64,
        vel_rms_rel: f64,
    }

    /// Breathing sine of `amp` (m) at `f` Hz along z, measured at 30 Hz with σ noise.
    fn run_breathing(amp: f64, f: f64, sigma: f64, outlier_every: usize) -> Track {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut filt = TrocarFilter::new(FilterConfig::default());
        let w = std::f64::consts::TAU * f;
        let (mut ts, mut est_p, mut est_v, mut true_v, mut err2) = (vec![], vec![], vec![], vec![], 0.0);
        let r = Matrix3::identity() * sigma * sigma;
        let n = 30 * 40;
        for k in 0..n {
            let t = k as f64 / 30.0;
            let truth = Vector3::new(0.5, 0.1, 0.3 + amp * (w * t).sin());
            let mut z = truth + Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)) * sigma;
            if outlier_every > 0 && k % outlier_every == outlier_every - 1 {
                z.x += 0.02;
            }
            let t_ns = 1_000_000_000 + (t * 1e9) as u64;
            filt.update(t_ns, &z, &r);
            let e = filt.estimate(t_ns).unwrap();
            if t > 5.0 {
                ts.push(t);
                est_p.push(e.position_m.z);
                est_v.push(e.velocity_mps.z);
                true_v.push(amp * w * (w * t).cos());
                err2 += (e.position_m - truth).norm_squared();
            }
        }
        let m = ts.len() as f64;
        let (_, ph_est) = fit_sine(&ts, &est_p, w);
        let (va, _) = fit_sine(&ts, &est_v, w);
        let vel_rms = (est_v.iter().zip(&true_v).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / m).sqrt();
        // True phase is 0 (pure sine): lag = −Δφ/ω.
        Track {
            rms_mm: (err2 / m).sqrt() * 1e3,
            lag_ms: -ph_est / w * 1e3,
            vel_amp_ratio: va / (amp * w),
            vel_rms_rel: vel_rms / (amp * w / 2f64.sqrt()),
        }
    }

    #[test]
    fn breathing_track_follows_with_small_lag_and_velocity_within_10_percent() {
        // 5 mm amplitude at 0.25 Hz, 0.1 mm measurement noise (what the detector gives at 0.4 m).
        let t = run_breathing(0.005, 0.25, 1e-4, 0);
        eprintln!(
            "rms {:.3} mm, lag {:.1} ms, vel amp ratio {:.3}, vel rms rel {:.3}",
            t.rms_mm, t.lag_ms, t.vel_amp_ratio, t.vel_rms_rel
        );
        assert!(t.rms_mm < 0.15, "rms {}", t.rms_mm);
        assert!(t.lag_ms.abs() < 20.0, "lag {}", t.lag_ms);
        assert!(
            (t.vel_amp_ratio - 1.0).abs() < 0.10,
            "velocity amplitude ratio {}",
            t.vel_amp_ratio
        );
        assert!(t.vel_rms_rel < 0.30, "velocity rms relative {}", t.vel_rms_rel);
    }

    #[test]
    fn outliers_are_gated_and_do_not_move_the_track() {
        let clean = run_breathing(0.005, 0.25, 1e-4, 0);
        let dirty = run_breathing(0.005, 0.25, 1e-4, 10);
        assert!(
            dirty.rms_mm < clean.rms_mm * 1.5,
            "clean {} dirty {}",
            clean.rms_mm,
            dirty.rms_mm
        );
        let mut f = TrocarFilter::new(FilterConfig::default());
        let r = Matrix3::identity() * 1e-8;
        f.update(1_000_000_000, &Vector3::new(0.1, 0.2, 0.3), &r);
        f.update(1_033_000_000, &Vector3::new(0.1, 0.2, 0.3), &r);
        let out = f.update(1_066_000_000, &Vector3::new(0.13, 0.2, 0.3), &r);
        assert!(matches!(out, UpdateOutcome::Rejected { .. }), "{out:?}");
        assert!((f.estimate(1_066_000_000).unwrap().position_m.x - 0.1).abs() < 1e-3);
    }

    #[test]
    fn repeated_rejects_reinitialise_on_a_real_jump_and_coasting_goes_lost() {
        let mut f = TrocarFilter::new(FilterConfig::default());
        let r = Matrix3::identity() * 1e-8;
        let mut t = 1_000_000_000u64;
        for _ in 0..10 {
            f.update(t, &Vector3::new(0.1, 0.2, 0.3), &r);
            t += 33_000_000;
        }
        let mut last = UpdateOutcome::OutOfOrder;
        for _ in 0..5 {
            last = f.update(t, &Vector3::new(0.15, 0.2, 0.3), &r);
            t += 33_000_000;
        }
        assert_eq!(last, UpdateOutcome::Initialized);
        assert!((f.estimate(t).unwrap().position_m.x - 0.15).abs() < 1e-6);
        assert!(f.estimate(t + 300_000_000).is_none(), "must go lost after max_coast_s");
        assert_eq!(
            f.update(t - 200_000_000, &Vector3::new(0.15, 0.2, 0.3), &r),
            UpdateOutcome::OutOfOrder
        );
    }
}
