//! The plant: the *true* LWR4+ + tool dynamics — elastic joints driven through the KRC's
//! joint-torque loop (default, [`DriveModel::Elastic`]) or the rigid arm of Simulator I
//! ([`DriveModel::Rigid`]) — with drive friction, torque saturation and joint end stops,
//! integrated by a linearly implicit semi-implicit Euler step.
//!
//! **Elastic** (Spong's reduced model as in Albu-Schäffer, Ott, Hirzinger, IJRR 2007, eqs. 1–3;
//! motor angle θ in link units, i.e. after the gear; docs/lwr4plus-model.md §8):
//! ```text
//! link:   (M(q) + I_a) q̈ + C q̇ + g(q) = τ_J + τ_stop + τ_env,     τ_J = K (θ − q) + D (θ̇ − q̇)
//! motor:  B θ̈ + τ_J + τ_f(θ̇) = τ_m
//! KRC torque loop (IJRR 2007 eq. 11 without its τ̇_J term): τ_m = (1 + K_T) u − K_T τ_J
//!   ⇔     B/(1+K_T) θ̈ + τ_J + τ_f(θ̇)/(1+K_T) = u
//! ```
//! `u` is the desired joint torque (FRI `addJntTrq` + the KRC's own gravity compensation), `τ_J`
//! what the joint-torque sensor measures. The torque loop scales the reflected rotor inertia `B`
//! and the drive friction by `1/(1 + K_T)`, which is why the torque-controlled LWR feels light
//! and hides most of Jubien's drive-chain friction.
//!
//! **Rigid** (Simulator I): `(M(q) + I_a) q̈ + C q̇ + g = sat(τ_motor) + τ_f(q̇) + τ_stop + τ_env`.
//!
//! Friction `τ_f = −s (F_v v + F_c tanh(v / v_s))` (URDF Jubien values scaled by `s`; `v` = θ̇
//! elastic, q̇ rigid), end stops `τ_stop = −K_s (q − q_lim) − D_s q̇` beyond a position limit,
//! environment `τ_env = Σ Jₖᵀ Fₖ` (abdominal wall, tissue, hand), supplied per sub-step as a
//! [`JointLoad`].
//!
//! **Integrator** (docs/simulator.md §Integrator): every dissipative term is linearised in q̇ and
//! taken at the end of the step, stiffness terms at the start (symplectic / semi-implicit Euler):
//! `(M + I_a + h·D) Δq̇ = h·f(q_n, q̇_n)`, `q̇_{n+1} = q̇_n + Δq̇`, `q_{n+1} = q_n + h q̇_{n+1}`, with
//! `D = diag(s F_v + s F_c/v_s sech²(q̇/v_s) + D_s[stop]) + Σ D_env` (7×7, symmetric ⪰ 0).
//! Damping then never limits the step; a spring of angular frequency ω needs `ω h < 2`.
//! The joint spring and damper are implicit too: per joint the motor velocity at the end of the
//! step is affine in the link velocity, `θ̇⁺ = a + b q̇⁺`, so eliminating it adds only a diagonal
//! `h G (1 − b)` (G = hK + D) to the 7×7 link system — one Cholesky per step as before, and the
//! stiff joint mode of the light wrist (ω ≈ 3400 rad/s on A6) does not limit the rate.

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

/// How the motors drive the links.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DriveModel {
    /// Elastic joints, rotor inertia and the KRC's joint-torque loop (the LWR4+ in torque mode).
    Elastic,
    /// One rigid body per joint, the torque acting directly on the link (Simulator I).
    Rigid,
}

/// The drive of each joint (scenario `[drive]`; values and sources in docs/lwr4plus-model.md §8).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveConfig {
    pub model: DriveModel,
    /// Joint stiffness K (Nm/rad).
    pub stiffness: Joints,
    /// Joint damping D (N·m·s/rad).
    pub damping: Joints,
    /// Rotor inertia reflected through the gear, B = n² I_rotor (kg·m²).
    pub rotor_inertia: Joints,
    /// Torque-loop gain K_T of the KRC (dimensionless, ≥ 0): B and the drive friction appear
    /// divided by 1 + K_T.
    pub torque_gain: f64,
}

