//! Respiratory motion predictor: learns the breathing cycle online and publishes it as a
//! [`BreathingModel`] with every estimate, so the control daemon predicts the trocar to its own
//! tick with the periodic model instead of the constant-velocity one.
//!
//! Literature followed (docs/vision.md, "Respiratory motion predictor"): the Fourier linear
//! combiner family of Riviere, Thakral et al. (an adaptive truncated Fourier series on an
//! estimated breathing frequency — WFLC, used for tremor and physiological motion cancelling in
//! surgical robotics), fitted here as a recency-weighted least-squares problem over the last
//! cycles (the batch form of the combiner's exponentially-forgetting LMS, which has no step size
//! to tune and converges in one window), with the frequency from the autocorrelation of the
//! last seconds and refined by the same fit. Ernst et al. (Phys. Med. Biol. 2013) is the
//! benchmark that shows simple adaptive linear predictors doing as well as complex ones at short
//! horizons; ours (20–60 ms) is far below the 100–500 ms of radiotherapy.
//!
//! Per accepted measurement z(t) (base frame, m), at the capture time t_c:
//! 1. Buffer the last `window_s` of measurements.
//! 2. Frequency: project on the principal axis of the buffer, resample at 20 Hz, take the
//!    normalised autocorrelation r(L) over lags `min_period_s..=max_period_s` (at most half the
//!    span), the first peak within 10 % of the highest; periodicity = r at that lag.
//! 3. Fit `z(h) = c₀ + c₁ h + Σₖ aₖ cos(kωh) + bₖ sin(kωh)`, h = t − t_c ≤ 0, k = 1..=4, with
//!    weights `exp(h / (memory_periods·T))` over the last `fit_periods·T`; ω refined by the least
//!    weighted residual over ±9 % around the autocorrelation's (a grid, then a parabola).
//! 4. Periodic only when: span ≥ `min_span_s`, periodicity ≥ `min_periodicity`, the series
//!    explains ≥ `min_explained` of the weighted variance, the periodic amplitude (RMS) is at
//!    least `min_amplitude_m`, and the newest measurements are within `innovation_sigma` of the
//!    previous model. Otherwise the constant-velocity kind is published and the daemon falls
//!    back (start-up, apnoea / breath hold, a cough); `reset_after` consecutive innovations
//!    beyond the gate (the patient repositioned) clear the buffer so the new cycle is learned
//!    from scratch.
//! 5. Form ([`ModelForm`]): the series is published either as fitted (its constant term
//!    averages the noise over the fit window — best while the trocar only breathes) or as the
//!    filter's state plus the series' periodic part P, `p̂ + v̂·h + P(h) − P(0) − P′(0)·h` — the
//!    shape of the breath on the filter's level and residual velocity, for a trocar that the
//!    tool and a nurse's push move off the cycle (in the demo the fitted level is 0.8 mm RMS
//!    off). Each frame both forms and the constant-velocity filter predict the new measurement
//!    from the last frame; the form with the least running error is published, and neither if
//!    the filter beat both. While one is published the filter takes P as its known input
//!    ([`crate::filter::TrocarFilter::aid_with`]), so v̂ is the residual's velocity plus P′.

use std::collections::VecDeque;

use nalgebra::{Matrix3, SMatrix, SVector, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};
use trocar_shared::field_error::fail;
use trocar_shared::messages::BreathingModel;
pub use trocar_shared::respiration::shift;
use trocar_shared::respiration::{
    self, periodic_part, MAX_OMEGA_RAD_S, MIN_OMEGA_RAD_S, MODEL_HARMONICS, MODEL_PERIODIC,
};
use trocar_shared::FieldError;

use crate::filter::{FilterPrior, FilteredEstimate};

/// Parameters of the fitted series: constant, trend, then (cos, sin) of each harmonic.
const PARAMS: usize = 2 + 2 * MODEL_HARMONICS;
type Normal = SMatrix<f64, PARAMS, PARAMS>;
type Basis = SVector<f64, PARAMS>;

/// Resampling rate of the frequency estimate, Hz.
const RESAMPLE_HZ: f64 = 20.0;
/// Relative steps of the frequency refinement grid (±6 × 1.5 %).
const OMEGA_STEPS: i32 = 6;
const OMEGA_STEP: f64 = 0.015;

