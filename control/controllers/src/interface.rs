//! What a controller sees and returns: the plug between the simulator (or, later, FRI) and the
//! control laws of this crate.
//!
//! **Torque split (FRI joint-impedance mode with stiffness 0, `shared/reference/fri-lwr4.md`
//! §1.9).** The KRC applies `τ_motor = τ_cmd + ĝ_KRC(q_msr) [+ Ĉ_KRC q̇]` where `ĝ_KRC` comes from
//! *its own* model and `τ_cmd` is what the remote sends as `addJntTrq`. A [`Controller`] returns
//! exactly `τ_cmd`: it must **not** add gravity again unless the KRC's gravity compensation is
//! switched off in the scenario (`krc.gravity = false`, a bare torque interface).
//!
//! A controller sees only measured quantities ([`RobotState`]: quantised joint positions, their
//! finite-difference velocity, the noisy joint-torque sensor, the KRC's external-torque estimate)
//! and the task inputs ([`ControlInputs`]); never the plant's true state.

use crate::arm::ArmState;
use nalgebra::{SVector, Vector3};

/// Joint-space vector of the 7-DoF arm.
pub type Joints = SVector<f64, 7>;

/// The measured robot state at one control cycle (what an FRI `msr` packet carries).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RobotState {
    /// Time since the start of the run (s).
    pub time: f64,
    /// Measured joint positions, quantised by the encoder resolution (rad).
    pub q: Joints,
    /// Joint velocities: backward difference of the quantised positions over one control period
    /// (rad/s; FRI reports no velocity, so every remote differentiates).
    pub qd: Joints,
    /// Link-side joint-torque sensor, averaged over the last control period, with seeded noise (Nm).
    pub tau_measured: Joints,
    /// The KRC's external-torque estimate `τ̂_ext = ĝ_KRC(q) [+ Ĉ q̇] − τ_msr` (static: it ignores
    /// `M q̈`, as the real estimate degrades under acceleration). Sign: the torque the environment
    /// applies to the joints, `M q̈ + C q̇ + g = τ_msr + τ_ext`.
    pub tau_ext_estimate: Joints,
    /// The gravity torque the KRC is adding from its own model (FRI `msr.data.gravity`).
    pub gravity_krc: Joints,
    /// The commanded torque of the previous cycle (FRI `cmd.addJntTrq` echo).
    pub tau_cmd_last: Joints,
}

impl RobotState {
    /// The arm standing still at `q` at t = 0: every velocity and torque zero.
    pub fn at_rest(q: Joints) -> Self {
        Self {
            time: 0.0,
            q,
            qd: Joints::zeros(),
            tau_measured: Joints::zeros(),
            tau_ext_estimate: Joints::zeros(),
            gravity_krc: Joints::zeros(),
            tau_cmd_last: Joints::zeros(),
        }
    }
}

/// Where the trocar is and how it moves, as the controllers use it (base frame); the wire
/// message vision sends is `trocar_shared::TrocarEstimate`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrocarMotion {
    /// Trocar (incision point) P_t, base frame (m).
    pub position: Vector3<f64>,
    /// Its velocity Ṗ_t (a moving RCM, 000), base frame (m/s).
    pub velocity: Vector3<f64>,
}

/// The safe swivel band `[ψ_minf, ψ_maxf]` of 001 Sec. II-A.4 / 002 eq. 6 (rad).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SwivelBand {
    /// Lower edge ψ_minf (rad).
    pub min: f64,
    /// Upper edge ψ_maxf (rad).
    pub max: f64,
}

impl SwivelBand {
    /// Half-width of the band around the swivel angle where teleop starts, when a scenario
    /// fixes no band (rad): the simulator and the daemon both use ψ₀ ± this.
    pub const DEFAULT_HALF_WIDTH_RAD: f64 = 0.35;

    /// The band ψ ± [`SwivelBand::DEFAULT_HALF_WIDTH_RAD`].
    pub fn around(psi: f64) -> Self {
        Self {
            min: psi - Self::DEFAULT_HALF_WIDTH_RAD,
            max: psi + Self::DEFAULT_HALF_WIDTH_RAD,
        }
    }

    /// Whether ψ (rad) lies in the band, edges included.
    pub fn contains(&self, psi: f64) -> bool {
        psi >= self.min && psi <= self.max
    }
}

