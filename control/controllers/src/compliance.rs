//! `ccc` — 6-D Cartesian compliance control with online RCM orientation planning, 002's baseline:
//!   τ_C = τ_T + Ĉq̇ (+ ĝ by the KRC).
//! `secs` — safety-enhanced compliant strategy (002 eq. 15): τ_d = τ_T + τ_N + τ_F:
//!
//!   û_d   = (X_P − P_t)/‖X_P − P_t‖, R_d = Rot(û → û_d) R                        (002 eq. 3)
//!   τ_T   = Jᵀ [K_x x̃ + D_x((Ẋ_d; 0) − Ẋ)],  x̃ = (X_d − X_P; log(R_d Rᵀ))       (002 eqs. 4–5)
//!   τ_N   = N (J_Eᵀ F_ψ − τ̂_EXT),  N = I − Jᵀ J̄ᵀ                               (002 eqs. 6–8)
//!   τ_F   = Jᵀ Θ ξ(X, Ẋ, ψ, ψ̇),  Θ̇ = γ (p₁ E + p₂ Ė) ξᵀ, ‖θ_i‖ ≤ M_Θ              (002 eqs. 11–14)
//!   τ_C   = τ_T + τ_N + τ_F + Ĉq̇ + τ̂_EXT                                        (002 eqs. 2, 15)
//!
//! The two τ̂_EXT terms add up to (I − N) τ̂_EXT = Jᵀ J̄ᵀ τ̂_EXT: the external torque rejected in
//! the task space and left to act in the null space, where the nurse moves the arm. τ̂_EXT is the
//! KRC's estimate (`RobotState::tau_ext_estimate`, whose sign is the torque the environment
//! applies: 002's τ_EXT enters eq. 1 with a minus, so 002's τ̂_EXT = −ours) through a first-order
//! low-pass (002: "the filtered torque"). It is implemented and **off by default**
//! (`PoseGains::external_torque`): on our plant it rejects the abdominal wall's reaction (002's
//! tasks were virtual, without a wall) and misplaces the hand's torque in a null space held by
//! joint friction, and it raises SECS's tip RMSE by 30–65 % on every 002 experiment
//! (docs/controllers.md, "SECS and CCC").
//!
//! Departures from 002, each with its reason (docs/controllers.md, "SECS and CCC"):
//! - eq. 3: Rodrigues about û × û_d (002's û_d × û turns the wrong way; see `rcm.rs`).
//! - eq. 4: the orientation error is the rotation vector of R_d Rᵀ, not a difference of Euler
//!   angles; the position damping acts on Ẋ_d − Ẋ (002: −D_x Ẋ) in both controllers.
//! - eq. 6: the swivel force is continuous and restoring at both edges (`swivel_force.rs`).
//! - eq. 8: N = I − Jᵀ J̄ᵀ (002 prints (J⁺_M)⁻¹ of a non-square matrix).
//! - eq. 12: the orientation inputs are the rotation vector φ of R R₀ᵀ (R₀ = orientation at the
//!   first step) and its rate φ̇ = J_l(φ)⁻¹ ω, not Euler angles: with the tool pointing down the
//!   roll is near ±π and wraps (`orientation_coordinates`).
//! - eq. 13: E = (X_d − X, Ẋ_d − Ẋ) with Ė's orientation rows ω_d − ω (ω_d: the rate of û_d,
//!   `desired_tool_rate`), and eq. 14: τ_F = +JᵀΘξ (`fuzzy.rs`); Θ's rows are bounded (the same
//!   authors' projection law, 001 eq. 21) by M_Θ derived from the model error they must absorb
//!   ([`SECS_FUZZY_BOUND`](super::gains::SECS_FUZZY_BOUND)).
//! - The roll about the tool axis is free in R_d, so it neither drives nor receives compensation.

use super::arm::{ArmState, Joints};
use super::common::{coriolis_feedforward, null_space_joint_terms, nullspace_or_identity, swivel_spring, MM};
use super::fuzzy::{fuzzy_basis, AdaptiveFuzzy};
use super::gains::PoseGains;
use super::impedance::{orientation_error, pose_wrench, Gains3};
use super::rcm::rcm_orientation;
use super::swivel_force::swivel_force;
use crate::interface::{ControlInputs, Controller, RobotState};
use nalgebra::{Matrix3, Rotation3, SVector, Vector3, Vector6};
use trocar_model::Model;