/// Per-joint ranges and defaults of the drive parameters (docs/lwr4plus-model.md §8). The
/// default of a parameter known only as a range is the middle of its range.
pub mod drive_ranges {
    /// Joint stiffness range (Nm/rad) per joint (A1 … A6): 176 Nm, 100 Nm and 38 Nm drives.
    pub const STIFFNESS_LOW: [f64; 7] = [5000.0, 5000.0, 3000.0, 3000.0, 3000.0, 1000.0, 1000.0];
    pub const STIFFNESS_HIGH: [f64; 7] = [15000.0, 15000.0, 10000.0, 10000.0, 10000.0, 4000.0, 4000.0];
    /// Jubien et al. 2014's IA3 … IA7; A1 and A2 are grouped into ZZ1R / ZZ2R there, so they get
    /// IA3's value (same drive family; an assumption).
    pub const ROTOR_INERTIA: [f64; 7] = [2.01, 2.01, 2.01, 1.92, 0.776, 0.391, 0.399];
    /// Torque-loop gain K_T range.
    pub const TORQUE_GAIN_LOW: f64 = 4.0;
    pub const TORQUE_GAIN_HIGH: f64 = 10.0;
    /// Damping ratio of the joint mode (motor against the link) that sets D.
    pub const DAMPING_RATIO: f64 = 0.1;

    pub fn stiffness_mid() -> [f64; 7] {
        std::array::from_fn(|i| 0.5 * (STIFFNESS_LOW[i] + STIFFNESS_HIGH[i]))
    }

    pub fn torque_gain_mid() -> f64 {
        0.5 * (TORQUE_GAIN_LOW + TORQUE_GAIN_HIGH)
    }
}

impl DriveConfig {
    /// The LWR4+ drive with the middle of every range; joint damping `D = 2 ζ √(K B')` with
    /// ζ = [`drive_ranges::DAMPING_RATIO`] and B' = B/(1+K_T) (the apparent rotor inertia).
    pub fn lwr4plus() -> Self {
        Self::with(
            Joints::from(drive_ranges::stiffness_mid()),
            Joints::from(drive_ranges::ROTOR_INERTIA),
            drive_ranges::torque_gain_mid(),
            drive_ranges::DAMPING_RATIO,
        )
    }

    pub fn with(stiffness: Joints, rotor_inertia: Joints, torque_gain: f64, damping_ratio: f64) -> Self {
        let apparent = rotor_inertia / (1.0 + torque_gain);
        Self {
            model: DriveModel::Elastic,
            stiffness,
            damping: Joints::from_fn(|i, _| 2.0 * damping_ratio * (stiffness[i] * apparent[i]).sqrt()),
            rotor_inertia,
            torque_gain,
        }
    }

    pub fn rigid() -> Self {
        Self {
            model: DriveModel::Rigid,
            ..Self::lwr4plus()
        }
    }

    /// The rotor inertia the link sees through the torque loop, B/(1 + K_T) (kg·m²).
    pub fn apparent_rotor_inertia(&self) -> Joints {
        self.rotor_inertia / (1.0 + self.torque_gain)
    }
}

