//! The scenario runner: build the world and the controller, run the control loop, collect the
//! metrics, write `metrics.json`, `timeseries.csv` and the scenario snapshot.
//!
//! ```no_run
//! use trocar_sim::{run_scenario, write_run, RunOptions, Scenario};
//! let scenario = Scenario::from_file("scenarios/demo.toml".as_ref())?;
//! let run = run_scenario(&scenario, &RunOptions::default())?;
//! write_run(&run, &scenario, "runs/demo".as_ref())?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use super::metrics::{timeseries_csv, CycleFlags, EventLimits, Metrics, Recorder, Row};
use super::scenario::Scenario;
use super::world::World;
use nalgebra::SVector;
use std::path::Path;
use std::time::Instant;
use trocar_controllers::arm::ArmModel;
use trocar_controllers::interface::{Controller, JointPdGravity, Joints, SwivelBand};
use trocar_shared::FieldError;

/// Told how far a run has come (every 1000 cycles). The simulator draws nothing itself: the
/// lab's CLI shows a progress bar through this, the daemon never links one.
pub trait Progress: Send + Sync {
    /// A run of `cycles` control cycles named `name` starts.
    fn start(&self, name: &str, cycles: u64);
    /// `done` cycles have run.
    fn advance(&self, done: u64);
    /// The run ended (finished or diverged).
    fn finish(&self);
}

/// Overrides and presentation of one run.
#[derive(Clone, Default)]
pub struct RunOptions {
    pub duration_s: Option<f64>,
    pub seed: Option<u64>,
    /// Where to report progress (none: silent).
    pub progress: Option<std::sync::Arc<dyn Progress>>,
}

impl std::fmt::Debug for RunOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunOptions")
            .field("duration_s", &self.duration_s)
            .field("seed", &self.seed)
            .field("progress", &self.progress.is_some())
            .finish()
    }
}

/// The result of a run.
#[derive(Clone, Debug)]
pub struct RunOutput {
    pub metrics: Metrics,
    /// Rows at the log rate.
    pub rows: Vec<Row>,
    pub swivel_band: SwivelBand,
    pub simulated_s: f64,
    /// Wall-clock time of the control loop (s): not part of metrics.json (not deterministic).
    pub wall_time_s: f64,
}