/// The `ccc` / `secs` controller: 6-D tip compliance toward the RCM-respecting pose, plus (for
/// `secs`) the swivel safety force in the null space, the MIMO fuzzy compensator and the
/// task-space rejection of the estimated external torque.
pub struct PoseCompliance {
    safety: bool,
    /// Gains (002 Table I by default).
    pub gains: PoseGains,
    /// The MIMO fuzzy compensator's weights Θ (6 × 7; adapted by `secs` only).
    pub fuzzy: AdaptiveFuzzy<6>,
    /// The swivel force F_ψ on the elbow of the last step (N, base frame; zero for `ccc`).
    pub swivel_force: Vector3<f64>,
    /// The compensator's task wrench Θξ of the last step (N; Nm), zero for `ccc`.
    pub compensation: Vector6<f64>,
    /// Low-passed KRC external-torque estimate (our sign: the torque the environment applies).
    tau_ext: Joints,
    /// Tip orientation at the first step: the origin of the fuzzy inputs' orientation coordinates.
    start_rotation: Option<Matrix3<f64>>,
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
            compensation: Vector6::zeros(),
            tau_ext: Joints::zeros(),
            start_rotation: None,
        })
    }
}

/// Orientation coordinates of the fuzzy inputs (002 eq. 12's α, β, γ and their rates): the
/// rotation vector φ of `r · r0ᵀ` (how far the tool has turned since `r0`, base frame) and
/// φ̇ = J_l(φ)⁻¹ ω, the exact rate of φ for the base-frame angular velocity ω (J_l is SO(3)'s left
/// Jacobian: Ṙ Rᵀ = \[ω\]× and R = exp(\[φ\]×) R₀ give ω = J_l(φ) φ̇). Unlike Euler angles of R they
/// are 0 at the start and do not wrap for any turn below π, whatever way the tool points.
pub fn orientation_coordinates(
    r: &Matrix3<f64>,
    r0: &Matrix3<f64>,
    omega: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let phi = Rotation3::from_matrix_unchecked(r * r0.transpose()).scaled_axis();
    let theta = phi.norm();
    let k = phi.cross_matrix();
    // (1/θ² − (1 + cos θ)/(2θ sin θ)) → 1/12 as θ → 0.
    let c = if theta < 1e-4 {
        1.0 / 12.0 + theta * theta / 720.0
    } else {
        1.0 / (theta * theta) - (1.0 + theta.cos()) / (2.0 * theta * theta.sin())
    };
    let j_inv = Matrix3::identity() - k * 0.5 + k * k * c;
    (phi, j_inv * omega)
}