/// Tuning of the predictor (`[filter.breathing]`); defaults are the ones measured in
/// docs/pipeline.md.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PredictorConfig {
    /// Learn and publish a periodic model (false: always the constant-velocity kind).
    pub enabled: bool,
    /// Measurements kept, s.
    pub window_s: f64,
    /// Least span of measurements before a model is published, s (two slow breaths).
    pub min_span_s: f64,
    /// Shortest and longest breathing period looked for, s.
    pub min_period_s: f64,
    pub max_period_s: f64,
    /// Fit window, in periods.
    pub fit_periods: f64,
    /// Time constant of the fit's recency weight, in periods.
    pub memory_periods: f64,
    /// Least normalised autocorrelation at the period.
    pub min_periodicity: f64,
    /// Least fraction of the weighted variance the series explains.
    pub min_explained: f64,
    /// Least RMS of the periodic part along its axis, m.
    pub min_amplitude_m: f64,
    /// Innovation gate in units of the model's recent one-frame-ahead RMS error.
    pub innovation_sigma: f64,
    /// Least innovation that counts towards a reset, m (a repositioned patient, not noise).
    pub reset_step_m: f64,
    /// Consecutive gated innovations that clear the buffer.
    pub reset_after: u32,
    /// Time constant of the running one-frame-ahead errors of the model and of the
    /// constant-velocity filter that choose between them, s.
    pub selection_s: f64,
}

impl Default for PredictorConfig {
    fn default() -> Self {
        PredictorConfig {
            enabled: true,
            window_s: 16.0,
            min_span_s: 8.0,
            min_period_s: 1.5,
            max_period_s: 8.0,
            fit_periods: 2.5,
            memory_periods: 1.0,
            min_periodicity: 0.6,
            min_explained: 0.8,
            min_amplitude_m: 5e-4,
            innovation_sigma: 5.0,
            reset_step_m: 0.003,
            reset_after: 4,
            selection_s: 2.0,
        }
    }
}

impl PredictorConfig {
    /// Checks ranges; the error names the field (`filter.breathing.<key>`).
    pub fn validate(&self) -> Result<(), FieldError> {
        let check = |v: f64, lo: f64, hi: f64, name: &str| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                fail(
                    format!("filter.breathing.{name}"),
                    format!("must be in {lo}..={hi} (got {v})"),
                )
            }
        };
        check(self.min_period_s, 1.0, 30.0, "min_period_s")?;
        check(self.max_period_s, self.min_period_s, 30.0, "max_period_s")?;
        check(self.min_span_s, 2.0 * self.min_period_s, 600.0, "min_span_s")?;
        check(self.window_s, self.min_span_s, 600.0, "window_s")?;
        check(self.fit_periods, 1.0, 10.0, "fit_periods")?;
        check(self.memory_periods, 0.2, 10.0, "memory_periods")?;
        check(self.min_periodicity, 0.0, 1.0, "min_periodicity")?;
        check(self.min_explained, 0.0, 1.0, "min_explained")?;
        check(self.min_amplitude_m, 0.0, 0.1, "min_amplitude_m")?;
        check(self.innovation_sigma, 1.0, 100.0, "innovation_sigma")?;
        check(self.reset_step_m, 0.0, 0.1, "reset_step_m")?;
        check(self.selection_s, 0.1, 60.0, "selection_s")?;
        if self.reset_after == 0 {
            return fail("filter.breathing.reset_after", "must be >= 1");
        }
        Ok(())
    }
}

/// How the published series is used (module doc, step 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelForm {
    /// The fitted series as is.
    Fitted,
    /// The filter's position and velocity at the capture plus the series' periodic curvature.
    Increment,
}

/// Why the last model is the constant-velocity kind (for logs and tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fallback {
    Disabled,
    /// Fewer than `min_span_s` of measurements.
    StartUp,
    /// The autocorrelation finds no period (r below `min_periodicity`).
    NotPeriodic {
        periodicity: f64,
    },
    /// The series explains too little of the motion.
    PoorFit {
        explained: f64,
    },
    /// Too little periodic motion (apnoea, a breath hold).
    TooSmall {
        amplitude_m: f64,
    },
    /// The newest measurement is far from the model (a cough, the patient moved).
    Innovation {
        sigmas: f64,
    },
    /// Lately both forms of the model predicted the next frame worse than the
    /// constant-velocity filter (RMS, m; `model_m` the better form's): irregular breathing the
    /// series does not follow.
    Outpredicted {
        model_m: f64,
        constant_velocity_m: f64,
    },
}

