//! The simulated world of one run: plant + KRC + abdominal wall + breathing + tissue + nurse +
//! teleoperator, advanced one control cycle at a time. Allocation-free after construction.
//!
//! One cycle (period T_c, `substeps` physics steps of h = T_c / substeps):
//! 1. [`World::observe`]: the KRC measures the plant (quantised q, velocity, torque sensor,
//!    τ̂_ext), the teleoperator gives X_d, Ẋ_d, the vision gives the trocar; the *true* quantities
//!    (tip, trocar, F_e, d, ψ) are stored in [`Truth`] for the metrics only.
//! 2. The controller computes τ_cmd from what `observe` returned.
//! 3. [`World::advance`]: τ_motor = τ_cmd of `krc.command_delay_cycles` cycles ago + KRC
//!    compensation (zero-order hold; the FRI command path); per sub-step the
//!    breathing moves the trocar's rest position (or, `[wall] trocar_motion = "kinematic"`,
//!    the trocar itself), the wall, tissue and hand act on the arm, the
//!    plant and the trocar integrate.

use super::breathing::Breathing;
use super::krc::{Krc, NormalSource};
use super::nurse::{Nurse, NurseFrames};
use super::plant::{DriveModel, JointLoad, Plant};
use super::scenario::{Scenario, TrocarMotionMode};
use super::teleoperator::Teleoperator;
use super::tissue::Tissue;
use super::trocar_estimate::TrocarEstimator;
use super::wall::{rcm_error, Wall, WallConfig};
use nalgebra::{SVector, Vector3};
use trocar_controllers::interface::{ControlInputs, Joints, RobotState, SwivelBand};
use trocar_model::SwivelFrames;
use trocar_shared::FieldError;

/// True quantities at the observation instant (never shown to the controller).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Truth {
    pub time: f64,
    pub tip: Vector3<f64>,
    pub desired_tip: Vector3<f64>,
    pub trocar: Vector3<f64>,
    /// Tip error ‖E_X‖ = ‖X_d − X‖ (m).
    pub tip_error: f64,
    /// RCM error d (001 eq. 26) from the true trocar to the shaft line (m).
    pub rcm_error: f64,
    /// Wall force on the tool F_e (N), hand force (N), tissue force (N).
    pub wall_force: Vector3<f64>,
    pub hand_force: Vector3<f64>,
    pub tissue_force: Vector3<f64>,
    pub swivel: f64,
    pub q: Joints,
    pub qd: Joints,
    pub out_of_trocar: bool,
}

pub struct World {
    pub plant: Plant,
    pub krc: Krc,
    pub wall: Wall,
    pub breathing: Breathing,
    pub tissue: Option<Tissue>,
    pub nurse: Nurse,
    pub teleop: Teleoperator,
    pub swivel_band: SwivelBand,
    swivel_frames: SwivelFrames,
    trocar_rest0: Vector3<f64>,
    /// `kinematic`: the trocar is placed on the breathing path each sub-step (000 Sec. 3).
    kinematic_trocar: bool,
    /// What the controller is told of the trocar (frame rate, latency, noise).
    trocar_estimate: TrocarEstimator,
    control_dt: f64,
    substeps: u32,
    cycle: u64,
    time: f64,
    tau_motor: Joints,
    /// What the sensor bias takes off the torque loop's output (Nm).
    loop_bias: Joints,
    pub truth: Truth,
    /// Per-cycle flags of the last [`World::advance`].
    pub torque_saturated: bool,
    pub end_stop: bool,
    /// The KRC's supervision saw a command step above `axismaxdeltatrq` in the last cycle, and
    /// in how many cycles of the run so far (the real KRC would have dropped to monitor mode).
    pub krc_torque_step: bool,
    pub krc_torque_steps: u64,
}