/// Task inputs of one control cycle.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ControlInputs {
    /// Desired tip position X_d and velocity Ẋ_d in the robot base frame, after the master→slave
    /// mapping and the interpolation of 001 eq. 15 (m, m/s).
    pub tip_desired: Vector3<f64>,
    /// Desired tip velocity Ẋ_d, base frame (m/s).
    pub tip_desired_velocity: Vector3<f64>,
    /// Where the trocar is now (vision estimate).
    pub trocar: TrocarMotion,
    /// The safe swivel band the swivel safety force defends.
    pub swivel_band: SwivelBand,
    /// Control period (s).
    pub dt: f64,
}

/// A control law: measured state and task inputs in, `τ_cmd` (FRI `addJntTrq`, Nm) out.
/// `step` runs once per control cycle on the hot path and must not allocate.
pub trait Controller {
    /// The controller's kebab-case name, as in [`ControllerName`](crate::ControllerName)
    /// (e.g. `ihrcc`).
    fn name(&self) -> &str;
    /// Forget all internal (adaptive, filter) state; called before a run.
    fn reset(&mut self);
    /// One control cycle: the torque `τ_cmd` (Nm) to send as `addJntTrq`; the KRC adds its own
    /// ĝ(q) on top (see the module docs). `arm` is this cycle's kinematics and dynamics of
    /// `state` on the controller's own model ([`ArmModel::compute`](crate::arm::ArmModel::compute)),
    /// computed once by the caller and shared with the supervisor.
    fn step(&mut self, state: &RobotState, arm: &ArmState, inputs: &ControlInputs) -> Joints;
}

/// The simulator's and the safe stop's joint hold: hold the initial joint
/// configuration with a joint PD, `τ_cmd = K_p (q_ref − q) − K_d q̇ [+ ĝ(q)]`.
///
/// Gravity: by default the KRC adds it ([`RobotState::gravity_krc`]), so `τ_cmd` is the PD
/// alone. With `add_gravity` (use only with `krc.gravity = false`) the controller adds its own
/// model's `ĝ(q)`: the "gravity" half of the name.
#[derive(Clone, Debug)]
pub struct JointPdGravity {
    /// Joint stiffness K_p (Nm/rad).
    pub kp: Joints,
    /// Joint damping K_d (Nm·s/rad).
    pub kd: Joints,
    /// Add the model's ĝ(q) to τ_cmd (only with the KRC's gravity compensation off).
    pub add_gravity: bool,
    /// Configured reference (`None`: the first measured configuration).
    reference: Option<Joints>,
    hold: Option<Joints>,
}

impl JointPdGravity {
    /// Conservative default gains for the shipped LWR4+ at 1 kHz: the distal joints carry very
    /// little inertia (joint 7 ≈ 2·10⁻⁴ kg·m² with the tool), so their explicit (zero-order-hold)
    /// damping must stay below ≈ 2·I/dt.
    pub const DEFAULT_KP: [f64; 7] = [400.0, 400.0, 200.0, 200.0, 40.0, 20.0, 4.0];
    /// Default K_d (Nm·s/rad) to go with [`JointPdGravity::DEFAULT_KP`] (Nm/rad).
    pub const DEFAULT_KD: [f64; 7] = [20.0, 20.0, 6.0, 6.0, 0.8, 0.3, 0.06];

    /// The hold with gains (K_p, K_d); `add_gravity` adds the [`ArmState`]'s ĝ(q).
    pub fn new(kp: Joints, kd: Joints, add_gravity: bool) -> Self {
        Self {
            kp,
            kd,
            add_gravity,
            reference: None,
            hold: None,
        }
    }

    /// Hold `q_ref` instead of the first measured configuration.
    pub fn with_reference(mut self, q_ref: Joints) -> Self {
        self.reference = Some(q_ref);
        self.hold = Some(q_ref);
        self
    }
}

impl Controller for JointPdGravity {
    fn name(&self) -> &str {
        "joint-pd-gravity"
    }

    fn reset(&mut self) {
        self.hold = self.reference;
    }

    fn step(&mut self, state: &RobotState, arm: &ArmState, _inputs: &ControlInputs) -> Joints {
        let q_ref = *self.hold.get_or_insert(state.q);
        let mut tau = self.kp.component_mul(&(q_ref - state.q)) - self.kd.component_mul(&state.qd);
        if self.add_gravity {
            tau += arm.gravity;
        }
        tau
    }
}