/// The online learner (one per vision service).
#[derive(Debug, Clone)]
pub struct RespiratoryPredictor {
    config: PredictorConfig,
    /// (capture ns, measurement m), oldest first.
    samples: VecDeque<(u64, Vector3<f64>)>,
    /// Scratch: the principal-axis signal resampled at 20 Hz.
    resampled: Vec<f64>,
    /// The last periodic model and the capture it refers to.
    last: Option<(u64, BreathingModel)>,
    gated_in_a_row: u32,
    /// Running mean squares of the one-frame-ahead errors (m²) of the fitted form, the
    /// increment form and the filter, and the last update's time.
    ms_model: Option<f64>,
    ms_increment: Option<f64>,
    ms_cv: Option<f64>,
    form: ModelForm,
    last_ns: u64,
    model: BreathingModel,
    /// The capture `model` refers to.
    model_ns: u64,
    fallback: Option<Fallback>,
}

impl RespiratoryPredictor {
    pub fn new(config: PredictorConfig) -> Self {
        RespiratoryPredictor {
            config,
            samples: VecDeque::with_capacity(1024),
            resampled: Vec::with_capacity(1024),
            last: None,
            gated_in_a_row: 0,
            ms_model: None,
            ms_increment: None,
            ms_cv: None,
            form: ModelForm::Fitted,
            last_ns: 0,
            model: BreathingModel::default(),
            model_ns: 0,
            fallback: Some(Fallback::StartUp),
        }
    }

    pub fn config(&self) -> &PredictorConfig {
        &self.config
    }

    /// Forgets everything (the filter re-initialised on a jump).
    pub fn reset(&mut self) {
        self.samples.clear();
        self.last = None;
        self.gated_in_a_row = 0;
        self.ms_model = None;
        self.ms_increment = None;
        self.ms_cv = None;
        self.model = BreathingModel::default();
        self.fallback = Some(Fallback::StartUp);
    }

    /// The model of the last [`RespiratoryPredictor::update`] (time origin: its capture).
    pub fn model(&self) -> BreathingModel {
        self.model
    }

    /// The form of the last periodic model.
    pub fn form(&self) -> ModelForm {
        self.form
    }

    /// The last periodic model with its time origin, for the filter's prediction
    /// ([`crate::filter::TrocarFilter::aid_with`]); None while none is published.
    pub fn aid(&self) -> Option<(u64, BreathingModel)> {
        self.model.is_periodic().then_some((self.model_ns, self.model))
    }

    /// The model to publish with the estimate of `capture_ns`, whose filtered state is
    /// `estimate`: the last periodic model with its time origin moved to `capture_ns` (a frame
    /// without a measurement re-bases it), on the filter's state in the increment form; the
    /// constant-velocity kind when there is none or it was learned more than `max_age_s` ago.
    pub fn model_at(&self, capture_ns: u64, estimate: &FilteredEstimate, max_age_s: f64) -> BreathingModel {
        if !self.model.is_periodic() {
            return BreathingModel::default();
        }
        let dt = capture_ns.saturating_sub(self.model_ns) as f64 * 1e-9;
        if dt > max_age_s {
            return BreathingModel::default();
        }
        let mut m = shift(&self.model, dt);
        if self.form == ModelForm::Increment {
            // p(h) = p̂ + v̂·h + P(h) − P(0) − P′(0)·h: the constant and the trend change.
            let (p0, v0, _) = respiration::evaluate(&periodic_part(&m), 0.0);
            for i in 0..3 {
                m.mean_m[i] = estimate.position_m[i] - p0[i];
                m.drift_mps[i] = (estimate.velocity_mps[i] - v0[i]).clamp(-1.0, 1.0);
            }
        }
        m
    }

    /// Why the last model is not periodic (`None` when it is).
    pub fn fallback(&self) -> Option<Fallback> {
        self.fallback
    }

