//! `dcac` — decoupled Cartesian admittance control (Sandoval et al.), 001's baseline:
//!   τ = τ_T1 + τ_N11.
//! `ihrcc` — improved human-robot collaborative control (001 eq. 24):
//!   τ = τ_T1 + τ_T2 + τ_N11 + τ_N12 + τ_N2.
//!
//!   F_T   = K_X (X_d − X) + D_X (Ẋ_d − Ẋ)                 (001 eq. 10, without feed-forward)
//!   τ_T1  = J_Tᵀ F_T
//!   e_N1  = −(I − ûûᵀ)(P_t − X)/λ,  F_N = −K_N e_N1 − D_N ė_N1     (001 eq. 16, see rcm.rs)
//!   τ_N11 = N_Tᵀ J_Wᵀ F_N                                  (001 eq. 17)
//!   τ_T2  = J_Tᵀ θ_Xᵀ ξ(X_d, Ẋ_d, X, Ẋ)                     (001 eq. 22, Jᵀ where J is printed)
//!   τ_N12 = N_Tᵀ J_Wᵀ θ_Nᵀ ξ(N_1d, Ṅ_1d, N_1, Ṅ_1)           (001 eq. 23, same)
//!   τ_N2  = N_{T,W}ᵀ J_Eᵀ F_ψ                              (001 eq. 18 with the stacked [J_T; J_W])
//! plus Ĉ q̇ and joint damping in the deepest null space (docs/controllers.md).

use super::arm::{ArmState, Differentiator, Joints};
use super::common::{
    coriolis_feedforward, lateral_rows, null_space_joint_terms, nullspace_or_identity, stack_lateral, swivel_spring, MM,
};
use super::fuzzy::{fuzzy_basis, AdaptiveFuzzy};
use super::gains::HierarchicalGains;
use super::rcm::wrist_error_lambda;
use super::swivel_force::swivel_force;
use crate::interface::{ControlInputs, Controller, RobotState};
use nalgebra::{SVector, Vector3};
use trocar_model::Model;

/// The `dcac` / `ihrcc` controller: tip impedance, RCM wrist task in the tip's null space and,
/// for `ihrcc`, the two fuzzy compensators and the swivel safety force in the second null space.
pub struct HierarchicalRcm {
    compensated: bool,
    /// Gains (001 Table I by default).
    pub gains: HierarchicalGains,
    rcm_error_rate: Differentiator,
    /// θ_X: fuzzy compensator of the tip task (001 eq. 22; adapted by `ihrcc` only).
    pub fuzzy_tip: AdaptiveFuzzy<3>,
    /// θ_N: fuzzy compensator of the RCM wrist task (001 eq. 23; adapted by `ihrcc` only).
    pub fuzzy_rcm: AdaptiveFuzzy<3>,
    /// The swivel force of the last step (N), for telemetry.
    pub swivel_force: Vector3<f64>,
    /// θ_Xᵀξ of the last step: the tip-task force the compensator adds (N; zero for `dcac` or
    /// with `compensator = false`).
    pub tip_compensation: Vector3<f64>,
    /// θ_Nᵀξ of the last step: the force the compensator adds to the RCM wrist task (N).
    pub rcm_compensation: Vector3<f64>,
}

/// Fuzzy input (desired, desired rate, actual, actual rate): 12 values.
fn fuzzy_input(
    desired: &Vector3<f64>,
    desired_rate: &Vector3<f64>,
    actual: &Vector3<f64>,
    actual_rate: &Vector3<f64>,
) -> SVector<f64, 12> {
    let mut z = SVector::<f64, 12>::zeros();
    z.fixed_rows_mut::<3>(0).copy_from(desired);
    z.fixed_rows_mut::<3>(3).copy_from(desired_rate);
    z.fixed_rows_mut::<3>(6).copy_from(actual);
    z.fixed_rows_mut::<3>(9).copy_from(actual_rate);
    z
}

