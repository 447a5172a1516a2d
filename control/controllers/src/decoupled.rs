//! `decoupled` — 000's baseline (Sandoval et al., ref. \[10\]): Cartesian admittance on the tip and
//! a wrist spring toward the RCM wrist target, projected into the tip's null space.
//! `neural-admittance` — 000 eqs. 32–33: the same plus the RBF offset r_nn on the reference.
//!
//!   r_1c, ṙ_1c  = admittance(F̂_ext; r_1d, ṙ_1d)                       (000 eq. 14)
//!   r_c         = r_1c + r_nn,  r_nn = Ω ξ(r₁, ṙ₁)                      (000 eqs. 30, 33)
//!   τ_T         = J₁ᵀ (K₁ (r_c − r₁) + D₁ (ṙ_1c − ṙ₁))                 (000 eqs. 28, 33)
//!   r_2d        = wrist target through the trocar                        (000 eq. 24)
//!   τ_N         = N₁ᵀ J₂ᵀ (K₂ (r_2d − r₂) + D₂ (ṙ_2d − ṙ₂))             (000 eqs. 17, 29)
//!   τ           = τ_T + τ_N + Ĉ q̇ + N₂ᵀ(−D_null q̇)                    (000 eqs. 26–27, 32)
//! F̂_ext is the tip force from the generalised-momentum observer, F̂ = (J₁ᵀ)⁺ τ̂_ext.
//! Sign of the damping: 000 eq. 28 writes −D₁ė with e = r_1c − r₁, which would feed velocity
//! back positively; the damping must oppose the tip's velocity relative to the reference.

use super::admittance::{AdmittanceGains, AdmittanceModel};
use super::arm::{ArmState, Differentiator, Joints};
use super::common::{lateral_rows, null_space_damping, nullspace_or_identity, stack_lateral};
use super::gains::DecoupledGains;
use super::observer::MomentumObserver;
use super::rbf::{rbf_basis, RbfNetwork, RbfSettings};
use super::rcm::wrist_target;
use crate::interface::{ControlInputs, Controller, RobotState};
use nalgebra::{SVector, Vector3};
use trocar_model::{Data, Model};

/// The `decoupled` / `neural-admittance` controller: tip admittance on the observed tip force,
/// wrist spring to the RCM wrist target in the tip's null space, and (neural) the RBF offsets.
pub struct DecoupledAdmittance {
    name: &'static str,
    /// Gains (000 Sec. 3 by default).
    pub gains: DecoupledGains,
    /// The controller's own model, for the one term [`ArmState`] does not carry: the Coriolis
    /// matrix C(q, q̇) the momentum observer needs (000 eq. 12).
    model: Model<7>,
    data: Data<7>,
    observer: MomentumObserver<7>,
    admittance: AdmittanceModel,
    /// `Some` for `neural-admittance`: the settings, the tip network and the wrist network.
    rbf: Option<(RbfSettings<6>, RbfNetwork<6>, RbfNetwork<6>)>,
    wrist_target_rate: Differentiator,
    /// Last estimated tip force (N), for telemetry and tests.
    pub tip_force_estimate: Vector3<f64>,
}

impl DecoupledAdmittance {
    /// `neural-admittance` when `neural`, else `decoupled`, on the controller's own `model` (its arm
    /// frames named, see [`ArmFrames::of`](super::arm::ArmFrames::of)).
    pub fn new(model: Model<7>, gains: DecoupledGains, neural: bool) -> Result<Self, trocar_model::ModelError> {
        model.arm_frames()?;
        let rbf = neural.then(|| {
            let mut s = RbfSettings::paper();
            s.rate = gains.rbf_rate;
            s.leakage = gains.rbf_leakage;
            (s, RbfNetwork::default(), RbfNetwork::default())
        });
        Ok(Self {
            name: if neural { "neural-admittance" } else { "decoupled" },
            observer: MomentumObserver::new(SVector::repeat(gains.observer_gain)),
            gains,
            model,
            data: Data::new(),
            admittance: AdmittanceModel::default(),
            rbf,
            wrist_target_rate: Differentiator::new(50.0),
            tip_force_estimate: Vector3::zeros(),
        })
    }

    /// The RBF offset r_nn currently applied (zero for `decoupled`).
    pub fn neural_offset(&self, tip: &Vector3<f64>, tip_velocity: &Vector3<f64>) -> Vector3<f64> {
        match &self.rbf {
            Some((s, net, _)) => net.output(&rbf_basis(s, &rbf_input(tip, tip_velocity))),
            None => Vector3::zeros(),
        }
    }
}

fn rbf_input(tip: &Vector3<f64>, tip_velocity: &Vector3<f64>) -> SVector<f64, 6> {
    SVector::<f64, 6>::new(tip.x, tip.y, tip.z, tip_velocity.x, tip_velocity.y, tip_velocity.z)
}