    /// Adds an accepted measurement at `t_ns` and refits; returns the fitted model (time
    /// origin `t_ns`; publish with [`RespiratoryPredictor::model_at`]). `prior` is vision's
    /// filter before fusing this measurement: its constant-velocity prediction, the rival the
    /// model must beat to be published, and the anchor of the increment form.
    pub fn update(&mut self, t_ns: u64, z: &Vector3<f64>, prior: Option<FilterPrior>) -> BreathingModel {
        let c = self.config;
        if !c.enabled {
            self.fallback = Some(Fallback::Disabled);
            self.model = BreathingModel::default();
            return self.model;
        }
        if self.samples.back().is_some_and(|&(t, _)| t_ns <= t) || !z.iter().all(|v| v.is_finite()) {
            return self.model;
        }
        let alpha = 1.0 - (-((t_ns - self.last_ns.min(t_ns)) as f64 * 1e-9) / c.selection_s).exp();
        self.last_ns = t_ns;
        let blend = |ms: Option<f64>, e2: f64| Some(ms.map_or(e2, |m| m + alpha * (e2 - m)));
        if let Some(p) = prior {
            self.ms_cv = blend(self.ms_cv, (z - p.constant_velocity).norm_squared());
        }
        // Innovation against the previous model, before this measurement enters the fit.
        let mut sigmas = 0.0;
        if let Some((t0, m)) = self.last {
            let (p, _, _) = respiration::evaluate(&m, (t_ns - t0) as f64 * 1e-9);
            let e = (z - Vector3::from(p)).norm();
            let rms = self.ms_model.map_or(e, f64::sqrt);
            sigmas = e / rms.max(1e-5);
            if sigmas > c.innovation_sigma && e > c.reset_step_m {
                self.gated_in_a_row += 1;
                if self.gated_in_a_row >= c.reset_after {
                    self.reset();
                }
            } else {
                self.gated_in_a_row = 0;
                self.ms_model = blend(self.ms_model, e * e);
                if let Some(a) = prior {
                    // The increment form from the filter's last state (module doc, step 5).
                    let h = |t: u64| (t as f64 - t0 as f64) * 1e-9;
                    let (curvature, _) = respiration::periodic_curvature(&m, h(a.anchor_ns), h(t_ns));
                    let dt = h(t_ns) - h(a.anchor_ns);
                    let increment = a.anchor + a.anchor_velocity * dt + Vector3::from(curvature);
                    self.ms_increment = blend(self.ms_increment, (z - increment).norm_squared());
                }
            }
        }
        self.samples.push_back((t_ns, *z));
        let horizon = (c.window_s * 1e9) as u64;
        while self.samples.front().is_some_and(|&(t, _)| t + horizon < t_ns) {
            self.samples.pop_front();
        }
        let fitted = self.fit(t_ns);
        self.model_ns = t_ns;
        self.model = BreathingModel::default();
        match fitted {
            Ok(m) => {
                // Keep learning; publish only while the cycle holds and the model predicts
                // better than the filter lately.
                self.last = Some((t_ns, m));
                let ms_c = self.ms_cv.unwrap_or(f64::INFINITY);
                let fitted = self.ms_model.unwrap_or(f64::INFINITY);
                let increment = self.ms_increment.unwrap_or(f64::INFINITY);
                let (ms_m, form) = if increment < fitted {
                    (increment, ModelForm::Increment)
                } else {
                    (fitted, ModelForm::Fitted)
                };
                self.fallback = if self.gated_in_a_row > 0 {
                    Some(Fallback::Innovation { sigmas })
                } else if ms_m > ms_c {
                    Some(Fallback::Outpredicted {
                        model_m: ms_m.sqrt(),
                        constant_velocity_m: ms_c.sqrt(),
                    })
                } else {
                    self.form = form;
                    self.model = BreathingModel {
                        std_m: ms_m.sqrt().max(m.std_m).min(1.0),
                        ..m
                    };
                    None
                };
            }
            Err(why) => {
                self.last = None;
                self.ms_model = None;
                self.ms_increment = None;
                self.fallback = Some(why);
            }
        }
        self.model
    }