impl World {
    pub fn new(s: &Scenario) -> Result<Self, FieldError> {
        let spec = &s.spec;
        let r = &spec.robot;
        let q0 = SVector::<f64, 7>::from(r.q0);
        let plant_config = s.plant_config;
        let bad_frame = |e: trocar_model::ModelError| FieldError::new("robot", e.to_string());
        let mut plant = Plant::new(s.plant_model.clone(), plant_config, q0).map_err(bad_frame)?;
        let control_dt = 1.0 / spec.rates.control_hz;
        let krc = Krc::new(s.nominal.clone(), s.krc_config, control_dt, spec.seed);
        // The torque loop regulates the *measured* joint torque: a sensor bias b makes it
        // deliver u − b·K_T/(1+K_T) (plant module doc).
        let d = &plant_config.drive;
        let loop_bias = match d.model {
            DriveModel::Elastic => krc.torque_bias * (d.torque_gain / (1.0 + d.torque_gain)),
            DriveModel::Rigid => Joints::zeros(),
        };
        let trocar = s.trocar_position();
        let w = &spec.wall;
        let wall = Wall::new(
            WallConfig {
                contact_stiffness: w.contact_stiffness_n_m,
                contact_damping: w.contact_damping_ns_m,
                trocar_mass: w.trocar_mass_kg,
                tissue_stiffness: w.tissue_stiffness_n_m,
                tissue_damping: w.tissue_damping_ns_m,
            },
            trocar,
        );
        plant.update_kinematics();
        let (_, tip0) = plant.shaft_ends();
        let tissue = spec.tissue.as_ref().map(|t| {
            let normal = Vector3::from(t.normal).normalize();
            let point = t
                .point
                .map(Vector3::from)
                .unwrap_or(tip0 - normal * t.depth_below_tip_m);
            Tissue::new(point, normal, t.stiffness_n_m, t.damping_ns_m)
        });
        let m = &plant.model;
        let swivel_frames = m.arm_frames().map_err(bad_frame)?.swivel;
        let elbow_body = m.frame_body(swivel_frames.elbow).unwrap_or(3);
        let nurse = Nurse::new(
            &s.pushes,
            NurseFrames {
                shoulder: swivel_frames.shoulder,
                elbow: swivel_frames.elbow,
                wrist: swivel_frames.wrist,
                elbow_body,
            },
        );
        let psi0 = m.swivel(&plant.data, &swivel_frames).angle;
        let around = SwivelBand::around(psi0);
        let swivel_band = SwivelBand {
            min: spec.swivel.band_min_rad.unwrap_or(around.min),
            max: spec.swivel.band_max_rad.unwrap_or(around.max),
        };
        let rf = &spec.reference;
        let rotation = trocar_model::spatial::rotation_from_rpy(rf.rotation_rpy);
        let teleop = Teleoperator::new(
            s.path,
            rf.scale,
            rotation,
            tip0 + Vector3::from(rf.anchor_offset_m),
            rf.k0,
            rf.hold_after_s.unwrap_or(f64::INFINITY),
            tip0,
        );
        Ok(Self {
            plant,
            krc,
            wall,
            breathing: s.breathing,
            tissue,
            nurse,
            teleop,
            swivel_band,
            swivel_frames,
            trocar_rest0: trocar,
            kinematic_trocar: w.trocar_motion == TrocarMotionMode::Kinematic,
            trocar_estimate: TrocarEstimator::new(
                spec.trocar.estimate_rate_hz,
                spec.trocar.estimate_delay_ms * 1e-3,
                spec.trocar.estimate_noise_m,
                control_dt,
                // A separate stream, so the trocar noise does not shift the torque-sensor noise.
                NormalSource::new(spec.seed ^ 0x7a0c_a12e_5eed_0001),
            )
            .predicting(spec.trocar.estimate_predict),
            control_dt,
            substeps: s.substeps,
            cycle: 0,
            time: 0.0,
            tau_motor: Joints::zeros(),
            loop_bias,
            truth: Truth::default(),
            torque_saturated: false,
            end_stop: false,
            krc_torque_step: false,
            krc_torque_steps: 0,
        })
    }

