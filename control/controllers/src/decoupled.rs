//! `decoupled` — 000's baseline (Sandoval et al., ref. \[10\]): Cartesian admittance on the tip and
//! a wrist spring toward the RCM wrist target, projected into the tip's null space.
//! `neural-admittance` — 000 eqs. 32–33: the same plus the RBF offset r_nn on the reference.
//!
//!   r_1c, ṙ_1c  = admittance(F̂_ext; r_1d, ṙ_1d)                       (000 eq. 14)
//!   r_c         = r_1c + r_nn,  r_nn = Ω ξ(Z),  Z = ((r₁ − r₁,₀)/s_r, ṙ₁/s_v)  (000 eqs. 21, 30, 33)
//!   τ_T         = J₁ᵀ (K₁ (r_c − r₁) + D₁ (ṙ_1c − ṙ₁))                 (000 eqs. 28, 33)
//!   r_2d        = wrist target through the trocar                        (000 eq. 24)
//!   τ_N         = N₁ᵀ J₂ᵀ (K₂ (r_2d − r₂) + D₂ (ṙ_2d − ṙ₂))             (000 eqs. 17, 29)
//!   τ           = τ_T + τ_N + Ĉ q̇ + N₂ᵀ(−D_null q̇)                    (000 eqs. 26–27, 32)
//! F̂_ext is the tip part of the generalised-momentum observer's τ̂_ext: τ̂_ext is split by least
//! squares into a tip force and a force on the shaft at the trocar, perpendicular to the shaft,
//! τ̂_ext ≈ J₁ᵀ F_eX + J_cᵀ B F_eN (000 Sec. 2: F_e = F_eX + F_eN), so the wall's push on the
//! shaft does not move the admittance reference (000 Sec. 2.2: r_1c is "not influenced by the
//! force on the tool shaft F_e").
//! The network (000 Sec. 3.0.2) has 6 nodes per input dimension of Z (36 nodes, [`rbf`]); its
//! inputs are scaled so that the paper's centres −3 … 3.5 span the workspace (docs/controllers.md).
//!
//! [`rbf`]: super::rbf
//! Sign of the damping: 000 eq. 28 writes −D₁ė with e = r_1c − r₁, which would feed velocity
//! back positively; the damping must oppose the tip's velocity relative to the reference.

use super::admittance::{AdmittanceGains, AdmittanceModel};
use super::arm::{ArmState, Differentiator, Joints};
use super::common::{lateral_rows, null_space_joint_terms, nullspace_or_identity, stack_lateral};
use super::gains::DecoupledGains;
use super::observer::MomentumObserver;
use super::rbf::{rbf_basis_per_input, RbfNetwork, RbfSettings};
use super::rcm::wrist_target;
use crate::interface::{ControlInputs, Controller, RobotState};
use nalgebra::{SMatrix, SVector, Vector3};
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
    rbf: Option<(RbfSettings<6>, RbfNetwork<RBF_NODES>, RbfNetwork<RBF_NODES>)>,
    /// r₁,₀ and r₂,₀: tip and wrist at the first step, the origin of the RBF inputs.
    rbf_origin: Option<(Vector3<f64>, Vector3<f64>)>,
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
            rbf_origin: None,
            wrist_target_rate: Differentiator::new(50.0),
            tip_force_estimate: Vector3::zeros(),
        })
    }

    /// The RBF offset r_nn currently applied (zero for `decoupled`).
    pub fn neural_offset(&self, tip: &Vector3<f64>, tip_velocity: &Vector3<f64>) -> Vector3<f64> {
        match (&self.rbf, &self.rbf_origin) {
            (Some((s, net, _)), Some((origin, _))) => net.output(&rbf_basis_per_input(
                s,
                &rbf_input(&self.gains, origin, tip, tip_velocity),
            )),
            _ => Vector3::zeros(),
        }
    }
}

/// Nodes of each RBF network: 6 per input dimension of Z (000 Sec. 3.0.2).
pub const RBF_NODES: usize = 36;

/// Z = ((r − r₀) / s_r, ṙ / s_v): the scaled network input (docs/controllers.md).
fn rbf_input(
    g: &DecoupledGains,
    origin: &Vector3<f64>,
    position: &Vector3<f64>,
    velocity: &Vector3<f64>,
) -> SVector<f64, 6> {
    let p = (position - origin) / g.rbf_position_scale_m;
    let v = velocity / g.rbf_velocity_scale_m_s;
    SVector::<f64, 6>::new(p.x, p.y, p.z, v.x, v.y, v.z)
}

