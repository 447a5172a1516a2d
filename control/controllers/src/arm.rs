//! The arm quantities every controller needs at one cycle, computed once from the measured
//! (q, q̇) with the controller's own model (Pinocchio's Model + Data): tip pose and twist, wrist
//! (the shaft's holder point), elbow and shoulder, their Jacobians, the tool axis, the swivel
//! angle and the dynamics M, M⁻¹, Ĉq̇, ĝ. The caller (the daemon's tick, the simulator's runner)
//! computes one [`ArmState`] per cycle with [`ArmModel::compute`] and shares it with the
//! supervisor, the telemetry and the controller: one kinematics pass per tick.

use nalgebra::{Cholesky, Matrix3, SMatrix, Vector3, Vector6};
use trocar_model::{Data, FrameId, Model, Swivel, SwivelFrames};

pub use crate::interface::Joints;

/// Frames of the arm the controllers use (named once, in the model). On the LWR4+ the wrist centre (origin of
/// `lwr_link_6`, joint θₙ₋₁ of 000 Fig. 1) lies on the tool axis, so it is the shaft's holder
/// point r₂ of 000 eq. 1 and the "wrist" N₁ of 001 Fig. 4.
#[derive(Clone, Copy, Debug)]
pub struct ArmFrames {
    /// The tool tip X (`tool_tip`).
    pub tip: FrameId,
    /// The wrist centre (`lwr_link_6`): holder point r₂ of 000, N₁ of 001.
    pub wrist: FrameId,
    /// The elbow E (`lwr_link_4`), where the swivel safety force F_ψ acts.
    pub elbow: FrameId,
    /// The shoulder S (`lwr_link_2`).
    pub shoulder: FrameId,
    /// The flange (`lwr_link_7`), where the tool is mounted.
    pub flange: FrameId,
    /// Shoulder, elbow and wrist again, as [`Model::swivel`] takes them.
    pub swivel: SwivelFrames,
}

impl ArmFrames {
    /// The arm frames `model` was described with ([`Model::with_arm_frames`]: the scenario's
    /// `[robot]` names, or the shipped LWR4+'s); fails with `UnknownFrame` if it has none.
    pub fn of(model: &Model<7>) -> Result<Self, trocar_model::ModelError> {
        let arm = model.arm_frames()?;
        Ok(Self {
            tip: arm.tip,
            wrist: arm.swivel.wrist,
            elbow: arm.swivel.elbow,
            shoulder: arm.swivel.shoulder,
            flange: arm.flange,
            swivel: arm.swivel,
        })
    }
}

/// Everything about the arm at one state.
#[derive(Clone, Copy, Debug)]
pub struct ArmState {
    /// Tip position X (000: r₁), base frame (m).
    pub tip: Vector3<f64>,
    /// Tip orientation R: the tip frame's axes as columns in the base frame.
    pub tip_rotation: Matrix3<f64>,
    /// (linear; angular) velocity of the tip.
    pub tip_twist: Vector6<f64>,
    /// Tip Jacobian J (6×7, rows linear then angular, base frame): `tip_twist = J q̇`.
    pub j_tip: SMatrix<f64, 6, 7>,
    /// Wrist centre r₂ (000) / N₁ (001), base frame (m).
    pub wrist: Vector3<f64>,
    /// Wrist velocity ṙ₂ = J_W q̇, base frame (m/s).
    pub wrist_velocity: Vector3<f64>,
    /// Position Jacobian J_W of the wrist centre (3×7, base frame).
    pub j_wrist: SMatrix<f64, 3, 7>,
    /// Elbow position E, base frame (m).
    pub elbow: Vector3<f64>,
    /// Position Jacobian J_E of the elbow (3×7, base frame): the swivel force enters as J_Eᵀ F_ψ.
    pub j_elbow: SMatrix<f64, 3, 7>,
    /// Shoulder position S, base frame (m).
    pub shoulder: Vector3<f64>,
    /// Flange position, base frame (m).
    pub flange: Vector3<f64>,
    /// Unit tool axis, wrist → tip.
    pub tool_axis: Vector3<f64>,
    /// Swivel angle ψ, its gradient ∂ψ/∂q and conditioning (002 Fig. 2).
    pub swivel: Swivel<7>,
    /// ψ̇ = (∂ψ/∂q) · q̇ (rad/s).
    pub swivel_rate: f64,
    /// Joint-space mass matrix M(q) of the controller's model (CRBA).
    pub mass: SMatrix<f64, 7, 7>,
    /// M⁻¹ (Cholesky; identity if M were not positive definite, which the loader prevents).
    pub mass_inverse: SMatrix<f64, 7, 7>,
    /// Ĉ(q, q̇) q̇ of the controller's model (000 eq. 27's feed-forward).
    pub coriolis: Joints,
    /// ĝ(q) of the controller's model (the KRC adds its own on hardware).
    pub gravity: Joints,
    /// Each joint's signed depth in its soft-limit zone (rad; `soft_limits::depth`).
    pub limit_depth: Joints,
}