impl HierarchicalRcm {
    /// `ihrcc` when `compensated`, else `dcac`, for the controller's own `model` (its arm
    /// frames named, see [`ArmFrames::of`](super::arm::ArmFrames::of); the caller's
    /// [`ArmModel`](super::arm::ArmModel) computes the [`ArmState`] it steps on).
    pub fn new(
        model: &Model<7>,
        gains: HierarchicalGains,
        compensated: bool,
    ) -> Result<Self, trocar_model::ModelError> {
        model.arm_frames()?;
        Ok(Self {
            compensated,
            gains,
            rcm_error_rate: Differentiator::new(50.0),
            fuzzy_tip: AdaptiveFuzzy::default(),
            fuzzy_rcm: AdaptiveFuzzy::default(),
            swivel_force: Vector3::zeros(),
            tip_compensation: Vector3::zeros(),
            rcm_compensation: Vector3::zeros(),
        })
    }
}

impl Controller for HierarchicalRcm {
    fn name(&self) -> &str {
        if self.compensated {
            "ihrcc"
        } else {
            "dcac"
        }
    }

    fn reset(&mut self) {
        self.rcm_error_rate.reset();
        self.fuzzy_tip.reset();
        self.fuzzy_rcm.reset();
        self.swivel_force = Vector3::zeros();
        self.tip_compensation = Vector3::zeros();
        self.rcm_compensation = Vector3::zeros();
    }