/// The tip force F_eX of τ_ext = J₁ᵀ F_eX + J_cᵀ B F_eN + residual (least squares): `j_tip` is
/// the 6 × 7 tip Jacobian (linear rows first), `axis` the unit shaft direction, `trocar` the
/// trocar; J_c is the Jacobian of the shaft point c closest to the trocar and B spans the plane
/// perpendicular to the shaft (the wall pushes only sideways). Shrunk to zero below `deadband`
/// (N). Falls back to [`tip_force_from_torque`] if the 5 × 5 normal matrix is singular.
pub fn tip_force_without_shaft_force(
    j_tip: &SMatrix<f64, 6, 7>,
    tip: &Vector3<f64>,
    axis: &Vector3<f64>,
    trocar: &Vector3<f64>,
    tau_ext: &Joints,
    deadband: f64,
) -> Vector3<f64> {
    let j1: SMatrix<f64, 3, 7> = j_tip.fixed_rows::<3>(0).into_owned();
    let jw: SMatrix<f64, 3, 7> = j_tip.fixed_rows::<3>(3).into_owned();
    let c = tip + axis * axis.dot(&(trocar - tip));
    // ċ = v_tip + ω × (c − tip) = (J₁ − [c − tip]× J_ω) q̇.
    let jc = j1 - (c - tip).cross_matrix() * jw;
    let helper = if axis.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let b1 = axis.cross(&helper).normalize();
    let b2 = axis.cross(&b1);
    let mut a = SMatrix::<f64, 7, 5>::zeros();
    a.fixed_columns_mut::<3>(0).copy_from(&j1.transpose());
    a.set_column(3, &(jc.transpose() * b1));
    a.set_column(4, &(jc.transpose() * b2));
    let Some(inv) = (a.transpose() * a).try_inverse() else {
        return tip_force_from_torque(&j1, tau_ext, deadband);
    };
    let x = inv * (a.transpose() * tau_ext);
    deadband_shrink(Vector3::new(x[0], x[1], x[2]), deadband)
}

fn deadband_shrink(f: Vector3<f64>, deadband: f64) -> Vector3<f64> {
    let n = f.norm();
    if n <= deadband {
        Vector3::zeros()
    } else {
        f * (1.0 - deadband / n)
    }
}

/// Tip force from joint torques, F = (J Jᵀ)⁻¹ J τ, with a deadband that shrinks it to zero
/// below `deadband` (N).
pub fn tip_force_from_torque(j_tip: &nalgebra::SMatrix<f64, 3, 7>, tau_ext: &Joints, deadband: f64) -> Vector3<f64> {
    let jjt = j_tip * j_tip.transpose();
    let f = jjt
        .try_inverse()
        .map(|inv| inv * (j_tip * tau_ext))
        .unwrap_or_else(Vector3::zeros);
    deadband_shrink(f, deadband)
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
        self.rbf_origin = None;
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
        self.tip_force_estimate = if g.admittance_excludes_shaft_force {
            tip_force_without_shaft_force(
                &arm.j_tip,
                &tip,
                &arm.tool_axis,
                &inputs.trocar.position,
                &tau_ext,
                g.admittance_deadband_n,
            )
        } else {
            tip_force_from_torque(&j1, &tau_ext, g.admittance_deadband_n)
        };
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

        // RBF offset (000 eqs. 30–31, 33), inputs relative to the first tip and wrist.
        let (tip0, wrist0) = *self.rbf_origin.get_or_insert((tip, arm.wrist));
        let rc = match &mut self.rbf {
            Some((settings, net, _)) => {
                let xi = rbf_basis_per_input(settings, &rbf_input(g, &tip0, &tip, &tip_velocity));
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
        // Variant, not in 000 (departure 20): the wrist spring gets its own RBF offset, learnt
        // from e_r2 = r_2d − r₂.
        let r2c = match &mut self.rbf {
            Some((settings, _, net)) if g.rbf_on_wrist => {
                let xi = rbf_basis_per_input(settings, &rbf_input(g, &wrist0, &arm.wrist, &arm.wrist_velocity));
                net.update(settings, &xi, &(r2d - arm.wrist), dt);
                let offset = net.output(&xi);
                let max = g.rbf_wrist_max_offset_m;
                r2d + offset * (max / offset.norm().max(max))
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
        tau_t + tau_n + coriolis_ff + null_space_joint_terms(&n2, &g.null_damping, g.soft_joint_limits, arm, qd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sideways_push_on_the_shaft_at_the_trocar_is_not_read_as_a_tip_force() {
        // A generic full-rank Jacobian; the shaft leans in the x–z plane, the trocar 0.1 m up it.
        let j_tip =
            SMatrix::<f64, 6, 7>::from_fn(|r, c| ((r * 7 + c) as f64 * 0.37).sin() + if r == c { 1.0 } else { 0.0 });
        let tip = Vector3::new(0.1, 0.4, 0.2);
        let axis = Vector3::new(0.2, 0.0, -1.0).normalize();
        let trocar = tip - axis * 0.1;
        let j1: SMatrix<f64, 3, 7> = j_tip.fixed_rows::<3>(0).into_owned();
        let jw: SMatrix<f64, 3, 7> = j_tip.fixed_rows::<3>(3).into_owned();
        let jc = j1 - (trocar - tip).cross_matrix() * jw;
        let shaft_force = Vector3::new(0.0, 15.0, 0.0); // ⟂ to the shaft
        let tip_force = Vector3::new(2.0, -1.0, 3.0);
        let tau = j1.transpose() * tip_force + jc.transpose() * shaft_force;
        let split = tip_force_without_shaft_force(&j_tip, &tip, &axis, &trocar, &tau, 0.0);
        assert!((split - tip_force).norm() < 1e-9, "split {split:?}");
        // Read as a tip force, the shaft push would move the admittance reference.
        let naive = tip_force_from_torque(&j1, &tau, 0.0);
        assert!((naive - tip_force).norm() > 5.0, "naive {naive:?}");
    }
}
