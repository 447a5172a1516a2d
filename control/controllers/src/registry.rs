//! Controllers by name (a string from a scenario), with gains from its `[controller.gains]`
//! table; the names themselves are [`ControllerName`].

use super::arm::{ArmState, Joints};
use super::gains::GainsError;
use crate::interface::{ControlInputs, Controller, RobotState};
use crate::ControllerName;
use trocar_model::Model;

/// Hands-on mode: zero commanded torque.
#[derive(Clone, Copy, Debug, Default)]
pub struct GravityComp;

impl Controller for GravityComp {
    fn name(&self) -> &str {
        "gravity-comp"
    }
    fn reset(&mut self) {}
    fn step(&mut self, _state: &RobotState, _arm: &ArmState, _inputs: &ControlInputs) -> Joints {
        Joints::zeros()
    }
}

/// Build the controller `name` on the controller's own `model` (set-up time: it may allocate):
/// [`ControllerName::parse`] then [`ControllerName::build`].
pub fn build(
    name: &str,
    gains: Option<&toml::Table>,
    model: Model<7>,
) -> Result<Box<dyn Controller + Send>, GainsError> {
    ControllerName::parse(name)?.build(gains, model)
}
