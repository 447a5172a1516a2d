//! KRC emulation: what the KUKA controller adds to and reports about the plant.
//!
//! - Torque path (FRI joint impedance, stiffness 0, `fri-lwr4.md` §1.9): `τ_motor = τ_cmd +
//!   ĝ_KRC(q_msr) [+ Ĉ_KRC(q_msr, q̇_msr) q̇_msr]`, from the KRC's *own* model (the nominal model,
//!   not the plant), computed once per control cycle and held for its sub-steps.
//! - The FRI command path (fri-lwr4.md §1.6–1.8): the answer to measurement k arrives within
//!   cycle k and the KRC applies it from the next interpolation tick, so `addJntTrq` computed
//!   from sample k acts during cycle k + `command_delay_cycles` (default 1; the KRC's own
//!   compensation is internal and not delayed). [`CommandPath`] is that fixed-size delay line.
//! - Supervision (one place, [`Krc::supervise`]): the KRL limit `$stiffness.axismaxdeltatrq` on
//!   the change of `addJntTrq` between cycles and the joint-speed supervision; exceeding either
//!   would force the real KRC to monitor mode — the simulator counts it (events
//!   `krc_torque_step`, `joint_velocity_limit`) and goes on.
//! - Measurements: encoder quantisation of q, backward-difference velocity, the joint-torque
//!   sensor (link side, averaged over the period) with a seeded constant per-joint bias and
//!   seeded Gaussian noise, and the static external-torque estimate `τ̂_ext = ĝ [+ Ĉ q̇] − τ_msr`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trocar_controllers::interface::{Joints, RobotState};
use trocar_model::{Data, Model};

/// Scenario `[krc]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KrcConfig {
    /// Add the KRC's gravity compensation (true on the real robot in torque mode).
    pub gravity: bool,
    /// Also add the KRC's Coriolis/centrifugal compensation.
    pub coriolis: bool,
    /// Encoder resolution (rad); 0 = exact.
    pub encoder_resolution_rad: f64,
    /// Standard deviation of the joint-torque sensor noise (Nm).
    pub torque_noise_nm: f64,
    /// Standard deviation of the sensor's constant per-joint bias, drawn once per run (Nm).
    pub torque_bias_nm: f64,
    /// Control cycles from the sample a command was computed from to the cycle it acts in
    /// (1 = the hardware's next-cycle rule, 0 = Simulator I's same-cycle).
    pub command_delay_cycles: usize,
    /// `$stiffness.axismaxdeltatrq`: largest change of `addJntTrq` between two cycles (Nm).
    pub max_delta_torque_nm: Joints,
}

/// Longest command delay the delay line holds (cycles).
pub const MAX_COMMAND_DELAY: usize = 8;

/// CentroEPiaggio `ros_control.src`: `axismaxdeltatrq = {100, 100, 100, 100, 100, 30, 30}`.
pub const AXIS_MAX_DELTA_TRQ: [f64; 7] = [100.0, 100.0, 100.0, 100.0, 100.0, 30.0, 30.0];

/// KRL's default joint stiffness of JNT_IMP when `cmdFlags` does not command one (Nm/rad).
pub const DEFAULT_JOINT_STIFFNESS: f64 = 1000.0;
/// KRL's default normalised joint damping of JNT_IMP (`D = 2 d √(k M_ii)`).
pub const DEFAULT_JOINT_DAMPING: f64 = 0.7;

/// The KRC's joint-impedance law (JNT_IMP, normalised damping), per joint:
/// `k (q_cmd − q) − 2 d √(k M_ii) q̇`, with `mass_diag` the diagonal of M(q). The KRC adds it to
/// `addJntTrq` on top of its gravity compensation; the torque recipe commands k = 0.
pub fn joint_impedance(
    stiffness: &Joints,
    damping: &Joints,
    q_cmd: &Joints,
    q: &Joints,
    qd: &Joints,
    mass_diag: &Joints,
) -> Joints {
    Joints::from_fn(|i, _| {
        let k = stiffness[i];
        k * (q_cmd[i] - q[i]) - 2.0 * damping[i] * (k.max(0.0) * mass_diag[i]).sqrt() * qd[i]
    })
}