    /// Steps 2–4 of the module doc at capture `t_c`.
    fn fit(&mut self, t_c: u64) -> Result<BreathingModel, Fallback> {
        let c = self.config;
        let (first, _) = *self.samples.front().ok_or(Fallback::StartUp)?;
        let span = (t_c - first) as f64 * 1e-9;
        if span < c.min_span_s || self.samples.len() < 4 * PARAMS {
            return Err(Fallback::StartUp);
        }
        let period = self.period(t_c, span)?;
        let fit = |omega: f64| self.weighted_fit(t_c, omega, period);
        let w0 = std::f64::consts::TAU / period;
        // Refine ω on a grid, then a parabola through the best point and its neighbours.
        let mut best = (f64::INFINITY, 0);
        let mut costs = [f64::INFINITY; (2 * OMEGA_STEPS + 1) as usize];
        for j in -OMEGA_STEPS..=OMEGA_STEPS {
            let w = w0 * (1.0 + OMEGA_STEP * f64::from(j));
            let cost = fit(w).map_or(f64::INFINITY, |f| f.residual2);
            costs[(j + OMEGA_STEPS) as usize] = cost;
            if cost < best.0 {
                best = (cost, j);
            }
        }
        let mut j = f64::from(best.1);
        if best.1.abs() < OMEGA_STEPS {
            let i = (best.1 + OMEGA_STEPS) as usize;
            let (a, b, d) = (costs[i - 1], costs[i], costs[i + 1]);
            let den = a - 2.0 * b + d;
            if den > 0.0 {
                j += (0.5 * (a - d) / den).clamp(-0.5, 0.5);
            }
        }
        let omega = (w0 * (1.0 + OMEGA_STEP * j)).clamp(MIN_OMEGA_RAD_S, MAX_OMEGA_RAD_S);
        let f = fit(omega).ok_or(Fallback::PoorFit { explained: 0.0 })?;
        let explained = 1.0 - f.residual2 / f.variance.max(1e-18);
        if explained < c.min_explained {
            return Err(Fallback::PoorFit { explained });
        }
        // RMS of the periodic part along its largest axis: ½ Σ (aₖ² + bₖ²).
        let amplitude_m = (0..3)
            .map(|i| {
                (0..MODEL_HARMONICS)
                    .map(|k| f.beta[(2 + 2 * k, i)].powi(2) + f.beta[(3 + 2 * k, i)].powi(2))
                    .sum::<f64>()
                    / 2.0
            })
            .sum::<f64>()
            .sqrt();
        if amplitude_m < c.min_amplitude_m {
            return Err(Fallback::TooSmall { amplitude_m });
        }
        let sigma = f.residual2.sqrt();
        let mut m = BreathingModel {
            kind: MODEL_PERIODIC,
            harmonics: MODEL_HARMONICS as u32,
            omega_rad_s: omega,
            std_m: f.std_at_capture.min(1.0),
            // A relative period error ε shifts the phase by ε·ω·h: bounded by the residual
            // times ω per second of horizon.
            std_growth_mps: (sigma * omega).min(1.0),
            ..Default::default()
        };
        for i in 0..3 {
            m.mean_m[i] = f.beta[(0, i)];
            m.drift_mps[i] = f.beta[(1, i)].clamp(-1.0, 1.0);
            for k in 0..MODEL_HARMONICS {
                m.cos_m[k][i] = f.beta[(2 + 2 * k, i)].clamp(-0.1, 0.1);
                m.sin_m[k][i] = f.beta[(3 + 2 * k, i)].clamp(-0.1, 0.1);
            }
        }
        m.validate().map_err(|_| Fallback::PoorFit { explained })?;
        Ok(m)
    }

