//! The plant: the *true* LWR4+ + tool rigid-body dynamics, joint friction, torque saturation and
//! joint end stops, integrated by a velocity-implicit (linearly implicit) semi-implicit Euler step.
//!
//! Equation of motion (base frame, 7 joints):
//! `(M(q) + I_a) q̈ + C(q, q̇) q̇ + g(q) = sat(τ_motor) + τ_f(q̇) + τ_stop(q, q̇) + τ_env(q, q̇)`
//! with armature `I_a` (diagonal rotor inertia, default 0), friction
//! `τ_f = −s (F_v q̇ + F_c tanh(q̇ / v_s))` (URDF Jubien values scaled by `s`), end stops
//! `τ_stop = −K_s (q − q_lim) − D_s q̇` while beyond a position limit, and the environment
//! `τ_env = Σ Jₖᵀ Fₖ` (abdominal wall, tissue, hand), supplied per sub-step as a [`JointLoad`].
//!
//! **Integrator** (docs/simulator.md §Integrator): every dissipative term is linearised in q̇ and
//! taken at the end of the step, stiffness terms at the start (symplectic / semi-implicit Euler):
//! `(M + I_a + h·D) Δq̇ = h·f(q_n, q̇_n)`, `q̇_{n+1} = q̇_n + Δq̇`, `q_{n+1} = q_n + h q̇_{n+1}`, with
//! `D = diag(s F_v + s F_c/v_s sech²(q̇/v_s) + D_s[stop]) + Σ D_env` (7×7, symmetric ⪰ 0).
//! Damping then never limits the step; a spring of angular frequency ω needs `ω h < 2`.

use nalgebra::{Cholesky, SMatrix, Vector3};
use trocar_controllers::interface::Joints;
use trocar_model::{Data, FrameId, Model};

/// Environment load on the joints for one sub-step: generalised force `Σ Jᵀ F` (Nm) and its
/// damping `−∂τ/∂q̇` (N·m·s/rad, symmetric ⪰ 0), taken implicitly by the integrator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLoad {
    pub tau: Joints,
    pub damping: SMatrix<f64, 7, 7>,
}

impl JointLoad {
    pub fn zero() -> Self {
        Self {
            tau: Joints::zeros(),
            damping: SMatrix::zeros(),
        }
    }

    /// Add a base-frame force `force` at a point with position Jacobian `jac` (3×7), and its
    /// damping `jacᵀ · damping · jac` (`damping` 3×3, ⪰ 0).
    pub fn add_point_force(
        &mut self,
        jac: &SMatrix<f64, 3, 7>,
        force: &Vector3<f64>,
        damping: Option<&nalgebra::Matrix3<f64>>,
    ) {
        self.tau += jac.transpose() * force;
        if let Some(d) = damping {
            self.damping += jac.transpose() * d * jac;
        }
    }
}

/// Plant parameters (scenario `[robot]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantConfig {
    /// Physics rate (Hz).
    pub physics_hz: f64,
    /// Scale `s` on the URDF (Jubien drive-chain) viscous and Coulomb friction (0…1).
    pub friction_scale: f64,
    /// Velocity `v_s` of the smooth Coulomb law `tanh(q̇ / v_s)` (rad/s).
    pub coulomb_velocity: f64,
    /// Rotor inertia added to the diagonal of M (kg·m²).
    pub armature: Joints,
    /// End-stop spring and damper beyond the URDF position limits (Nm/rad, N·m·s/rad).
    pub end_stop_stiffness: f64,
    pub end_stop_damping: f64,
    /// Clamp the motor torque to the URDF effort limits.
    pub saturate_torque: bool,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            physics_hz: 5000.0,
            friction_scale: 0.1,
            coulomb_velocity: 0.01,
            armature: Joints::zeros(),
            end_stop_stiffness: 2000.0,
            end_stop_damping: 5.0,
            saturate_torque: true,
        }
    }
}

/// What happened during the last sub-step(s) (reset by [`Plant::clear_flags`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlantFlags {
    pub torque_saturated: bool,
    pub end_stop: bool,
    pub singular: bool,
}

/// The true robot: model, state and workspace.
#[derive(Clone, Debug)]
pub struct Plant {
    pub model: Model<7>,
    pub data: Data<7>,
    pub config: PlantConfig,
    pub q: Joints,
    pub qd: Joints,
    pub time: f64,
    /// Link-side joint torque `sat(τ_motor) + τ_f` of the last sub-step (what the joint-torque
    /// sensor sees; Nm).
    pub tau_joint: Joints,
    pub flags: PlantFlags,
    viscous: Joints,
    coulomb: Joints,
    lower: Joints,
    upper: Joints,
    effort: Joints,
    /// Frame of the flange (shaft start) and the tool tip (shaft end), and the tool's body.
    pub flange: FrameId,
    pub tip: FrameId,
    pub tool_body: usize,
}