    pub fn time(&self) -> f64 {
        self.time
    }

    pub fn control_dt(&self) -> f64 {
        self.control_dt
    }

    /// Measurements and task inputs at the current instant (and the truth, for the metrics).
    pub fn observe(&mut self) -> (RobotState, ControlInputs) {
        let state = self.krc.measure(self.time, &self.plant.q);
        let trocar = self
            .trocar_estimate
            .observe(self.cycle, self.wall.position, self.wall.velocity);
        let inputs = ControlInputs {
            tip_desired: self.teleop.desired,
            tip_desired_velocity: self.teleop.desired_velocity,
            trocar,
            swivel_band: self.swivel_band,
            dt: self.control_dt,
        };
        self.update_truth();
        (state, inputs)
    }

    fn update_truth(&mut self) {
        let p = &mut self.plant;
        p.update_kinematics();
        let (flange, tip) = p.shaft_ends();
        let axis = (tip - flange).normalize();
        let swivel = p.model.swivel(&p.data, &self.swivel_frames).angle;
        self.truth = Truth {
            time: self.time,
            tip,
            desired_tip: self.teleop.desired,
            trocar: self.wall.position,
            tip_error: (self.teleop.desired - tip).norm(),
            rcm_error: rcm_error(&self.wall.position, &tip, &axis),
            wall_force: self.wall.contact.force,
            hand_force: self.nurse.force,
            tissue_force: self.tissue.map(|t| t.force).unwrap_or_default(),
            swivel,
            q: p.q,
            qd: p.qd,
            out_of_trocar: self.wall.contact.out_of_trocar,
        };
    }

    /// The desired joint torque applied in the last cycle (the delayed τ_cmd + KRC
    /// compensation, before saturation).
    pub fn tau_motor(&self) -> Joints {
        self.tau_motor
    }

    /// Hand `tau_cmd` (FRI addJntTrq, computed from the last [`World::observe`]) to the KRC and
    /// run one control cycle; the command acts from `krc.command_delay_cycles` cycles on.
    pub fn advance(&mut self, tau_cmd: &Joints) {
        self.krc_torque_step = self.krc.supervise(tau_cmd).torque_step;
        self.krc_torque_steps += u64::from(self.krc_torque_step);
        self.tau_motor = self.krc.motor_torque(tau_cmd);
        let u = self.tau_motor - self.loop_bias;
        self.plant.clear_flags();
        let h = self.plant.dt();
        for k in 0..self.substeps {
            let t = self.time + f64::from(k) * h;
            let (rest, rest_velocity) = self.breathing.rest(&self.trocar_rest0, t);
            self.wall.set_rest(rest, rest_velocity);
            if self.kinematic_trocar {
                // 000's moving RCM is prescribed: the shaft force does not move it.
                self.wall.position = rest;
                self.wall.velocity = rest_velocity;
            }
            let (wall, tissue, nurse) = (&mut self.wall, &mut self.tissue, &mut self.nurse);
            let (flange, tool_body) = (self.plant.flange, self.plant.tool_body);
            self.plant.substep(&u, |model, data, _q, qd| {
                let mut load = JointLoad::zero();
                wall.apply(model, data, qd, flange, tool_body, &mut load);
                if let Some(tissue) = tissue.as_mut() {
                    tissue.apply(model, data, qd, tool_body, &mut load);
                }
                nurse.apply(t, model, data, &mut load);
                load
            });
            if !self.kinematic_trocar {
                self.wall.integrate(h);
            }
            self.krc.record_joint_torque(&self.plant.tau_joint);
        }
        self.torque_saturated = self.plant.flags.torque_saturated;
        self.end_stop = self.plant.flags.end_stop;
        self.teleop.advance(self.time, self.control_dt);
        // From the cycle count, so long runs do not accumulate rounding.
        self.cycle += 1;
        self.time = self.cycle as f64 * self.control_dt;
    }
}
