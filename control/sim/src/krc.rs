//! KRC emulation: what the KUKA controller adds to and reports about the plant.
//!
//! - Torque path (FRI joint impedance, stiffness 0, `fri-lwr4.md` §1.9): `τ_motor = τ_cmd +
//!   ĝ_KRC(q_msr) [+ Ĉ_KRC(q_msr, q̇_msr) q̇_msr]`, from the KRC's *own* model (the nominal model,
//!   not the plant), computed once per control cycle and held for its sub-steps.
//! - Measurements: encoder quantisation of q, backward-difference velocity, the joint-torque
//!   sensor (link side, averaged over the period) with seeded Gaussian noise, and the static
//!   external-torque estimate `τ̂_ext = ĝ [+ Ĉ q̇] − τ_msr`.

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
}

impl Default for KrcConfig {
    fn default() -> Self {
        Self {
            gravity: true,
            coriolis: false,
            encoder_resolution_rad: 1e-5,
            torque_noise_nm: 0.05,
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
}

impl Krc {
    pub fn new(model: Model<7>, config: KrcConfig, control_dt: f64, seed: u64) -> Self {
        Self {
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

    /// `τ_motor = τ_cmd + compensation`, held for the cycle.
    pub fn motor_torque(&mut self, tau_cmd: &Joints) -> Joints {
        self.tau_cmd_last = *tau_cmd;
        tau_cmd + self.compensation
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
    }
}
