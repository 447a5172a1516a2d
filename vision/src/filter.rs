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
//! Gate: d² = yᵀ S⁻¹ y with y = z − p̂, S = P_pp + R. Beyond `gate_chi2` (χ²₃; 16.27 is the
//! 99.9 % quantile) the measurement is down-weighted, R × d²/`gate_chi2` (a Huber-type robust
//! update: its correction stays bounded); beyond `reject_chi2` it is rejected. The down-weighted
//! band is what a push or a sharp breath looks like to a constant-velocity model — in the demo
//! nine in ten gated measurements had d² < 60 and were real motion, and coasting on through
//! them cost millimetres — while a flipped or mis-detected pose is thousands. After
//! `max_consecutive_rejects` rejects in a row the filter re-initialises on the measurement: a
//! real jump (the board was re-taped) must not be gated out forever.
//!
//! Measurement noise matched to the innovations (`adaptive_noise`): the pose's covariance has
//! the right shape but not always the right size — in the demo the refined pose claims 0.05 mm
//! of depth noise and has 0.22 mm, so a quarter of good measurements fell outside the gate and
//! the filter coasted away on a stale velocity (docs/vision.md, "Measurement noise matched to the
//! innovations"). The claim is wrong by different factors along its principal axes (the demo:
//! depth ×16 in variance, the lateral axes ≈ ×1), so R = Σₖ λₖ vₖvₖᵀ is used as
//! `Σₖ sₖ λₖ vₖvₖᵀ` (then floored), with each scale sₖ adapted until the innovations along vₖ are
//! consistent (innovation-based adaptive estimation, Mehra, IEEE TAC 1972): a consistent filter
//! has E[(vₖᵀy)² / vₖᵀSvₖ] = 1, so each measurement moves `ln sₖ` by
//! `(min(that, gate_chi2/3) − 1) / N`, N = `noise_scale_frames`. The clip bounds an outlier's
//! push (×1.08 at N = 60) and lets a too-small scale grow at that rate (16 in ≈ 40 frames);
//! rejected measurements count too, or a too-small scale would only ever see the inliers it lets
//! in. Each sₖ stays in [1, `noise_scale_max`]: vision's claim is a lower bound, never
//! tightened. (One scale for all axes settles where the sum is consistent — ×5 in the demo,
//! still 2× optimistic in depth; covariance matching, ŝ = (yᵀR⁻¹y − tr(R⁻¹P_pp))/3, is biased
//! low here, because across the thin depth ellipsoid the process noise, not R, sets P_pp.)
//!
//! Breathing as a known input ([`TrocarFilter::aid_with`]): while vision's respiratory model is
//! published, the trocar is that model's periodic part P(t) plus a residual r(t) (the wall's
//! level, the tool's and a nurse's pushes) and the constant-velocity model is the residual's:
//! the prediction adds `P(t₂) − P(t₁) − P′(t₁)Δt` to p and `P′(t₂) − P′(t₁)` to v. The inhale no
//! longer looks like an unmodelled acceleration, so the residual's smaller process noise
//! `process_noise_aided` smooths the measurement noise without the lag it would cost unaided.