    fn step(&mut self, state: &RobotState, arm: &ArmState, inputs: &ControlInputs) -> Joints {
        let g = self.gains;
        let (qd, dt) = (&state.qd, inputs.dt);
        let m_inv = arm.mass_inverse;
        let jt = arm.j_tip_position();
        let (x, xd) = (arm.tip, arm.tip_velocity());
        let (x_des, xd_des) = (inputs.tip_desired, inputs.tip_desired_velocity);

        let f_t = Vector3::from(g.tip_stiffness).component_mul(&(x_des - x))
            + Vector3::from(g.tip_damping).component_mul(&(xd_des - xd));
        let e_n = wrist_error_lambda(&inputs.trocar.position, &x, &arm.wrist, g.lambda);
        let e_n_rate = self.rcm_error_rate.update(&e_n, dt);
        let mut f_n =
            -Vector3::from(g.rcm_stiffness).component_mul(&e_n) - Vector3::from(g.rcm_damping).component_mul(&e_n_rate);
        let mut f_task = f_t;
        let n_t = nullspace_or_identity(&jt, &m_inv);
        let n_tw = nullspace_or_identity(&stack_lateral(&jt, &lateral_rows(&arm.j_wrist, &arm.tool_axis)), &m_inv);
        let mut tau_swivel = Joints::zeros();

        if self.compensated && g.compensator {
            // Decoupled fuzzy compensators (001 eqs. 21–23), errors in mm.
            let xi_x = fuzzy_basis(&fuzzy_input(&x_des, &xd_des, &x, &xd));
            self.fuzzy_tip.update(
                &g.fuzzy.rows::<3>(0),
                &xi_x,
                &((x_des - x) * MM),
                &((xd_des - xd) * MM),
                dt,
            );
            self.tip_compensation = self.fuzzy_tip.output(&xi_x);
            f_task += self.tip_compensation;
            let n1 = arm.wrist;
            let n1_rate = arm.wrist_velocity;
            let (n1d, n1d_rate) = (n1 - e_n, n1_rate - e_n_rate);
            let xi_n = fuzzy_basis(&fuzzy_input(&n1d, &n1d_rate, &n1, &n1_rate));
            self.fuzzy_rcm
                .update(&g.fuzzy.rows::<3>(3), &xi_n, &(-e_n * MM), &(-e_n_rate * MM), dt);
            self.rcm_compensation = self.fuzzy_rcm.output(&xi_n);
            f_n += self.rcm_compensation;
        }
        if self.compensated {
            // Swivel safety in the second null space (001 eq. 18).
            let band = swivel_spring(&inputs.swivel_band, &g.swivel);
            self.swivel_force = swivel_force(
                &band,
                arm.swivel.angle,
                arm.swivel_rate,
                &arm.shoulder,
                &arm.elbow,
                &arm.wrist,
            );
            tau_swivel = n_tw * (arm.j_elbow.transpose() * self.swivel_force);
        }

        let tau_t = jt.transpose() * f_task;
        let tau_n = n_t * (arm.j_wrist.transpose() * f_n);
        tau_t
            + tau_n
            + tau_swivel
            + coriolis_feedforward(g.coriolis_compensation, arm)
            + null_space_joint_terms(&n_tw, &g.null_damping, g.soft_joint_limits, arm, qd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::test_fixtures::holding_the_start_pose as at_start;

    #[test]
    fn the_compensator_flag_zeroes_both_fuzzy_terms_and_nothing_else() {
        let (state, arm, mut inputs) = at_start();
        // A tip error and an RCM error (the trocar 2 mm off the shaft).
        inputs.tip_desired += Vector3::new(0.002, 0.0, 0.0);
        inputs.trocar.position += Vector3::new(0.0, 0.002, 0.0);
        let model = trocar_model::lwr4plus();
        let mut on = HierarchicalRcm::new(&model, HierarchicalGains::default(), true).unwrap();
        let off_gains = HierarchicalGains {
            compensator: false,
            ..HierarchicalGains::default()
        };
        let mut off = HierarchicalRcm::new(&model, off_gains, true).unwrap();
        let mut dcac = HierarchicalRcm::new(&model, HierarchicalGains::default(), false).unwrap();
        let (mut tau_on, mut tau_off, mut tau_dcac) = (Joints::zeros(), Joints::zeros(), Joints::zeros());
        for _ in 0..1000 {
            tau_on = on.step(&state, &arm, &inputs);
            tau_off = off.step(&state, &arm, &inputs);
            tau_dcac = dcac.step(&state, &arm, &inputs);
        }
        // The compensators learn forces along the errors: +x at the tip; the wrist moves away
        // from the side the trocar lies on (e_N1 = −(I − ûûᵀ)(P_t − X)/λ, F_N ∝ −e_N1).
        assert!(on.tip_compensation.x > 0.1, "θ_Xᵀξ = {}", on.tip_compensation);
        let e_n = wrist_error_lambda(&inputs.trocar.position, &arm.tip, &arm.wrist, 0.5);
        assert!(on.rcm_compensation.dot(&e_n) < 0.0, "θ_Nᵀξ = {}", on.rcm_compensation);
        assert_eq!(off.tip_compensation, Vector3::zeros());
        assert_eq!(off.rcm_compensation, Vector3::zeros());
        assert_eq!(off.fuzzy_tip.theta, AdaptiveFuzzy::<3>::default().theta);
        // Off, IHRCC is DCAC plus the swivel term, which is zero at the start (ψ mid-band).
        assert_eq!(off.swivel_force, Vector3::zeros());
        assert!((tau_off - tau_dcac).norm() < 1e-12, "{tau_off} vs {tau_dcac}");
        assert!((tau_on - tau_off).norm() > 1e-3);
    }

    #[test]
    fn the_default_fuzzy_bound_lets_the_compensator_correct_millimetres() {
        // 001 Table I's M_Θ = 0.5 caps θᵀξ at 0.5‖ξ‖: a fraction of a newton against
        // K_X = 3000 N/m. The derived bound must allow at least a millimetre of correction.
        let (_, arm, inputs) = at_start();
        let xi = fuzzy_basis(&fuzzy_input(
            &inputs.tip_desired,
            &Vector3::zeros(),
            &arm.tip,
            &Vector3::zeros(),
        ));
        let gains = HierarchicalGains::default();
        for i in 0..6 {
            let reach = gains.fuzzy.bound[i] * xi.norm();
            assert!(reach >= 3.0, "row {i}: M_Θ‖ξ‖ = {reach:.2} N < 3 N (1 mm at K_X)");
        }
        assert!(
            0.5 * xi.norm() < 0.5,
            "Table I's bound is inert: {:.3} N",
            0.5 * xi.norm()
        );
    }
}
