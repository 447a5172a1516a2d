//! `ccc` — 6-D Cartesian compliance control with online RCM orientation planning, 002's baseline:
//!   τ_d = τ_T.
//! `secs` — safety-enhanced compliant strategy (002 eq. 15): τ_d = τ_T + τ_N + τ_F.
//!
//!   R_d   = rotation taking the tool axis onto (X_d − P_t)/‖X_d − P_t‖, applied to R   (002 eq. 3)
//!   τ_T   = Jᵀ [K_x (pose error) − D_x twist + D_x (Ẋ_d; 0)]                     (002 eqs. 4–5)
//!   τ_N   = N₆ᵀ J_Eᵀ F_ψ                                                          (002 eqs. 6–8)
//!   τ_F   = Jᵀ Θ ξ(X, Ẋ, ψ, ψ̇)                                                    (002 eqs. 11–14)
//! 002 eq. 7 also subtracts τ̂_EXT in the null space, which would make the arm resist the
//! nurse's hand that the strategy exists to let through; we leave it out. 002 eq. 8 prints
//! N = I − Jᵀ(J⁺_M)⁻¹; the projector is N₆ᵀ = I − Jᵀ J̄ᵀ. τ_F's sign: see fuzzy.rs.

use super::arm::{ArmState, Joints};
use super::common::{coriolis_feedforward, null_space_damping, nullspace_or_identity, swivel_spring, MM};
use super::fuzzy::{fuzzy_basis, AdaptiveFuzzy};
use super::gains::PoseGains;
use super::impedance::{orientation_error, pose_wrench, Gains3};
use super::rcm::rcm_orientation;
use super::swivel_force::swivel_force;
use crate::interface::{ControlInputs, Controller, RobotState};
use nalgebra::{Rotation3, SVector, Vector3, Vector6};
use trocar_model::Model;

/// The `ccc` / `secs` controller: 6-D tip compliance toward the RCM-respecting pose, plus (for
/// `secs`) the swivel safety force in the null space and the MIMO fuzzy compensator.
pub struct PoseCompliance {
    safety: bool,
    /// Gains (002 Table I by default).
    pub gains: PoseGains,
    /// The MIMO fuzzy compensator's weights Θ (6 × 7; adapted by `secs` only).
    pub fuzzy: AdaptiveFuzzy<6>,
    /// The swivel force F_ψ on the elbow of the last step (N, base frame; zero for `ccc`).
    pub swivel_force: Vector3<f64>,
}

impl PoseCompliance {
    /// `secs` when `safety`, else `ccc`, for the controller's own `model` (its arm frames
    /// named, see [`ArmFrames::of`](super::arm::ArmFrames::of); the caller's
    /// [`ArmModel`](super::arm::ArmModel) computes the [`ArmState`] it steps on).
    pub fn new(model: &Model<7>, gains: PoseGains, safety: bool) -> Result<Self, trocar_model::ModelError> {
        model.arm_frames()?;
        Ok(Self {
            safety,
            gains,
            fuzzy: AdaptiveFuzzy::default(),
            swivel_force: Vector3::zeros(),
        })
    }
}

impl Controller for PoseCompliance {
    fn name(&self) -> &str {
        if self.safety {
            "secs"
        } else {
            "ccc"
        }
    }

    fn reset(&mut self) {
        self.fuzzy.reset();
        self.swivel_force = Vector3::zeros();
    }

    fn step(&mut self, state: &RobotState, arm: &ArmState, inputs: &ControlInputs) -> Joints {
        let g = self.gains;
        let (qd, dt) = (&state.qd, inputs.dt);
        let m_inv = arm.mass_inverse;
        let r_des = rcm_orientation(
            &arm.tip_rotation,
            &arm.tool_axis,
            &inputs.tip_desired,
            &inputs.trocar.position,
        );
        let kp = Gains3 {
            stiffness: Vector3::new(g.stiffness[0], g.stiffness[1], g.stiffness[2]),
            damping: Vector3::new(g.damping[0], g.damping[1], g.damping[2]),
        };
        let ko = Gains3 {
            stiffness: Vector3::new(g.stiffness[3], g.stiffness[4], g.stiffness[5]),
            damping: Vector3::new(g.damping[3], g.damping[4], g.damping[5]),
        };
        let mut wrench = pose_wrench(
            &kp,
            &ko,
            &arm.tip,
            &arm.tip_rotation,
            &arm.tip_twist,
            &inputs.tip_desired,
            &r_des,
            &inputs.tip_desired_velocity,
        );
        let n6 = nullspace_or_identity(&arm.j_tip, &m_inv);
        let mut tau_null = Joints::zeros();

        if self.safety {
            let band = swivel_spring(&inputs.swivel_band, &g.swivel);
            self.swivel_force = swivel_force(
                &band,
                arm.swivel.angle,
                arm.swivel_rate,
                &arm.shoulder,
                &arm.elbow,
                &arm.wrist,
            );
            tau_null = n6 * (arm.j_elbow.transpose() * self.swivel_force);
            // MIMO fuzzy on the 14 inputs of 002 eq. 12; pose error in mm and mrad.
            let (roll, pitch, yaw) = Rotation3::from_matrix_unchecked(arm.tip_rotation).euler_angles();
            let t = &arm.tip_twist;
            let z = SVector::<f64, 14>::from_row_slice(&[
                arm.tip.x,
                arm.tip.y,
                arm.tip.z,
                roll,
                pitch,
                yaw,
                t[0],
                t[1],
                t[2],
                t[3],
                t[4],
                t[5],
                arm.swivel.angle,
                arm.swivel_rate,
            ]);
            let xi = fuzzy_basis(&z);
            let pos_err = inputs.tip_desired - arm.tip;
            let rot_err = orientation_error(&arm.tip_rotation, &r_des);
            let e = Vector6::new(pos_err.x, pos_err.y, pos_err.z, rot_err.x, rot_err.y, rot_err.z) * MM;
            let vel_err = inputs.tip_desired_velocity - arm.tip_velocity();
            // The RCM orientation task has two DoF: the roll about the tool axis is free (R_d
            // follows it), so it must not drive the adaptation nor receive compensation.
            let u = arm.tool_axis;
            let w = Vector3::new(t[3], t[4], t[5]);
            let w_perp = w - u * u.dot(&w);
            let e_rate = Vector6::new(vel_err.x, vel_err.y, vel_err.z, -w_perp.x, -w_perp.y, -w_perp.z) * MM;
            let gains = g.fuzzy.rows::<6>(0);
            self.fuzzy.update(&gains, &xi, &e, &e_rate, dt);
            let f = self.fuzzy.output(&xi);
            let m = Vector3::new(f[3], f[4], f[5]);
            let m_perp = m - u * u.dot(&m);
            wrench += Vector6::new(f[0], f[1], f[2], m_perp.x, m_perp.y, m_perp.z);
        }

        arm.j_tip.transpose() * wrench
            + tau_null
            + coriolis_feedforward(g.coriolis_compensation, arm)
            + null_space_damping(&n6, &g.null_damping, qd)
    }
}