impl Default for KrcConfig {
    fn default() -> Self {
        Self {
            gravity: true,
            coriolis: false,
            encoder_resolution_rad: 1e-5,
            torque_noise_nm: 0.05,
            torque_bias_nm: 0.1,
            command_delay_cycles: 1,
            max_delta_torque_nm: Joints::from(AXIS_MAX_DELTA_TRQ),
        }
    }
}

/// Seeded standard-normal samples (Box–Muller; no allocation).
#[derive(Clone, Debug)]
pub struct NormalSource {
    rng: ChaCha8Rng,
    spare: Option<f64>,
}

impl NormalSource {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            spare: None,
        }
    }

    pub fn sample(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        // u1 in (0, 1] so the logarithm is finite.
        let u1: f64 = 1.0 - self.rng.random::<f64>();
        let u2: f64 = self.rng.random::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

/// The FRI command path: a fixed-size delay line of `addJntTrq` (no allocation).
#[derive(Clone, Copy, Debug)]
pub struct CommandPath {
    line: [Joints; MAX_COMMAND_DELAY + 1],
    delay: usize,
    head: usize,
}

impl CommandPath {
    pub fn new(delay: usize) -> Self {
        Self {
            line: [Joints::zeros(); MAX_COMMAND_DELAY + 1],
            delay: delay.min(MAX_COMMAND_DELAY),
            head: 0,
        }
    }

    /// Hand in the command computed from this cycle's sample; returns the one that acts during
    /// this cycle (computed `delay` cycles ago; zero before the first).
    pub fn push(&mut self, tau_cmd: &Joints) -> Joints {
        let n = self.line.len();
        self.line[self.head] = *tau_cmd;
        let out = self.line[(self.head + n - self.delay) % n];
        self.head = (self.head + 1) % n;
        out
    }

    pub fn reset(&mut self) {
        *self = Self::new(self.delay);
    }
}

/// What the KRC's supervision saw in one cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct KrcFlags {
    /// |Δ addJntTrq| above `max_delta_torque_nm` on some joint.
    pub torque_step: bool,
}

#[derive(Clone, Debug)]
pub struct Krc {
    pub config: KrcConfig,
    /// The KRC's own model (the controller-side nominal model).
    pub model: Model<7>,
    data: Data<7>,
    noise: NormalSource,
    control_dt: f64,
    q_prev: Option<Joints>,
    /// Compensation added to τ_cmd in the current cycle.
    compensation: Joints,
    /// Sum of link-side sensor torques over the current cycle's sub-steps, and their number.
    tau_sum: Joints,
    tau_samples: u32,
    tau_cmd_last: Joints,
    /// The sensor's constant bias (Nm), drawn at construction.
    pub torque_bias: Joints,
    pub command_path: CommandPath,
    supervised_last: Option<Joints>,
}

impl Krc {
    /// The torque of a joint-impedance hold at `q_cmd` with `stiffness` and KRL's default
    /// damping, at the measured `q`, `qd`, with the KRC's own mass matrix (allocation-free).
    pub fn hold_torque(&mut self, q_cmd: &Joints, stiffness: &Joints, q: &Joints, qd: &Joints) -> Joints {
        let mass = self.model.crba(&mut self.data, q);
        let damping = Joints::repeat(DEFAULT_JOINT_DAMPING);
        joint_impedance(stiffness, &damping, q_cmd, q, qd, &mass.diagonal())
    }