/// Tip force from joint torques, F = (J Jᵀ)⁻¹ J τ, with a deadband that shrinks it to zero
/// below `deadband` (N).
pub fn tip_force_from_torque(j_tip: &nalgebra::SMatrix<f64, 3, 7>, tau_ext: &Joints, deadband: f64) -> Vector3<f64> {
    let jjt = j_tip * j_tip.transpose();
    let f = jjt
        .try_inverse()
        .map(|inv| inv * (j_tip * tau_ext))
        .unwrap_or_else(Vector3::zeros);
    let n = f.norm();
    if n <= deadband {
        Vector3::zeros()
    } else {
        f * (1.0 - deadband / n)
    }
}

impl Controller for DecoupledAdmittance {
    fn name(&self) -> &str {
        self.name
    }

    fn reset(&mut self) {
        self.observer.reset();
        self.admittance.reset();
        if let Some((_, tip_net, wrist_net)) = &mut self.rbf {
            tip_net.reset();
            wrist_net.reset();
        }
        self.wrist_target_rate.reset();
        self.tip_force_estimate = Vector3::zeros();
    }

    fn step(&mut self, state: &RobotState, arm: &ArmState, inputs: &ControlInputs) -> Joints {
        let g = &self.gains;
        let (q, qd, dt) = (&state.q, &state.qd, inputs.dt);
        let (mass, m_inv, gravity) = (arm.mass, arm.mass_inverse, arm.gravity);
        let coriolis = self.model.coriolis_matrix(&mut self.data, q, qd);
        let j1 = arm.j_tip_position();
        let (tip, tip_velocity) = (arm.tip, arm.tip_velocity());

        // Admittance on the observer's tip force (000 eq. 14).
        let tau_ext = self
            .observer
            .step(&mass, &coriolis, &gravity, qd, &state.tau_measured, dt);
        self.tip_force_estimate = tip_force_from_torque(&j1, &tau_ext, g.admittance_deadband_n);
        let adm = AdmittanceGains {
            mass: Vector3::from(g.admittance_mass),
            damping: Vector3::from(g.admittance_damping),
            stiffness: Vector3::from(g.admittance_stiffness),
        };
        let (r1c, r1c_rate) = self.admittance.step(
            &adm,
            &self.tip_force_estimate,
            dt,
            &inputs.tip_desired,
            &inputs.tip_desired_velocity,
        );

        // RBF offset (000 eqs. 30–31, 33).
        let rc = match &mut self.rbf {
            Some((settings, net, _)) => {
                let xi = rbf_basis(settings, &rbf_input(&tip, &tip_velocity));
                net.update(settings, &xi, &(r1c - tip), dt);
                r1c + net.output(&xi)
            }
            None => r1c,
        };
        let f_tip = Vector3::from(g.tip_stiffness).component_mul(&(rc - tip))
            + Vector3::from(g.tip_damping).component_mul(&(r1c_rate - tip_velocity));
        let tau_t = j1.transpose() * f_tip;

        // Wrist toward the RCM wrist target, in the tip's null space (000 eqs. 17, 24, 29).
        let r2d = wrist_target(&r1c, &inputs.trocar.position, &tip, &arm.wrist);
        let r2d_rate = self.wrist_target_rate.update(&r2d, dt);
        // The same compensation on the wrist task (departure 20): the moving RCM disturbs the
        // shaft, so the wrist spring gets its own RBF offset, learnt from e_r2 = r_2d − r₂.
        let r2c = match &mut self.rbf {
            Some((settings, _, net)) if g.rbf_on_wrist => {
                let xi = rbf_basis(settings, &rbf_input(&arm.wrist, &arm.wrist_velocity));
                net.update(settings, &xi, &(r2d - arm.wrist), dt);
                r2d + net.output(&xi)
            }
            _ => r2d,
        };
        let f_wrist = Vector3::from(g.wrist_stiffness).component_mul(&(r2c - arm.wrist))
            + Vector3::from(g.wrist_damping).component_mul(&(r2d_rate - arm.wrist_velocity));
        let n1 = nullspace_or_identity(&j1, &m_inv);
        let tau_n = n1 * (arm.j_wrist.transpose() * f_wrist);

        let n2 = nullspace_or_identity(&stack_lateral(&j1, &lateral_rows(&arm.j_wrist, &arm.tool_axis)), &m_inv);
        let coriolis_ff = if g.coriolis_compensation {
            coriolis * qd
        } else {
            Joints::zeros()
        };
        tau_t + tau_n + coriolis_ff + null_space_damping(&n2, &g.null_damping, qd)
    }
}