impl ArmState {
    /// Linear tip velocity Ẋ, base frame (m/s): the first three rows of `tip_twist`.
    pub fn tip_velocity(&self) -> Vector3<f64> {
        self.tip_twist.fixed_rows::<3>(0).into_owned()
    }

    /// Tip angular velocity ω, base frame (rad/s): the rotation rows of [`ArmState::tip_twist`].
    pub fn tip_angular_velocity(&self) -> Vector3<f64> {
        self.tip_twist.fixed_rows::<3>(3).into_owned()
    }

    /// Position rows of the tip Jacobian.
    pub fn j_tip_position(&self) -> SMatrix<f64, 3, 7> {
        self.j_tip.fixed_rows::<3>(0).into_owned()
    }
}

/// The controllers' model of the arm with its scratch data and named frames: what turns a
/// measured (q, q̇) into the cycle's [`ArmState`]. Set up once (may allocate); `compute` does not.
#[derive(Clone, Debug)]
pub struct ArmModel {
    /// The model (the controller's own: it may differ from the plant's).
    pub model: Model<7>,
    data: Data<7>,
    /// Its arm frames.
    pub frames: ArmFrames,
}

impl ArmModel {
    /// Fails with `UnknownFrame` if `model` has no arm frames ([`Model::with_arm_frames`]).
    pub fn new(model: Model<7>) -> Result<Self, trocar_model::ModelError> {
        Ok(Self {
            frames: ArmFrames::of(&model)?,
            model,
            data: Data::new(),
        })
    }

    /// The cycle's [`ArmState`] at (q, q̇): one kinematics pass (FK, inertias) for every frame,
    /// Jacobian and dynamics term.
    pub fn compute(&mut self, q: &Joints, qd: &Joints) -> ArmState {
        let (model, data, frames) = (&self.model, &mut self.data, &self.frames);
        let dynamics = model.all_terms(data, q, qd);
        let tip_x = model.frame_placement(data, frames.tip);
        let j_tip = model.frame_jacobian(data, frames.tip);
        let wrist = model.frame_position(data, frames.wrist);
        let j_wrist: SMatrix<f64, 3, 7> = model.frame_jacobian(data, frames.wrist).fixed_rows::<3>(0).into_owned();
        let elbow = model.frame_position(data, frames.elbow);
        let j_elbow: SMatrix<f64, 3, 7> = model.frame_jacobian(data, frames.elbow).fixed_rows::<3>(0).into_owned();
        let shoulder = model.frame_position(data, frames.shoulder);
        let swivel = model.swivel(data, &frames.swivel);
        let mass_inverse = Cholesky::new(dynamics.mass)
            .map(|c| c.inverse())
            .unwrap_or_else(SMatrix::identity);
        ArmState {
            tip: tip_x.trans,
            tip_rotation: tip_x.rot,
            tip_twist: j_tip * qd,
            j_tip,
            wrist,
            wrist_velocity: j_wrist * qd,
            j_wrist,
            elbow,
            j_elbow,
            shoulder,
            flange: model.frame_position(data, frames.flange),
            tool_axis: (tip_x.trans - wrist).normalize(),
            swivel,
            swivel_rate: swivel.gradient.dot(qd),
            mass: dynamics.mass,
            mass_inverse,
            coriolis: dynamics.coriolis,
            gravity: dynamics.gravity,
            limit_depth: super::soft_limits::depth(q, &model.limits),
        }
    }
}

/// A first-order low-passed finite difference, for rates of geometric errors (wrist target,
/// RCM error vector) that have no analytic Jacobian; `cutoff_hz` ≈ 50 keeps encoder
/// quantisation out of the damping terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Differentiator {
    /// Cut-off frequency f_c of the first-order low-pass (Hz).
    pub cutoff_hz: f64,
    last: Option<Vector3<f64>>,
    rate: Vector3<f64>,
}

impl Differentiator {
    /// A differentiator with cut-off `cutoff_hz` and no previous sample.
    pub fn new(cutoff_hz: f64) -> Self {
        Self {
            cutoff_hz,
            last: None,
            rate: Vector3::zeros(),
        }
    }

    /// Forget the previous sample and the rate: the next [`Differentiator::update`] returns 0.
    pub fn reset(&mut self) {
        self.last = None;
        self.rate = Vector3::zeros();
    }

    /// Feed the sample `x` taken `dt` (s) after the previous one and return the filtered rate
    /// ẋ ← ẋ + α ((x − x_prev)/dt − ẋ), α = 1 − e^{−2π f_c dt} (zero on the first sample).
    pub fn update(&mut self, x: &Vector3<f64>, dt: f64) -> Vector3<f64> {
        if let Some(last) = self.last {
            let raw = (x - last) / dt;
            let alpha = 1.0 - (-2.0 * std::f64::consts::PI * self.cutoff_hz * dt).exp();
            self.rate += (raw - self.rate) * alpha;
        }
        self.last = Some(*x);
        self.rate
    }
}