    pub fn new(model: Model<7>, config: KrcConfig, control_dt: f64, seed: u64) -> Self {
        // Its own stream, so the bias does not shift the per-cycle noise of earlier versions.
        let mut bias = NormalSource::new(seed ^ 0xb1a5_0f5e_7501_0002);
        let torque_bias = Joints::from_fn(|_, _| config.torque_bias_nm * bias.sample());
        Self {
            torque_bias,
            command_path: CommandPath::new(config.command_delay_cycles),
            supervised_last: None,
            config,
            model,
            data: Data::new(),
            noise: NormalSource::new(seed),
            control_dt,
            q_prev: None,
            compensation: Joints::zeros(),
            tau_sum: Joints::zeros(),
            tau_samples: 0,
            tau_cmd_last: Joints::zeros(),
        }
    }

    fn quantise(&self, q: &Joints) -> Joints {
        let r = self.config.encoder_resolution_rad;
        if r > 0.0 {
            q.map(|x| (x / r).round() * r)
        } else {
            *q
        }
    }

    /// The measurement at the start of a control cycle, from the plant's true `q` (the torque
    /// sensor reading is the average of [`Krc::record_joint_torque`] since the last call).
    pub fn measure(&mut self, time: f64, q_true: &Joints) -> RobotState {
        let q = self.quantise(q_true);
        let qd = match self.q_prev {
            Some(p) => (q - p) / self.control_dt,
            None => Joints::zeros(),
        };
        self.q_prev = Some(q);
        let gravity = self.model.gravity_torque(&mut self.data, &q);
        let coriolis = if self.config.coriolis {
            self.model.coriolis_torque(&mut self.data, &q, &qd)
        } else {
            Joints::zeros()
        };
        self.compensation = coriolis + if self.config.gravity { gravity } else { Joints::zeros() };
        let mut tau_measured = if self.tau_samples > 0 {
            self.tau_sum / f64::from(self.tau_samples)
        } else {
            // Before the first cycle the brakes hold the arm: the sensor reads the static load.
            gravity
        };
        self.tau_sum = Joints::zeros();
        self.tau_samples = 0;
        tau_measured += self.torque_bias;
        if self.config.torque_noise_nm > 0.0 {
            for i in 0..7 {
                tau_measured[i] += self.config.torque_noise_nm * self.noise.sample();
            }
        }
        let expected = gravity + coriolis;
        RobotState {
            time,
            q,
            qd,
            tau_measured,
            tau_ext_estimate: expected - tau_measured,
            gravity_krc: gravity,
            tau_cmd_last: self.tau_cmd_last,
        }
    }

    /// `τ_motor = τ_cmd(k − delay) + compensation(k)`, held for the cycle: `tau_cmd` is the
    /// command computed from this cycle's sample; it enters the command path.
    pub fn motor_torque(&mut self, tau_cmd: &Joints) -> Joints {
        self.tau_cmd_last = *tau_cmd;
        self.command_path.push(tau_cmd) + self.compensation
    }

    /// The KRC's supervision of one received command: the change of `addJntTrq` against
    /// `$stiffness.axismaxdeltatrq`. (Joint speed is checked on the measured state by the
    /// metrics' `joint_velocity_limit`, against the same URDF limits the KRC uses.)
    pub fn supervise(&mut self, tau_cmd: &Joints) -> KrcFlags {
        let step = self
            .supervised_last
            .is_some_and(|last| (0..7).any(|i| (tau_cmd[i] - last[i]).abs() > self.config.max_delta_torque_nm[i]));
        self.supervised_last = Some(*tau_cmd);
        KrcFlags { torque_step: step }
    }

    /// Feed the link-side joint torque of one sub-step to the torque sensor.
    pub fn record_joint_torque(&mut self, tau_joint: &Joints) {
        self.tau_sum += tau_joint;
        self.tau_samples += 1;
    }

    pub fn reset(&mut self) {
        self.q_prev = None;
        self.tau_sum = Joints::zeros();
        self.tau_samples = 0;
        self.tau_cmd_last = Joints::zeros();
        self.command_path.reset();
        self.supervised_last = None;
    }
}