impl Plant {
    /// `flange` names the frame where the straight tool shaft starts (`lwr_flange`).
    pub fn new(
        model: Model<7>,
        flange: &str,
        config: PlantConfig,
        q0: Joints,
    ) -> Result<Self, trocar_model::ModelError> {
        let flange = model.frame_id(flange)?;
        let tip = model.tip_frame();
        let tool_body = model.frame_body(tip).unwrap_or(6);
        let s = config.friction_scale;
        Ok(Self {
            viscous: model.damping * s,
            coulomb: model.friction * s,
            lower: Joints::from_fn(|i, _| model.limits[i].lower),
            upper: Joints::from_fn(|i, _| model.limits[i].upper),
            effort: Joints::from_fn(|i, _| model.limits[i].effort),
            model,
            data: Data::new(),
            config,
            q: q0,
            qd: Joints::zeros(),
            time: 0.0,
            tau_joint: Joints::zeros(),
            flags: PlantFlags::default(),
            flange,
            tip,
            tool_body,
        })
    }

    pub fn dt(&self) -> f64 {
        1.0 / self.config.physics_hz
    }

    pub fn effort_limits(&self) -> Joints {
        self.effort
    }

    pub fn clear_flags(&mut self) {
        self.flags = PlantFlags::default();
    }

    /// Kinetic energy ½ q̇ᵀ (M + I_a) q̇ (J) at the current state.
    pub fn kinetic_energy(&mut self) -> f64 {
        let m = self.model.crba(&mut self.data, &self.q) + SMatrix::from_diagonal(&self.config.armature);
        0.5 * self.qd.dot(&(m * self.qd))
    }

    /// One physics step of `dt()` with motor torque `tau_motor` (held constant). `loads` is called
    /// once with valid kinematics of the current state (placements and Jacobians in `data`) and
    /// returns the environment's joint load.
    pub fn substep<F>(&mut self, tau_motor: &Joints, loads: F)
    where
        F: FnOnce(&Model<7>, &Data<7>, &Joints, &Joints) -> JointLoad,
    {
        let h = self.dt();
        let (mass, bias) = self.model.mass_and_nle(&mut self.data, &self.q, &self.qd);
        let env = loads(&self.model, &self.data, &self.q, &self.qd);

        let mut tau = *tau_motor;
        if self.config.saturate_torque {
            for i in 0..7 {
                let lim = self.effort[i];
                if tau[i].abs() > lim {
                    tau[i] = tau[i].clamp(-lim, lim);
                    self.flags.torque_saturated = true;
                }
            }
        }
        let mut damping = env.damping;
        let mut force = tau + env.tau - bias;
        let vs = self.config.coulomb_velocity;
        for i in 0..7 {
            let v = self.qd[i];
            let th = (v / vs).tanh();
            let friction = -self.viscous[i] * v - self.coulomb[i] * th;
            self.tau_joint[i] = tau[i] + friction;
            force[i] += friction;
            damping[(i, i)] += self.viscous[i] + self.coulomb[i] / vs * (1.0 - th * th);
            let k = self.config.end_stop_stiffness;
            let beyond = if self.q[i] > self.upper[i] {
                self.q[i] - self.upper[i]
            } else if self.q[i] < self.lower[i] {
                self.q[i] - self.lower[i]
            } else {
                0.0
            };
            if beyond != 0.0 {
                force[i] += -k * beyond - self.config.end_stop_damping * v;
                damping[(i, i)] += self.config.end_stop_damping;
                self.flags.end_stop = true;
            }
        }
        let a = mass + SMatrix::from_diagonal(&self.config.armature) + damping * h;
        match Cholesky::new(a) {
            Some(c) => {
                let dv = c.solve(&(force * h));
                self.qd += dv;
            }
            None => self.flags.singular = true,
        }
        self.q += self.qd * h;
        self.time += h;
    }

    /// Base-frame positions of the flange (shaft start) and the tool tip after the last
    /// kinematics pass.
    pub fn shaft_ends(&self) -> (Vector3<f64>, Vector3<f64>) {
        (
            self.model.frame_position(&self.data, self.flange),
            self.model.frame_position(&self.data, self.tip),
        )
    }

    /// Run forward kinematics at the current state (for observers; the dynamics do it themselves).
    pub fn update_kinematics(&mut self) {
        self.model.forward_kinematics(&mut self.data, &self.q);
    }
}
