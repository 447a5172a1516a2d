//! Fixtures the controllers' unit tests share.

use crate::arm::{ArmModel, ArmState};
use crate::interface::{ControlInputs, Joints, RobotState, SwivelBand, TrocarMotion};
use nalgebra::Vector3;

/// The 001 / 002 start pose, its arm state, and inputs that hold it (trocar 10 cm up the shaft).
pub(crate) fn holding_the_start_pose() -> (RobotState, ArmState, ControlInputs) {
    let q = Joints::from_row_slice(&[-1.13, 0.36, 0.0, -1.7, 0.0, 0.91, 0.0]);
    let arm = ArmModel::new(trocar_model::lwr4plus())
        .unwrap()
        .compute(&q, &Joints::zeros());
    let inputs = ControlInputs {
        tip_desired: arm.tip,
        tip_desired_velocity: Vector3::zeros(),
        trocar: TrocarMotion {
            position: arm.tip - arm.tool_axis * 0.1,
            velocity: Vector3::zeros(),
        },
        swivel_band: SwivelBand::around(arm.swivel.angle),
        dt: 1e-3,
    };
    (RobotState::at_rest(q), arm, inputs)
}
