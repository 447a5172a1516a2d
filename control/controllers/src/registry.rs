//! Controllers by name, with gains from a scenario's `[controller.gains]` table.

use super::arm::Joints;
use super::compliance::PoseCompliance;
use super::decoupled::DecoupledAdmittance;
use super::gains::{parse_gains, GainsError};
use super::hierarchical::HierarchicalRcm;
use crate::interface::{ControlInputs, Controller, RobotState};
use trocar_model::Model;

/// The names `build` accepts, with one line each for `--help` texts and docs.
pub const CONTROLLERS: [(&str, &str); 7] = [
    (
        "gravity-comp",
        "hands-on mode: τ_d = 0, the KRC's gravity compensation holds the arm (002 Fig. 6 step 1)",
    ),
    (
        "decoupled",
        "000's baseline [10]: tip admittance + wrist spring to the RCM target in the null space",
    ),
    ("neural-admittance", "000 eqs. 32–33: decoupled + RBF neural offset"),
    (
        "dcac",
        "001's baseline (Sandoval et al.): tip impedance + RCM wrist task in the 1st null space",
    ),
    (
        "ihrcc",
        "001: DCAC + decoupled adaptive fuzzy compensators + swivel safety in the 2nd null space",
    ),
    (
        "ccc",
        "002's baseline: 6-D Cartesian compliance with online RCM orientation planning",
    ),
    (
        "secs",
        "002: CCC + swivel safety force in the null space + MIMO adaptive fuzzy compensator",
    ),
];

/// Hands-on mode: zero commanded torque.
#[derive(Clone, Copy, Debug, Default)]
pub struct GravityComp;

impl Controller for GravityComp {
    fn name(&self) -> &str {
        "gravity-comp"
    }
    fn reset(&mut self) {}
    fn step(&mut self, _state: &RobotState, _inputs: &ControlInputs) -> Joints {
        Joints::zeros()
    }
}

/// Build the controller `name` on the controller's own `model` (set-up time: it may allocate).
pub fn build(
    name: &str,
    gains: Option<&toml::Table>,
    model: Model<7>,
) -> Result<Box<dyn Controller + Send>, GainsError> {
    let model_error = |e: trocar_model::ModelError| GainsError::Invalid {
        field: "model".into(),
        rule: e.to_string(),
    };
    Ok(match name {
        "gravity-comp" => Box::new(GravityComp),
        "decoupled" => Box::new(DecoupledAdmittance::new(model, parse_gains(gains)?, false).map_err(model_error)?),
        "neural-admittance" => {
            Box::new(DecoupledAdmittance::new(model, parse_gains(gains)?, true).map_err(model_error)?)
        }
        "dcac" => Box::new(HierarchicalRcm::new(model, parse_gains(gains)?, false).map_err(model_error)?),
        "ihrcc" => Box::new(HierarchicalRcm::new(model, parse_gains(gains)?, true).map_err(model_error)?),
        "ccc" => Box::new(PoseCompliance::new(model, parse_gains(gains)?, false).map_err(model_error)?),
        "secs" => Box::new(PoseCompliance::new(model, parse_gains(gains)?, true).map_err(model_error)?),
        other => return Err(GainsError::UnknownController(other.into())),
    })
}
