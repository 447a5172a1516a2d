//! The trocar's motion as vision publishes it: the constant-velocity Kalman filter
//! ([`crate::filter`]) and the respiratory predictor ([`crate::respiration`]) fed together, one
//! measurement at a time, so the service and the offline comparisons
//! (`trocar_pipeline::prediction`) run the same coupling:
//!
//! 1. before the measurement is fused, the predictor is given its rival and its anchor: the
//!    constant-velocity prediction of a *shadow* filter that no model ever aids (what the
//!    daemon would get with vision's predictor off), and the last state of the filter that
//!    is aided. A model that is wrong (irregular breathing) degrades the aided filter too, so
//!    scoring it against that filter's own extrapolation would let it stay; against the
//!    shadow it is dropped once the pipeline without it predicts better;
//! 2. an accepted measurement teaches the predictor; a re-initialised filter (a jump: the board
//!    re-taped, the patient moved) makes it forget the old cycle;
//! 3. the published model, if any, becomes the filter's known input for the next prediction.

use nalgebra::{Matrix3, Vector3};
use trocar_shared::messages::BreathingModel;

use crate::filter::{FilterConfig, FilterPrior, FilteredEstimate, TrocarFilter, UpdateOutcome};
use crate::respiration::RespiratoryPredictor;

/// The filter and the predictor of one vision service.
#[derive(Debug, Clone)]
pub struct TrocarMotion {
    filter: TrocarFilter,
    /// The same filter fed the same measurements, never aided (step 1).
    shadow: TrocarFilter,
    predictor: RespiratoryPredictor,
}

impl TrocarMotion {
    pub fn new(config: FilterConfig) -> Self {
        TrocarMotion {
            filter: TrocarFilter::new(config),
            shadow: TrocarFilter::new(config),
            predictor: RespiratoryPredictor::new(config.breathing),
        }
    }

    pub fn filter(&self) -> &TrocarFilter {
        &self.filter
    }

    pub fn predictor(&self) -> &RespiratoryPredictor {
        &self.predictor
    }

    /// Fuses the measurement `z` (m, base frame) with covariance `r` (m²) captured at `t_ns`.
    pub fn measure(&mut self, t_ns: u64, z: &Vector3<f64>, r: &Matrix3<f64>) -> UpdateOutcome {
        let rival = self.shadow.prior(t_ns).map(|p| p.constant_velocity);
        let prior = self.filter.prior(t_ns).map(|p| FilterPrior {
            constant_velocity: rival.unwrap_or(p.constant_velocity),
            ..p
        });
        self.shadow.update(t_ns, z, r);
        let outcome = self.filter.update(t_ns, z, r);
        match outcome {
            UpdateOutcome::Accepted { .. } => {
                self.predictor.update(t_ns, z, prior);
            }
            UpdateOutcome::Initialized => {
                self.predictor.reset();
                self.predictor.update(t_ns, z, None);
            }
            UpdateOutcome::Rejected { .. } | UpdateOutcome::OutOfOrder => {}
        }
        self.filter.aid_with(self.predictor.aid());
        outcome
    }

    /// A frame without a usable measurement: only the filters' clocks advance.
    pub fn predict_to(&mut self, t_ns: u64) {
        self.filter.predict_to(t_ns);
        self.shadow.predict_to(t_ns);
    }

    /// The filtered state at `t_ns` and the breathing model to publish with it (the
    /// constant-velocity kind when none is learned or the last measurement is older than the
    /// filter's coasting limit); None when the filter has lost the trocar.
    pub fn estimate(&self, t_ns: u64) -> Option<(FilteredEstimate, BreathingModel)> {
        let e = self.filter.estimate(t_ns)?;
        let model = self.predictor.model_at(t_ns, &e, self.filter.config().max_coast_s);
        Some((e, model))
    }
}