    /// Step 2: the period, s, from the autocorrelation along the principal axis.
    fn period(&mut self, t_c: u64, span: f64) -> Result<f64, Fallback> {
        let c = self.config;
        let n = self.samples.len() as f64;
        let mean = self.samples.iter().fold(Vector3::zeros(), |a, (_, z)| a + z) / n;
        let cov = self
            .samples
            .iter()
            .fold(Matrix3::zeros(), |a, (_, z)| a + (z - mean) * (z - mean).transpose())
            / n;
        let eig = SymmetricEigen::new(cov);
        let axis = eig.eigenvectors.column(eig.eigenvalues.imax()).into_owned();
        // Resample y(t) = axisᵀ (z − mean) on a uniform grid (linear interpolation).
        self.resampled.clear();
        let t0 = self.samples.front().map_or(t_c, |s| s.0);
        let dt_ns = (1e9 / RESAMPLE_HZ) as u64;
        let mut i = 0;
        let mut t = t0;
        while t <= t_c {
            while i + 1 < self.samples.len() && self.samples[i + 1].0 < t {
                i += 1;
            }
            let (ta, za) = self.samples[i];
            let (tb, zb) = self.samples[(i + 1).min(self.samples.len() - 1)];
            let f = if tb > ta {
                ((t.max(ta) - ta) as f64 / (tb - ta) as f64).min(1.0)
            } else {
                0.0
            };
            self.resampled.push(axis.dot(&(za + (zb - za) * f - mean)));
            t += dt_ns;
        }
        let y = &self.resampled;
        let lag_min = (c.min_period_s * RESAMPLE_HZ).ceil() as usize;
        let lag_max = ((c.max_period_s.min(span / 2.0)) * RESAMPLE_HZ).floor() as usize;
        if lag_max <= lag_min + 2 {
            return Err(Fallback::StartUp);
        }
        let r = |lag: usize| -> f64 {
            let (a, b) = (&y[..y.len() - lag], &y[lag..]);
            let m = a.len() as f64;
            let (ma, mb) = (a.iter().sum::<f64>() / m, b.iter().sum::<f64>() / m);
            let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
            for (x, z) in a.iter().zip(b) {
                sab += (x - ma) * (z - mb);
                saa += (x - ma).powi(2);
                sbb += (z - mb).powi(2);
            }
            sab / (saa * sbb).sqrt().max(1e-30)
        };
        // r over the lags (one pass per lag, ≤ 160 lags × 320 samples per frame).
        let rs: Vec<f64> = (lag_min - 1..=lag_max + 1).map(r).collect();
        let top = rs[1..rs.len() - 1].iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let pick = (1..rs.len() - 1).find(|&i| rs[i] >= rs[i - 1] && rs[i] >= rs[i + 1] && rs[i] >= 0.9 * top);
        let Some(i) = pick else {
            return Err(Fallback::NotPeriodic { periodicity: top });
        };
        if rs[i] < c.min_periodicity {
            return Err(Fallback::NotPeriodic { periodicity: rs[i] });
        }
        let den = rs[i - 1] - 2.0 * rs[i] + rs[i + 1];
        let frac = if den < 0.0 {
            (0.5 * (rs[i - 1] - rs[i + 1]) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        Ok((lag_min as f64 - 1.0 + i as f64 + frac) / RESAMPLE_HZ)
    }

    /// Step 3: recency-weighted least squares of the series at `omega` over the fit window.
    fn weighted_fit(&self, t_c: u64, omega: f64, period: f64) -> Option<Fit> {
        let c = self.config;
        let window = c.fit_periods * period;
        let tau = c.memory_periods * period;
        let mut n = Normal::zeros();
        let mut m2 = Normal::zeros();
        let mut aty = SMatrix::<f64, PARAMS, 3>::zeros();
        let (mut sw, mut sw2) = (0.0, 0.0);
        let mut mean = Vector3::zeros();
        let mut rows = 0;
        for &(t, z) in self.samples.iter().rev() {
            let h = -((t_c - t) as f64 * 1e-9);
            if -h > window {
                break;
            }
            let w = (h / tau).exp();
            let x = basis(omega, h);
            n += x * x.transpose() * w;
            m2 += x * x.transpose() * (w * w);
            aty += x * z.transpose() * w;
            sw += w;
            sw2 += w * w;
            mean += z * w;
            rows += 1;
        }
        if rows < 2 * PARAMS {
            return None;
        }
        mean /= sw;
        let chol = n.cholesky()?;
        let beta = chol.solve(&aty);
        // Weighted residual and variance (per unit weight), summed over the axes.
        let (mut res, mut var) = (0.0, 0.0);
        for &(t, z) in self.samples.iter().rev() {
            let h = -((t_c - t) as f64 * 1e-9);
            if -h > window {
                break;
            }
            let w = (h / tau).exp();
            let p = beta.transpose() * basis(omega, h);
            res += w * (z - p).norm_squared();
            var += w * (z - mean).norm_squared();
        }
        let residual2 = res / sw;
        // Var(p(0)) = σ² x₀ᵀ N⁻¹ M N⁻¹ x₀ (the weighted-LS sandwich), σ² per axis.
        let x0 = basis(omega, 0.0);
        let ni_x0 = chol.solve(&x0);
        let leverage = (ni_x0.transpose() * m2 * ni_x0)[(0, 0)].max(0.0);
        let _ = sw2;
        Some(Fit {
            beta,
            residual2,
            variance: var / sw,
            std_at_capture: (residual2 / 3.0 * leverage).sqrt(),
        })
    }
}

/// One weighted fit: coefficients (rows: constant, trend, cos₁, sin₁, …; columns: x, y, z).
struct Fit {
    beta: SMatrix<f64, PARAMS, 3>,
    /// Weighted mean squared residual, m² (summed over the axes).
    residual2: f64,
    /// Weighted variance of the measurements, m².
    variance: f64,
    /// 1-σ of the fitted position at the capture, m (per axis).
    std_at_capture: f64,
}

/// `[1, h, cos ωh, sin ωh, cos 2ωh, sin 2ωh, …]`.
fn basis(omega: f64, h: f64) -> Basis {
    let mut x = Basis::zeros();
    x[0] = 1.0;
    x[1] = h;
    let (s1, c1) = (omega * h).sin_cos();
    let (mut s, mut c) = (s1, c1);
    for k in 0..MODEL_HARMONICS {
        x[2 + 2 * k] = c;
        x[3 + 2 * k] = s;
        (s, c) = (s * c1 + c * s1, c * c1 - s * s1);
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use trocar_shared::respiration::Waveform;

    /// 30 fps measurements of `10 mm · w(t)` along z with 0.15 mm noise per axis; calls `each`
    /// with (t, the predictor after this frame, truth at t + 25 ms, the model published).
    fn run(w: Waveform, seconds: f64, mut each: impl FnMut(f64, &RespiratoryPredictor, Vector3<f64>, BreathingModel)) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut normal = move || crate::render::standard_normal(&mut rng);
        let truth = |t: f64| Vector3::new(0.1, 0.2, 0.3 + 0.010 * w.displacement(t).0);
        let mut p = RespiratoryPredictor::new(PredictorConfig::default());
        let mut filter = crate::filter::TrocarFilter::new(Default::default());
        for k in 0..(seconds * 30.0) as u64 {
            let t = k as f64 / 30.0;
            let t_ns = 1_000_000_000 + (t * 1e9) as u64;
            let z = truth(t) + Vector3::new(normal(), normal(), normal()) * 1.5e-4;
            let prior = filter.prior(t_ns);
            filter.update(t_ns, &z, &(Matrix3::identity() * 2.25e-8));
            p.update(t_ns, &z, prior);
            filter.aid_with(p.aid());
            let published = p.model_at(t_ns, &filter.estimate(t_ns).unwrap(), 0.25);
            each(t, &p, truth(t + 0.025), published);
        }
    }

    #[test]
    fn the_lujan_cycle_is_learned_and_predicts_25_ms_ahead_within_0_3_mm() {
        let mut worst: f64 = 0.0;
        let mut periodic_frames = 0;
        let mut omega = 0.0;
        let mut fitted_frames = 0;
        run(Waveform::default(), 40.0, |t, p, ahead, m| {
            if t < 7.9 {
                assert_eq!(p.fallback(), Some(Fallback::StartUp), "at {t} s");
            }
            if t > 10.0 {
                assert!(m.is_periodic(), "at {t} s: {:?}", p.fallback());
                fitted_frames += usize::from(p.form() == ModelForm::Fitted);
                let (pos, _, _) = respiration::evaluate(&m, 0.025);
                worst = worst.max((Vector3::from(pos) - ahead).norm());
                periodic_frames += 1;
                omega = m.omega_rad_s;
            }
        });
        // Precondition: the model was published over the 30 s scored (900 frames).
        assert!(periodic_frames > 850, "{periodic_frames}");
        // A trocar that only breathes: the fitted level beats the filter's noisy one.
        assert!(
            fitted_frames > periodic_frames * 9 / 10,
            "fitted form on {fitted_frames} frames"
        );
        assert!((omega / (std::f64::consts::TAU / 4.0) - 1.0).abs() < 0.02, "ω {omega}");
        // Measurement noise is 0.15 mm per axis (0.26 mm in 3-D): the fit averages it down.
        assert!(worst < 3e-4, "worst 25 ms prediction error {worst} m");
    }

    #[test]
    fn a_trocar_pushed_off_the_cycle_is_predicted_by_the_increment_form() {
        // The demo's case: the tool and a nurse's push move the wall 3 mm off the breathing
        // cycle and back (a raised-cosine bump over 6 s, from 14 s and from 30 s), so the
        // fitted level is wrong for seconds while the breath's shape still holds.
        let bump = |t: f64| {
            let u = |t0: f64| ((t - t0) / 6.0).clamp(0.0, 1.0);
            let b = |x: f64| 0.5 - 0.5 * (std::f64::consts::TAU * x).cos();
            0.003 * (b(u(14.0)) + b(u(30.0)))
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut normal = move || crate::render::standard_normal(&mut rng);
        let w = Waveform::default();
        let truth = |t: f64| Vector3::new(0.1, 0.2 + bump(t), 0.3 + 0.010 * w.displacement(t).0 + bump(t));
        // The published model against the filter alone (the constant-velocity prediction the
        // daemon makes without a model), 40 ms ahead: the demo's capture → tick horizon.
        let mut motion = crate::motion::TrocarMotion::new(Default::default());
        let mut alone = crate::filter::TrocarFilter::new(Default::default());
        let (mut model_err, mut cv_err, mut fitted_err) = (Vec::new(), Vec::new(), Vec::new());
        let mut increment_frames = 0;
        let r = Matrix3::identity() * 2.25e-8;
        let horizon = 0.040;
        for k in 0..(40.0 * 30.0) as u64 {
            let t = k as f64 / 30.0;
            let t_ns = 1_000_000_000 + (t * 1e9) as u64;
            let z = truth(t) + Vector3::new(normal(), normal(), normal()) * 1.5e-4;
            motion.measure(t_ns, &z, &r);
            alone.update(t_ns, &z, &r);
            let (_, m) = motion.estimate(t_ns).unwrap();
            let cv = alone.estimate(t_ns).unwrap();
            // Scored while the wall is pushed (the bumps), once a model exists.
            if bump(t) > 0.0 && m.is_periodic() {
                let ahead = truth(t + horizon);
                let (pm, _, _) = respiration::evaluate(&m, horizon);
                let (pf, _, _) = respiration::evaluate(&motion.predictor().model(), horizon);
                model_err.push((Vector3::from(pm) - ahead).norm());
                fitted_err.push((Vector3::from(pf) - ahead).norm());
                cv_err.push((cv.position_m + cv.velocity_mps * horizon - ahead).norm());
                increment_frames += usize::from(motion.predictor().form() == ModelForm::Increment);
            }
        }
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        let (m, c, f) = (rms(&model_err), rms(&cv_err), rms(&fitted_err));
        eprintln!("pushed: published {m:.2e}, constant velocity {c:.2e}, fitted {f:.2e} m RMS; increment on {increment_frames} of {}", model_err.len());
        // Precondition: the push defeats the fitted level (it is worse than the filter).
        assert!(
            f > c,
            "fitted {f} vs constant velocity {c}: the push is too small to test"
        );
        assert!(
            increment_frames * 10 > model_err.len() * 8,
            "{increment_frames} of {}",
            model_err.len()
        );
        // Measured 0.84 (0.215 vs 0.257 mm): the breath's curvature on the filter's state,
        // and the filter aided by it.
        assert!(m < 0.9 * c, "published {m} vs constant velocity {c}");
    }

    #[test]
    fn a_breath_hold_and_a_repositioned_patient_fall_back_to_constant_velocity() {
        let hold = Waveform {
            hold_start_s: 20.0,
            hold_s: 12.0,
            ..Waveform::default()
        };
        let mut during = (0, 0);
        let mut relearned = false;
        run(hold, 50.0, |t, p, _, _| {
            // After 4 s of hold the series explains nothing any more.
            if (24.0..32.0).contains(&t) {
                during.0 += 1;
                during.1 += usize::from(!p.model().is_periodic());
            }
            relearned |= t > 44.0 && p.model().is_periodic();
        });
        assert!(
            during.0 > 200 && during.1 == during.0,
            "periodic in {} of {} held frames",
            during.0 - during.1,
            during.0
        );
        assert!(relearned, "never periodic again after the hold");

        // The patient moved by 8 mm at 20 s: the innovation gate drops the model at once and
        // the old cycle is forgotten.
        let mut p = RespiratoryPredictor::new(PredictorConfig::default());
        let w = Waveform::default();
        let mut after = Vec::new();
        for k in 0..(30.0 * 30.0) as u64 {
            let t = k as f64 / 30.0;
            let step = if t >= 20.0 { 0.008 } else { 0.0 };
            let z = Vector3::new(0.1, 0.2, 0.3 + 0.010 * w.displacement(t).0 + step);
            p.update(1_000_000_000 + (t * 1e9) as u64, &z, None);
            if t >= 20.0 && after.len() < 5 {
                after.push(p.fallback());
            }
        }
        assert!(matches!(after[0], Some(Fallback::Innovation { .. })), "{after:?}");
        assert!(after[4] == Some(Fallback::StartUp), "not reset: {after:?}");
    }
}