impl RunOutput {
    /// Simulated seconds per wall-clock second.
    pub fn realtime_factor(&self) -> f64 {
        self.simulated_s / self.wall_time_s.max(1e-12)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{0}")]
    Scenario(#[from] FieldError),
    #[error("cannot write {path}: {source}")]
    Io { path: String, source: std::io::Error },
}

fn gains_vector(scenario: &Scenario, key: &str, default: [f64; 7]) -> Result<Joints, FieldError> {
    let field = format!("controller.gains.{key}");
    let Some(value) = scenario.spec.controller.gains.get(key) else {
        return Ok(SVector::from(default));
    };
    let bad = || FieldError::new(field.clone(), "must be an array of 7 non-negative numbers");
    let array = value.as_array().ok_or_else(bad)?;
    if array.len() != 7 {
        return Err(bad());
    }
    let mut out = Joints::zeros();
    for (i, v) in array.iter().enumerate() {
        let x = v
            .as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .ok_or_else(bad)?;
        if !x.is_finite() || x < 0.0 {
            return Err(bad());
        }
        out[i] = x;
    }
    Ok(out)
}

/// The controller named in `[controller]`: `joint-pd-gravity` (gains `kp`, `kd`: 7 numbers each;
/// `add_gravity`: bool) is built here; every other name is handed to
/// `trocar_controllers::registry::build` with the `[controller.gains]` table. Any other
/// [`Controller`] plugs in through [`run_with_controller`] without touching the simulator.
pub fn build_controller(scenario: &Scenario) -> Result<Box<dyn Controller>, FieldError> {
    let spec = &scenario.spec.controller;
    match spec.name.as_str() {
        "joint-pd-gravity" => {
            for key in spec.gains.keys() {
                if !["kp", "kd", "add_gravity"].contains(&key.as_str()) {
                    return Err(FieldError::new(
                        format!("controller.gains.{key}"),
                        "unknown gain for joint-pd-gravity (kp, kd, add_gravity)",
                    ));
                }
            }
            let kp = gains_vector(scenario, "kp", JointPdGravity::DEFAULT_KP)?;
            let kd = gains_vector(scenario, "kd", JointPdGravity::DEFAULT_KD)?;
            let add_gravity = match spec.gains.get("add_gravity") {
                None => false,
                Some(v) => v
                    .as_bool()
                    .ok_or_else(|| FieldError::new("controller.gains.add_gravity", "must be true or false"))?,
            };
            if add_gravity && scenario.spec.krc.gravity {
                return Err(FieldError::new(
                    "controller.gains.add_gravity",
                    "the KRC already adds gravity (krc.gravity = true): gravity would be compensated twice",
                ));
            }
            check_joint_damping(scenario, &kd)?;
            Ok(Box::new(JointPdGravity::new(kp, kd, add_gravity)))
        }
        // Every other name goes to the controller layer's registry (`trocar_controllers`).
        other => {
            let gains = (!spec.gains.is_empty()).then_some(&spec.gains);
            trocar_controllers::registry::build(other, gains, scenario.nominal.clone())
                .map(|c| -> Box<dyn Controller> { c })
                .map_err(|e| FieldError::new(e.field(), e.rule()).under("controller"))
        }
    }
}

/// A joint damping applied by zero-order hold at the control rate is stable only while
/// `k_d (M⁻¹)_ii T_c < 2`; refuse gains beyond half of that at q0.
fn check_joint_damping(scenario: &Scenario, kd: &Joints) -> Result<(), FieldError> {
    let mut data = trocar_model::Data::<7>::new();
    let q0 = SVector::<f64, 7>::from(scenario.spec.robot.q0);
    let m = scenario.plant_model.crba(&mut data, &q0)
        + nalgebra::SMatrix::<f64, 7, 7>::from_diagonal(&SVector::from(scenario.spec.robot.armature));
    let Some(m_inv) = m.try_inverse() else { return Ok(()) };
    let dt = 1.0 / scenario.spec.rates.control_hz;
    for i in 0..7 {
        let x = kd[i] * m_inv[(i, i)] * dt;
        if x > 1.0 {
            return Err(FieldError::new(format!("controller.gains.kd[{i}]"), format!(
                    "{} N·m·s/rad is unstable at {} Hz for this joint's inertia (k_d·(M⁻¹)_ii·T_c = {x:.2}, must be ≤ 1)",
                    kd[i], scenario.spec.rates.control_hz
                )));
        }
    }
    Ok(())
}

/// Run the scenario with the controller it names.
pub fn run_scenario(scenario: &Scenario, options: &RunOptions) -> Result<RunOutput, FieldError> {
    let mut controller = build_controller(scenario)?;
    run_with_controller(scenario, controller.as_mut(), options)
}

/// Run the scenario with any [`Controller`].
pub fn run_with_controller(
    scenario: &Scenario,
    controller: &mut dyn Controller,
    options: &RunOptions,
) -> Result<RunOutput, FieldError> {
    let mut scenario_seeded;
    let scenario = match options.seed {
        Some(seed) => {
            scenario_seeded = scenario.clone();
            scenario_seeded.spec.seed = seed;
            &scenario_seeded
        }
        None => scenario,
    };
    let spec = &scenario.spec;
    let duration = options.duration_s.unwrap_or(spec.duration_s);
    if !(duration.is_finite() && duration > 0.0) {
        return Err(FieldError::new("duration_s", format!("must be > 0 (got {duration})")));
    }
    let mut world = World::new(scenario)?;
    // The controller's own model of the arm (the scenario's nominal model, which may differ
    // from the plant's): one kinematics and dynamics pass per cycle, shared with the controller.
    let mut arm_model = ArmModel::new(scenario.nominal.clone())
        .map_err(|e| FieldError::new("robot", format!("the controller's model: {e}")))?;
    let cycles = (duration * spec.rates.control_hz).round() as u64;
    let log_every = u64::from(scenario.log_every);
    let limits = EventLimits {
        tip_error_m: spec.limits.tip_error_m,
        rcm_error_m: spec.limits.rcm_error_m,
        wall_force_n: spec.limits.wall_force_n,
        velocity: SVector::from_fn(|i, _| world.plant.model.limits[i].velocity),
    };
    let band = world.swivel_band;
    let mut recorder = Recorder::new(
        limits,
        band,
        world.control_dt(),
        cycles as usize,
        (cycles / log_every) as usize,
    );
    if let Some(p) = &options.progress {
        p.start(&spec.name, cycles);
    }
    controller.reset();
    let start = Instant::now();
    let mut done = 0u64;
    for k in 0..cycles {
        let (state, inputs) = world.observe();
        let arm = arm_model.compute(&state.q, &state.qd);
        let tau_cmd = controller.step(&state, &arm, &inputs);
        world.advance(&tau_cmd);
        let truth = world.truth;
        let tau_motor = world.tau_motor();
        let flags = CycleFlags {
            saturated: world.torque_saturated,
            end_stop: world.end_stop,
            krc_torque_step: world.krc_torque_step,
        };
        recorder.record(&truth, &tau_cmd, &tau_motor, flags);
        if k % log_every == 0 {
            recorder.log_row(&truth, &tau_cmd, &tau_motor);
        }
        done = k + 1;
        if done.is_multiple_of(1000) {
            if let Some(p) = &options.progress {
                p.advance(done);
            }
        }
        let finite = world.plant.q.iter().chain(world.plant.qd.iter()).all(|x| x.is_finite());
        if !finite {
            // Record the cycle that diverged, then stop: nothing after it means anything.
            let (_, _) = world.observe();
            recorder.record(&world.truth, &tau_cmd, &tau_motor, CycleFlags::default());
            break;
        }
    }
    let wall_time_s = start.elapsed().as_secs_f64();
    if let Some(p) = &options.progress {
        p.finish();
    }
    let metrics = recorder.finish(
        &spec.name,
        controller.name(),
        spec.seed,
        spec.rates.control_hz,
        spec.rates.physics_hz,
    );
    Ok(RunOutput {
        metrics,
        rows: std::mem::take(&mut recorder.rows),
        swivel_band: band,
        simulated_s: done as f64 * world.control_dt(),
        wall_time_s,
    })
}

/// Write `metrics.json`, `timeseries.csv` and `scenario.toml` (the snapshot) into `dir`
/// (created if missing). The PNG plots are drawn by `trocar_control::plots::write_run_with_plots`.
pub fn write_run(run: &RunOutput, scenario: &Scenario, dir: &Path) -> Result<(), SimError> {
    let io = |path: &Path| {
        let path = path.display().to_string();
        move |source| SimError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(io(&p))
    };
    write("metrics.json", &run.metrics.to_json())?;
    write("timeseries.csv", &timeseries_csv(&run.rows))?;
    write("scenario.toml", &scenario.source)?;
    Ok(())
}