/// Plant parameters (scenario `[robot]` and `[drive]`).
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
    pub drive: DriveConfig,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            physics_hz: 5000.0,
            friction_scale: 1.0,
            coulomb_velocity: 0.01,
            armature: Joints::zeros(),
            end_stop_stiffness: 2000.0,
            end_stop_damping: 5.0,
            saturate_torque: true,
            drive: DriveConfig::lwr4plus(),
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
    /// Motor angle and velocity in link units (elastic drive; equal to q, q̇ when rigid).
    pub theta: Joints,
    pub theta_d: Joints,
    pub time: f64,
    /// Link-side joint torque of the last sub-step, what the joint-torque sensor sees (Nm):
    /// `τ_J = K (θ − q) + D (θ̇ − q̇)` elastic, `sat(τ_motor) + τ_f` rigid.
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
    /// The straight tool shaft starts at the model's flange (its arm frames,
    /// [`Model::with_arm_frames`]: the scenario's `[robot] flange`); `UnknownFrame` without them.
    pub fn new(model: Model<7>, config: PlantConfig, q0: Joints) -> Result<Self, trocar_model::ModelError> {
        let flange = model.arm_frames()?.flange;
        let tip = model.tip_frame();
        let tool_body = model.frame_body(tip).unwrap_or(6);
        let s = config.friction_scale;
        let mut plant = Self {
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
            theta: q0,
            theta_d: Joints::zeros(),
            time: 0.0,
            tau_joint: Joints::zeros(),
            flags: PlantFlags::default(),
            flange,
            tip,
            tool_body,
        };
        plant.settle_drives();
        Ok(plant)
    }

    /// Put the motors where the arm is at rest under gravity: θ = q + K⁻¹ g(q), θ̇ = q̇ = 0, so a
    /// run starts without a joint transient (the brakes released under the KRC's gravity
    /// compensation).
    pub fn settle_drives(&mut self) {
        let g = self.model.gravity_torque(&mut self.data, &self.q);
        self.qd = Joints::zeros();
        self.theta_d = Joints::zeros();
        self.theta = match self.config.drive.model {
            DriveModel::Elastic => self.q + g.component_div(&self.config.drive.stiffness),
            DriveModel::Rigid => self.q,
        };
        self.tau_joint = g;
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

    /// Mechanical energy without gravity (J): ½ q̇ᵀ (M + I_a) q̇, plus for the elastic drive the
    /// apparent motor energy ½ θ̇ᵀ B' θ̇ and the joint springs ½ (θ − q)ᵀ K (θ − q).
    pub fn kinetic_energy(&mut self) -> f64 {
        let m = self.model.crba(&mut self.data, &self.q) + SMatrix::from_diagonal(&self.config.armature);
        let link = 0.5 * self.qd.dot(&(m * self.qd));
        match self.config.drive.model {
            DriveModel::Rigid => link,
            DriveModel::Elastic => {
                let d = &self.config.drive;
                let x = self.theta - self.q;
                link + 0.5
                    * self
                        .theta_d
                        .dot(&d.apparent_rotor_inertia().component_mul(&self.theta_d))
                    + 0.5 * x.dot(&d.stiffness.component_mul(&x))
            }
        }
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
        let mut force = env.tau - bias;
        let vs = self.config.coulomb_velocity;
        let k = self.config.end_stop_stiffness;
        for i in 0..7 {
            let v = self.qd[i];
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
        match self.config.drive.model {
            DriveModel::Rigid => {
                let mut a = a;
                for i in 0..7 {
                    let v = self.qd[i];
                    let th = (v / vs).tanh();
                    let friction = -self.viscous[i] * v - self.coulomb[i] * th;
                    self.tau_joint[i] = tau[i] + friction;
                    force[i] += tau[i] + friction;
                    a[(i, i)] += h * (self.viscous[i] + self.coulomb[i] / vs * (1.0 - th * th));
                }
                match Cholesky::new(a) {
                    Some(c) => self.qd += c.solve(&(force * h)),
                    None => self.flags.singular = true,
                }
                self.q += self.qd * h;
                self.theta = self.q;
                self.theta_d = self.qd;
            }
            DriveModel::Elastic => self.elastic_step(a, force, &tau),
        }
        self.time += h;
    }

    /// One elastic step: `a` = M + I_a + h·D_link, `force` = the link's forces without τ_J,
    /// `u` = the (saturated) desired joint torque. See the module doc for the elimination.
    fn elastic_step(&mut self, mut a: SMatrix<f64, 7, 7>, force: Joints, u: &Joints) {
        let h = self.dt();
        let d = &self.config.drive;
        let loop_scale = 1.0 / (1.0 + d.torque_gain);
        let vs = self.config.coulomb_velocity;
        let mut alpha = Joints::zeros();
        let mut beta = Joints::zeros();
        let mut g = Joints::zeros();
        let mut spring = Joints::zeros();
        for i in 0..7 {
            let w = self.theta_d[i];
            let th = (w / vs).tanh();
            let friction = -(self.viscous[i] * w + self.coulomb[i] * th) * loop_scale;
            let friction_damping = (self.viscous[i] + self.coulomb[i] / vs * (1.0 - th * th)) * loop_scale;
            let b = d.rotor_inertia[i] * loop_scale + h * friction_damping;
            g[i] = h * d.stiffness[i] + d.damping[i];
            spring[i] = d.stiffness[i] * (self.theta[i] - self.q[i]);
            let den = b + h * g[i];
            alpha[i] = (b * w + h * (u[i] + friction - spring[i])) / den;
            beta[i] = h * g[i] / den;
            a[(i, i)] += h * g[i] * (1.0 - beta[i]);
        }
        let rhs = (force + spring) * h
            + (h * g).component_mul(&(alpha - (Joints::repeat(1.0) - beta).component_mul(&self.qd)));
        match Cholesky::new(a) {
            Some(c) => self.qd += c.solve(&rhs),
            None => self.flags.singular = true,
        }
        self.theta_d = alpha + beta.component_mul(&self.qd);
        self.tau_joint = spring + g.component_mul(&(self.theta_d - self.qd));
        self.q += self.qd * h;
        self.theta += self.theta_d * h;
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