use nalgebra::{Matrix3, Matrix6, SMatrix, SymmetricEigen, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use trocar_shared::field_error::fail;
use trocar_shared::messages::BreathingModel;
use trocar_shared::FieldError;

/// Tuning of [`TrocarFilter`]; defaults are the ones the breathing test is run with.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// Spectral density q of the white-noise acceleration, m²/s³.
    pub process_noise: f64,
    /// The same, of the residual while a breathing model is the known input (module doc).
    pub process_noise_aided: f64,
    /// Lower bound on the measurement standard deviation per axis, m (the PnP covariance
    /// ignores calibration error, so it is floored).
    pub measurement_std_floor_m: f64,
    /// χ²₃ threshold on the innovation's squared Mahalanobis distance beyond which a
    /// measurement is down-weighted.
    pub gate_chi2: f64,
    /// Beyond this it is rejected (≥ `gate_chi2`; 400: 20 σ).
    pub reject_chi2: f64,
    /// Re-initialise after this many consecutive gated measurements.
    pub max_consecutive_rejects: u32,
    /// An estimate older than this (no accepted measurement) is reported lost, s.
    pub max_coast_s: f64,
    /// Initial velocity standard deviation, m/s.
    pub initial_velocity_std_mps: f64,
    /// Scale the measurement covariance to the innovations (module doc).
    pub adaptive_noise: bool,
    /// Memory of that scale, in measurements.
    pub noise_scale_frames: f64,
    /// Largest scale of the measurement covariance (400: σ × 20).
    pub noise_scale_max: f64,
    /// The respiratory motion predictor fed by the accepted measurements
    /// (`[filter.breathing]`, [`crate::respiration`]).
    pub breathing: crate::respiration::PredictorConfig,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            process_noise: 2e-4,
            process_noise_aided: 5e-5,
            measurement_std_floor_m: 5e-5,
            gate_chi2: 16.27,
            reject_chi2: 400.0,
            max_consecutive_rejects: 5,
            max_coast_s: 0.25,
            initial_velocity_std_mps: 0.05,
            adaptive_noise: true,
            noise_scale_frames: 60.0,
            noise_scale_max: 400.0,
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
        pos(self.process_noise_aided, "process_noise_aided")?;
        pos(self.measurement_std_floor_m, "measurement_std_floor_m")?;
        pos(self.gate_chi2, "gate_chi2")?;
        if !(self.reject_chi2.is_finite() && self.reject_chi2 >= self.gate_chi2) {
            return fail(
                "filter.reject_chi2",
                format!(
                    "must be finite and >= gate_chi2 = {} (got {})",
                    self.gate_chi2, self.reject_chi2
                ),
            );
        }
        pos(self.max_coast_s, "max_coast_s")?;
        pos(self.initial_velocity_std_mps, "initial_velocity_std_mps")?;
        if !(self.noise_scale_frames.is_finite() && self.noise_scale_frames >= 1.0) {
            return fail(
                "filter.noise_scale_frames",
                format!("must be finite and >= 1 (got {})", self.noise_scale_frames),
            );
        }
        if !(self.noise_scale_max.is_finite() && self.noise_scale_max >= 1.0) {
            return fail(
                "filter.noise_scale_max",
                format!("must be finite and >= 1 (got {})", self.noise_scale_max),
            );
        }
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

/// The filter's state before a measurement ([`TrocarFilter::prior`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterPrior {
    /// Where the filter predicts the measurement (`p + v·Δt`): the constant-velocity rival.
    pub constant_velocity: Vector3<f64>,
    /// The filter's position and velocity at its last time stamp, and that stamp: where the
    /// respiratory model's increment form starts from.
    pub anchor_ns: u64,
    pub anchor: Vector3<f64>,
    pub anchor_velocity: Vector3<f64>,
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
    /// The scales sₖ of the measurement covariance along its principal axes, smallest axis
    /// first (module doc); 1 until the innovations say more.
    noise_scale: Vector3<f64>,
    /// The breathing model whose periodic part drives the prediction, and its time origin.
    aid: Option<(u64, BreathingModel)>,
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
            noise_scale: Vector3::repeat(1.0),
            aid: None,
        }
    }

    /// Drives the prediction with the periodic part of `model` (time origin `origin_ns`; its
    /// constant and trend are ignored), or stops doing so (`None`, or a model that is not
    /// periodic). Module doc.
    pub fn aid_with(&mut self, model: Option<(u64, BreathingModel)>) {
        self.aid = model.filter(|(_, m)| m.is_periodic());
    }

    /// The scales of vision's measurement covariance the innovations call for along its
    /// principal axes, smallest axis first (1: as claimed).
    pub fn noise_scale(&self) -> Vector3<f64> {
        self.noise_scale
    }

    /// Vision's covariance `r` with the learned scales along its principal axes, floored, and
    /// those axes (columns).
    fn scaled(&self, r: &Matrix3<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
        let r = (r + r.transpose()) * 0.5;
        if !r.iter().all(|v| v.is_finite()) {
            return (self.floored(&r), Matrix3::identity());
        }
        let eig = SymmetricEigen::new(r);
        // Axes ordered by variance, so a scale stays with its axis from frame to frame.
        let mut order = [0, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let axes = Matrix3::from_columns(&order.map(|k| eig.eigenvectors.column(k).into_owned()));
        let lambda = Vector3::from(order.map(|k| eig.eigenvalues[k].max(0.0)));
        let scaled = axes * Matrix3::from_diagonal(&lambda.component_mul(&self.noise_scale)) * axes.transpose();
        (self.floored(&scaled), axes)
    }

    /// Adapts the scales to one innovation `y` whose covariance the filter took as `s`
    /// (module doc).
    fn match_noise(&mut self, y: &Vector3<f64>, s: &Matrix3<f64>, axes: &Matrix3<f64>) {
        if !self.config.adaptive_noise {
            return;
        }
        for k in 0..3 {
            let v = axes.column(k);
            let nis = v.dot(y).powi(2) / (v.transpose() * s * v)[(0, 0)];
            if nis.is_finite() {
                let step = (nis.min(self.config.gate_chi2 / 3.0) - 1.0) / self.config.noise_scale_frames;
                self.noise_scale[k] = (self.noise_scale[k] * step.exp()).clamp(1.0, self.config.noise_scale_max);
            }
        }
    }

    pub fn config(&self) -> &FilterConfig {
        &self.config
    }

    /// Forgets everything (next measurement initialises), the learned noise scale included.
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

    /// The state predicted from the last stamp `from_ns` to `to_ns`.
    fn predicted(&self, from_ns: u64, to_ns: u64) -> (Vector6<f64>, Matrix6<f64>) {
        let dt = to_ns.saturating_sub(from_ns) as f64 * 1e-9;
        let mut f = Matrix6::identity();
        f.fixed_view_mut::<3, 3>(0, 3).copy_from(&(Matrix3::identity() * dt));
        // The breathing's own motion over the step (module doc), and the residual's noise.
        let mut u = Vector6::zeros();
        let mut q = self.config.process_noise;
        if let Some((origin, m)) = &self.aid {
            let h = |t: u64| (t as f64 - *origin as f64) * 1e-9;
            let (dp, dv) = trocar_shared::respiration::periodic_curvature(m, h(from_ns), h(to_ns));
            for i in 0..3 {
                u[i] = dp[i];
                u[3 + i] = dv[i];
            }
            q = self.config.process_noise_aided;
        }
        let i = Matrix3::<f64>::identity();
        let mut qm = Matrix6::zeros();
        qm.fixed_view_mut::<3, 3>(0, 0).copy_from(&(i * (q * dt.powi(3) / 3.0)));
        qm.fixed_view_mut::<3, 3>(0, 3).copy_from(&(i * (q * dt.powi(2) / 2.0)));
        qm.fixed_view_mut::<3, 3>(3, 0).copy_from(&(i * (q * dt.powi(2) / 2.0)));
        qm.fixed_view_mut::<3, 3>(3, 3).copy_from(&(i * (q * dt)));
        (f * self.x + u, f * self.p * f.transpose() + qm)
    }

    /// Predicts to `t_ns` and fuses the measurement `z` (m) with covariance `r` (m²).
    pub fn update(&mut self, t_ns: u64, z: &Vector3<f64>, r: &Matrix3<f64>) -> UpdateOutcome {
        let (r, axes) = self.scaled(r);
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
        let (x, p) = self.predicted(last, t_ns);
        let y = z - x.fixed_rows::<3>(0);
        let s = p.fixed_view::<3, 3>(0, 0) + r;
        let Some(s_inv) = s.try_inverse() else {
            self.initialize(t_ns, z, &r);
            return UpdateOutcome::Initialized;
        };
        let d2 = (y.transpose() * s_inv * y)[(0, 0)];
        self.match_noise(&y, &s, &axes);
        self.last_ns = Some(t_ns);
        if d2 > self.config.reject_chi2 {
            self.x = x;
            self.p = p;
            self.consecutive_rejects += 1;
            if self.consecutive_rejects >= self.config.max_consecutive_rejects {
                self.initialize(t_ns, z, &r);
                return UpdateOutcome::Initialized;
            }
            return UpdateOutcome::Rejected { mahalanobis2: d2 };
        }
        // Down-weighted beyond the gate (module doc).
        let (r, s_inv) = if d2 > self.config.gate_chi2 {
            let weighted = r * (d2 / self.config.gate_chi2);
            match (p.fixed_view::<3, 3>(0, 0) + weighted).try_inverse() {
                Some(s_inv) => (weighted, s_inv),
                None => (r, s_inv),
            }
        } else {
            (r, s_inv)
        };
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

    /// What the filter expects of a measurement at `t_ns` before fusing it, without changing
    /// it: the rivals and the anchor of the respiratory predictor.
    pub fn prior(&self, t_ns: u64) -> Option<FilterPrior> {
        let last = self.last_ns?;
        let dt = t_ns.saturating_sub(last) as f64 * 1e-9;
        let position = self.x.fixed_rows::<3>(0).into_owned();
        let velocity = self.x.fixed_rows::<3>(3).into_owned();
        Some(FilterPrior {
            constant_velocity: position + velocity * dt,
            anchor_ns: last,
            anchor: position,
            anchor_velocity: velocity,
        })
    }

    /// Advances the time without a measurement (a frame with no usable pose).
    pub fn predict_to(&mut self, t_ns: u64) {
        if let Some(last) = self.last_ns {
            if t_ns > last {
                let (x, p) = self.predicted(last, t_ns);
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
    use crate::render::standard_normal as normal;
    use rand::SeedableRng;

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

    /// A 5 mm, 0.25 Hz breath along z measured at 30 Hz with noise `actual` (m, per axis) while
    /// vision claims `claimed`: (share beyond the gate, position RMS m, final noise scales)
    /// over 30 s after a 10 s start.
    fn run_mis_stated_noise(actual: Vector3<f64>, claimed: Vector3<f64>, adaptive: bool) -> (f64, f64, Vector3<f64>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut f = TrocarFilter::new(FilterConfig {
            adaptive_noise: adaptive,
            ..FilterConfig::default()
        });
        let r = Matrix3::from_diagonal(&claimed.component_mul(&claimed));
        let w = std::f64::consts::TAU * 0.25;
        let (mut rejected, mut scored, mut err2) = (0, 0, 0.0);
        for k in 0..30 * 40 {
            let t = k as f64 / 30.0;
            let truth = Vector3::new(0.5, 0.1, 0.3 + 0.005 * (w * t).sin());
            let z = truth + Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)).component_mul(&actual);
            let t_ns = 1_000_000_000 + (t * 1e9) as u64;
            let out = f.update(t_ns, &z, &r);
            if t > 10.0 {
                scored += 1;
                let inside = matches!(out, UpdateOutcome::Accepted { mahalanobis2 } if mahalanobis2 <= 16.27);
                rejected += usize::from(!inside);
                err2 += (f.estimate(t_ns).unwrap().position_m - truth).norm_squared();
            }
        }
        (
            rejected as f64 / scored as f64,
            (err2 / scored as f64).sqrt(),
            f.noise_scale(),
        )
    }

    #[test]
    fn depth_noise_four_times_the_claim_is_learned_and_good_measurements_stay_in_the_gate() {
        // The demo's numbers (mm, base axes; the camera's depth ≈ base z): the refined pose
        // claims (0.0095, 0.0057, 0.052) and has (0.008, 0.027, 0.21).
        let claimed = Vector3::new(0.0095, 0.0057, 0.052) * 1e-3;
        let actual = Vector3::new(0.008, 0.027, 0.21) * 1e-3;
        let (rej_fixed, rms_fixed, _) = run_mis_stated_noise(actual, claimed, false);
        let (rej, rms, scale) = run_mis_stated_noise(actual, claimed, true);
        eprintln!("fixed R: {rej_fixed:.3} rejected, rms {rms_fixed:.2e}; matched: {rej:.3}, {rms:.2e}, s {scale:?}");
        // Precondition: the mis-stated R does what it did in the demo (a tenth or more of the
        // good measurements beyond the gate; hard-gated, they were refused).
        assert!(rej_fixed > 0.10, "{rej_fixed}");
        let depth = (0.21f64 / 0.052).powi(2);
        assert!(
            (scale[2] / depth - 1.0).abs() < 0.3,
            "depth scale {} (true {depth:.1})",
            scale[2]
        );
        assert!(rej < 0.01, "{rej} of good measurements beyond the gate");
        assert!(rms < 0.9 * rms_fixed, "rms {rms} vs {rms_fixed} with the claimed R");
    }

    #[test]
    fn an_honest_noise_claim_is_kept_and_a_better_than_claimed_one_is_not_tightened() {
        let claimed = Vector3::new(1e-4, 1.5e-4, 3e-4);
        let (_, _, honest) = run_mis_stated_noise(claimed, claimed, true);
        assert!(honest.max() < 1.3, "scales {honest:?} for a true claim");
        let (_, _, pessimistic) = run_mis_stated_noise(claimed * 0.5, claimed, true);
        assert_eq!(pessimistic, Vector3::repeat(1.0), "vision's claim is a lower bound");
    }

    /// The largest position error while a 3 mm push (a 0.1 s raised-cosine ramp along y, from
    /// 10 s: a nurse's shove, 47 mm/s at its peak) moves a still trocar measured with an honest
    /// 0.1 mm, and how many measurements were refused then.
    fn push_error(config: FilterConfig) -> (f64, usize) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut f = TrocarFilter::new(config);
        let r = Matrix3::identity() * 1e-8;
        let push = |t: f64| 0.003 * (0.5 - 0.5 * (std::f64::consts::PI * ((t - 10.0) / 0.1).clamp(0.0, 1.0)).cos());
        let (mut worst, mut refused) = (0.0f64, 0);
        for k in 0..30 * 12 {
            let t = k as f64 / 30.0;
            let truth = Vector3::new(0.5, 0.1 + push(t), 0.3);
            let z = truth + Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)) * 1e-4;
            let t_ns = 1_000_000_000 + (t * 1e9) as u64;
            let out = f.update(t_ns, &z, &r);
            if (10.0..11.0).contains(&t) {
                worst = worst.max((f.estimate(t_ns).unwrap().position_m - truth).norm());
                refused += usize::from(!matches!(out, UpdateOutcome::Accepted { .. }));
            }
        }
        (worst, refused)
    }

    #[test]
    fn a_push_beyond_the_gate_is_followed_down_weighted_not_coasted_through() {
        let hard = FilterConfig {
            reject_chi2: 16.27,
            ..FilterConfig::default()
        };
        let (worst_hard, refused_hard) = push_error(hard);
        let (worst, refused) = push_error(FilterConfig::default());
        eprintln!(
            "push: hard gate {worst_hard:.2e} m ({refused_hard} refused), down-weighted {worst:.2e} m ({refused})"
        );
        // Precondition: the push leaves the gate (a hard gate refuses some of it).
        assert!(refused_hard >= 2, "{refused_hard}");
        assert_eq!(refused, 0);
        assert!(worst < 0.6 * worst_hard, "{worst} vs {worst_hard}");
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