/// ω_d: the angular velocity of 002 eq. 3's desired tool axis û_d = (X_P − P_t)/‖X_P − P_t‖ for
/// the tip velocity `tip_velocity` and the trocar velocity `trocar_velocity` (no roll component).
pub fn desired_tool_rate(
    tip: &Vector3<f64>,
    tip_velocity: &Vector3<f64>,
    trocar: &Vector3<f64>,
    trocar_velocity: &Vector3<f64>,
) -> Vector3<f64> {
    let d = tip - trocar;
    let n = d.norm();
    if n < 1e-6 {
        return Vector3::zeros();
    }
    let u = d / n;
    let rel = tip_velocity - trocar_velocity;
    let u_dot = (rel - u * u.dot(&rel)) / n;
    u.cross(&u_dot)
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
        self.compensation = Vector6::zeros();
        self.tau_ext = Joints::zeros();
        self.start_rotation = None;
    }

    fn step(&mut self, state: &RobotState, arm: &ArmState, inputs: &ControlInputs) -> Joints {
        let g = self.gains;
        let (qd, dt) = (&state.qd, inputs.dt);
        let m_inv = arm.mass_inverse;
        // 002 eq. 3: R_d turns the actual tool axis û onto û_d = (X_P − P_t)/‖·‖, the direction
        // through the trocar from the *actual* tip X_P ("calculated based on X_P online").
        let r_des = rcm_orientation(&arm.tip_rotation, &arm.tool_axis, &arm.tip, &inputs.trocar.position);
        let kp = Gains3 {
            stiffness: Vector3::new(g.stiffness[0], g.stiffness[1], g.stiffness[2]),
            damping: Vector3::new(g.damping[0], g.damping[1], g.damping[2]),
        };
        let ko = Gains3 {
            stiffness: Vector3::new(g.stiffness[3], g.stiffness[4], g.stiffness[5]),
            damping: Vector3::new(g.damping[3], g.damping[4], g.damping[5]),
        };
        // 002 eqs. 4–5: F_T = K_x x̃ + D_x ((Ẋ_d; 0) − Ẋ).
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
        if let Some(d_roll) = g.roll_damping {
            // The roll about the tool axis: its own damping instead of D_x's (R_d leaves it free).
            let u = arm.tool_axis;
            let roll = u * u.dot(&arm.tip_angular_velocity());
            let m = ko.damping.component_mul(&roll) - roll * d_roll;
            wrench += Vector6::new(0.0, 0.0, 0.0, m.x, m.y, m.z);
        }
        // 002 eq. 8: N = I − Jᵀ J̄ᵀ with the inertia-weighted J̄ (identity if J is singular).
        let n6 = nullspace_or_identity(&arm.j_tip, &m_inv);
        let mut tau_extra = Joints::zeros();

        if self.safety {
            // 002 eq. 6: F_ψ on the elbow; eq. 7: τ_N = N (J_Eᵀ F_ψ − τ̂_EXT).
            let band = swivel_spring(&inputs.swivel_band, &g.swivel);
            self.swivel_force = swivel_force(
                &band,
                arm.swivel.angle,
                arm.swivel_rate,
                &arm.shoulder,
                &arm.elbow,
                &arm.wrist,
            );
            tau_extra = n6 * (arm.j_elbow.transpose() * self.swivel_force);
            if g.external_torque {
                // 002 eq. 2 (+τ̂_EXT) and eq. 7 (−N τ̂_EXT): (I − N) τ̂_EXT, in our sign −(I − N) τ̂_ext.
                let alpha = 1.0 - (-2.0 * std::f64::consts::PI * g.external_torque_cutoff_hz * dt).exp();
                self.tau_ext += (state.tau_ext_estimate - self.tau_ext) * alpha;
                tau_extra -= self.tau_ext - n6 * self.tau_ext;
            }

            // 002 eqs. 11–12: the MIMO fuzzy basis of the 14 inputs (X, Ẋ, ψ, ψ̇), SI units.
            let r0 = *self.start_rotation.get_or_insert(arm.tip_rotation);
            let t = &arm.tip_twist;
            let (phi, phi_rate) = orientation_coordinates(&arm.tip_rotation, &r0, &arm.tip_angular_velocity());
            let z = SVector::<f64, 14>::from_row_slice(&[
                arm.tip.x,
                arm.tip.y,
                arm.tip.z,
                phi.x,
                phi.y,
                phi.z,
                t[0],
                t[1],
                t[2],
                phi_rate.x,
                phi_rate.y,
                phi_rate.z,
                arm.swivel.angle,
                arm.swivel_rate,
            ]);
            let xi = fuzzy_basis(&z);
            // 002 eq. 13: E = (x̃, Ẋ_d − Ẋ) in mm and mrad (the paper's γ and P are tuned for them).
            let pos_err = inputs.tip_desired - arm.tip;
            let rot_err = orientation_error(&arm.tip_rotation, &r_des);
            let e = Vector6::new(pos_err.x, pos_err.y, pos_err.z, rot_err.x, rot_err.y, rot_err.z) * MM;
            let vel_err = inputs.tip_desired_velocity - arm.tip_velocity();
            // The RCM orientation task has two DoF: the roll about the tool axis is free (R_d
            // follows it), so it must not drive the adaptation nor receive compensation.
            let u = arm.tool_axis;
            // Ė's orientation rows: ω_d − ω, ω_d the rate at which eq. 3's û_d turns.
            let omega_des = desired_tool_rate(
                &arm.tip,
                &arm.tip_velocity(),
                &inputs.trocar.position,
                &inputs.trocar.velocity,
            );
            let w = arm.tip_angular_velocity() - omega_des;
            let w_perp = w - u * u.dot(&w);
            let e_rate = Vector6::new(vel_err.x, vel_err.y, vel_err.z, -w_perp.x, -w_perp.y, -w_perp.z) * MM;
            if g.compensator {
                let gains = g.fuzzy.rows::<6>(0);
                self.fuzzy.update(&gains, &xi, &e, &e_rate, dt);
                // 002 eq. 14 (sign corrected): τ_F = +Jᵀ Θ ξ.
                let f = self.fuzzy.output(&xi);
                let m = Vector3::new(f[3], f[4], f[5]);
                let m_perp = m - u * u.dot(&m);
                self.compensation = Vector6::new(f[0], f[1], f[2], m_perp.x, m_perp.y, m_perp.z);
                wrench += self.compensation;
            }
        }

        // 002 eq. 2 without ĝ (the KRC adds its own) and eq. 15.
        arm.j_tip.transpose() * wrench
            + tau_extra
            + coriolis_feedforward(g.coriolis_compensation, arm)
            + null_space_joint_terms(&n6, &g.null_damping, g.soft_joint_limits, arm, qd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::test_fixtures::holding_the_start_pose as at_start;

    #[test]
    fn the_external_torque_is_rejected_in_the_task_space_and_left_alone_in_the_null_space() {
        let (state, arm, inputs) = at_start();
        let gains = PoseGains {
            compensator: false,
            external_torque: true,
            // α = 1: the filter passes each sample through, so one step shows the whole term.
            external_torque_cutoff_hz: 1e9,
            ..PoseGains::default()
        };
        let mut secs = PoseCompliance::new(&trocar_model::lwr4plus(), gains, true).unwrap();
        let base = secs.step(&state, &arm, &inputs);
        let n6 = nullspace_or_identity(&arm.j_tip, &arm.mass_inverse);
        let task = arm.j_tip.transpose() * Vector6::new(2.0, -1.0, 3.0, 0.2, 0.1, -0.3);
        let null = n6 * Joints::from_row_slice(&[1.0, -2.0, 0.5, 1.5, -0.3, 0.2, 0.1]);
        let with = |tau_ext: Joints, c: &mut PoseCompliance| {
            c.reset();
            let s = RobotState {
                tau_ext_estimate: tau_ext,
                ..state
            };
            c.step(&s, &arm, &inputs) - base
        };
        // 002 eqs. 2 + 7: (I − N) τ̂_EXT, 002's τ̂_EXT = −ours.
        assert!((with(task, &mut secs) + task).norm() < 1e-6 * task.norm());
        assert!(with(null, &mut secs).norm() < 1e-6 * null.norm());
        // CCC (τ_d = τ_T) and SECS with the flag off ignore the estimate.
        let mut off = PoseCompliance::new(&trocar_model::lwr4plus(), PoseGains::default(), true).unwrap();
        let base_off = off.step(&state, &arm, &inputs);
        off.reset();
        let s = RobotState {
            tau_ext_estimate: task,
            ..state
        };
        assert!((off.step(&s, &arm, &inputs) - base_off).norm() < 1e-9);
        let mut ccc = PoseCompliance::new(&trocar_model::lwr4plus(), gains, false).unwrap();
        let base_ccc = ccc.step(&state, &arm, &inputs);
        assert!((ccc.step(&s, &arm, &inputs) - base_ccc).norm() < 1e-9);
    }

    #[test]
    fn roll_damping_replaces_the_orientation_damping_about_the_tool_axis_only() {
        let (state, mut arm, inputs) = at_start();
        let u = arm.tool_axis;
        let paper = PoseGains::default();
        let own = PoseGains {
            roll_damping: Some(0.06),
            ..paper
        };
        let torque = |gains: PoseGains, arm: &ArmState| {
            let mut ccc = PoseCompliance::new(&trocar_model::lwr4plus(), gains, false).unwrap();
            ccc.step(&state, arm, &inputs)
        };
        // A pure roll rate of 1 rad/s: D_x (3.5) gives way to 0.06 Nm·s/rad about û.
        arm.tip_twist = Vector6::new(0.0, 0.0, 0.0, u.x, u.y, u.z);
        let diff = torque(own, &arm) - torque(paper, &arm);
        let m = u * (paper.damping[3] - 0.06);
        let expected = arm.j_tip.transpose() * Vector6::new(0.0, 0.0, 0.0, m.x, m.y, m.z);
        assert!(
            (diff - expected).norm() < 1e-9 * expected.norm(),
            "{diff} vs {expected}"
        );
        // A tilt rate (⊥ û) is damped by D_x either way.
        let tilt = u.cross(&Vector3::x()).normalize();
        arm.tip_twist = Vector6::new(0.0, 0.0, 0.0, tilt.x, tilt.y, tilt.z);
        assert!((torque(own, &arm) - torque(paper, &arm)).norm() < 1e-9);
    }

    #[test]
    fn the_compensator_flag_zeroes_the_fuzzy_term() {
        let (state, arm, mut inputs) = at_start();
        inputs.tip_desired += Vector3::new(0.002, 0.0, 0.0);
        let mut on = PoseCompliance::new(&trocar_model::lwr4plus(), PoseGains::default(), true).unwrap();
        let gains = PoseGains {
            compensator: false,
            ..PoseGains::default()
        };
        let mut off = PoseCompliance::new(&trocar_model::lwr4plus(), gains, true).unwrap();
        for _ in 0..1000 {
            on.step(&state, &arm, &inputs);
            off.step(&state, &arm, &inputs);
        }
        assert!(
            on.compensation[0] > 0.1,
            "learns a force along the error: {}",
            on.compensation
        );
        assert_eq!(off.compensation, Vector6::zeros());
        assert_eq!(off.fuzzy.theta, AdaptiveFuzzy::<6>::default().theta);
    }

    #[test]
    fn desired_tool_rate_is_the_rate_of_the_tip_trocar_direction() {
        let trocar = Vector3::new(0.1, 0.2, 0.4);
        let tip = Vector3::new(0.12, 0.18, 0.3);
        let (v, vt) = (Vector3::new(0.03, -0.02, 0.01), Vector3::new(0.0, 0.01, 0.0));
        let w = desired_tool_rate(&tip, &v, &trocar, &vt);
        let h = 1e-7;
        let u = |t: f64| ((tip + v * t) - (trocar + vt * t)).normalize();
        let u_dot = (u(h) - u(0.0)) / h;
        assert!((w.cross(&u(0.0)) - u_dot).norm() < 1e-6, "{w} × û vs {u_dot}");
        assert!(w.dot(&u(0.0)).abs() < 1e-12, "no roll");
    }

    #[test]
    fn orientation_coordinates_start_at_zero_do_not_wrap_and_differentiate_exactly() {
        // Tool pointing straight down: R = Rx(π), where roll-pitch-yaw angles sit on ±π.
        let r0 = Rotation3::from_euler_angles(std::f64::consts::PI, 0.0, 0.0).into_inner();
        let (phi, rate) = orientation_coordinates(&r0, &r0, &Vector3::zeros());
        assert!(phi.norm() < 1e-12 && rate.norm() < 1e-12);
        // Small turns either way about the x axis: continuous through the Euler wrap.
        for s in [-1.0, 1.0] {
            let r = Rotation3::from_scaled_axis(Vector3::new(0.01 * s, 0.0, 0.0)).into_inner() * r0;
            let (phi, _) = orientation_coordinates(&r, &r0, &Vector3::zeros());
            assert!((phi - Vector3::new(0.01 * s, 0.0, 0.0)).norm() < 1e-12);
        }
        // φ̇ = J_l⁻¹ω matches a finite difference of φ along a constant ω from a turned pose.
        let omega = Vector3::new(0.3, -0.2, 0.5);
        let r = Rotation3::from_scaled_axis(Vector3::new(0.4, 0.2, -0.3)).into_inner() * r0;
        let h = 1e-6;
        let r_next = Rotation3::from_scaled_axis(omega * h).into_inner() * r;
        let (phi_a, rate) = orientation_coordinates(&r, &r0, &omega);
        let (phi_b, _) = orientation_coordinates(&r_next, &r0, &omega);
        assert!(((phi_b - phi_a) / h - rate).norm() < 1e-5, "{rate}");
    }
}
