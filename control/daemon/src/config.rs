//! The daemon's configuration (TOML). Unknown keys are errors (`deny_unknown_fields`): a typo in
//! a surgical setup must not fall back to a default silently. Every error names the field.
//! The schema with defaults is in docs/operations.md §Daemon config.

use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use trocar_controllers::ControllerName;
use trocar_shared::field_error::fail;
use trocar_shared::FieldError;

pub use super::trocar::TrocarGateConfig;

fn positive(field: &str, x: f64) -> Result<(), FieldError> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        fail(field, format!("must be a finite number > 0 (got {x})"))
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// A real LWR4+ (or `sim-robot`) over the FRI UDP protocol.
    Fri,
    /// The in-process simulator, clocked by absolute-deadline sleeps.
    Sim,
}

/// Where the supervisor's checks and the telemetry take M(q) and g(q) from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelSource {
    /// The daemon's own URDF model.
    Own,
    /// `msr.data.massMatrix` / `msr.data.gravity` of the packet (FRI backend only).
    Krc,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrocarSource {
    /// `TrocarEstimate` from vision over the transport.
    Transport,
    /// The in-process simulator's vision stand-in (sim backend only).
    Sim,
    /// The result of the last hands-on registration (falls back to `trocar.fixed_m` until then).
    Registered,
    /// `trocar.fixed_m`.
    Fixed,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OperatorSource {
    /// The scenario's scripted teleoperator (`[reference]`).
    Scripted,
    /// `MasterState` over the transport (clutch-relative, scaled by `operator.scale`).
    Master,
    /// Trace the AR task path the vision service publishes (`TaskPath`, `operator.path_id`).
    VisionPath,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StartMode {
    Monitor,
    HandsOn,
    Teleop,
}

/// Longest FRI receive timeout (ms): a wait longer than this is no longer a control loop.
pub const MAX_RECV_TIMEOUT_MS: f64 = 1000.0;
/// CPUs a pinning may name (`CPU_SETSIZE`).
pub const MAX_CPUS: usize = 1024;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    pub backend: Backend,
    /// FRI: where to bind (the KRC's `FRIHOST`/`FRISOCK`); port 0 = ephemeral (tests).
    pub fri_bind: String,
    /// FRI: the KRC's address (`ip:port`); only its datagrams are read. Unset: the source of the
    /// first valid measurement, latched for the run (set it on the lab's network).
    pub krc_addr: Option<String>,
    /// FRI: longest wait for one measurement before the cycle counts as missed (ms).
    pub recv_timeout_ms: f64,
    /// FRI: silence longer than this is a communication loss → SafeStop (ms).
    pub comm_timeout_ms: f64,
    /// Scenario file: plant of the sim backend, scripted operator, URDF/tool of the model.
    pub scenario: PathBuf,
    pub model_source: ModelSource,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            backend: Backend::Sim,
            fri_bind: "0.0.0.0:49938".into(),
            krc_addr: None,
            recv_timeout_ms: 5.0,
            comm_timeout_ms: 10.0,
            scenario: PathBuf::from("scenarios/001_teleop.toml"),
            model_source: ModelSource::Own,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// The teleop controller.
    pub name: ControllerName,
    /// Its gains (`None`: the controller's defaults).
    pub gains: Option<toml::Table>,
    /// Bumpless teleop entry (`entry_hold.rs`): at entry the daemon adds the load the KRC's
    /// model misses (−τ̂_ext, low-passed) to the controller's torque and fades it out with this
    /// time constant (s), while the controller's compensator takes it over; 0 = off.
    pub entry_hold_s: f64,
    /// Bound of that held torque per joint (Nm): a hand still on the arm at entry is not held.
    pub entry_hold_max_nm: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            name: ControllerName::Ihrcc,
            gains: None,
            entry_hold_s: 1.0,
            entry_hold_max_nm: 5.0,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OperatorConfig {
    pub source: OperatorSource,
    /// Master → slave motion scale.
    pub scale: f64,
    /// Master older than this: HoldPose (ms).
    pub master_max_age_ms: f64,
    /// `vision-path`: which published path (0: the first that arrives).
    pub path_id: u32,
    /// `vision-path`: seconds per pass along the path (there and back).
    pub path_period_s: f64,
    /// `vision-path`: k₀ of the 001 eq. 15 interpolation (1/s).
    pub k0: f64,
    /// Fastest the desired tip X_d may move, whatever the operator asks (m/s): a path or
    /// master jump is followed at this speed (`slew.rs`).
    pub max_tip_speed_mps: f64,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        Self {
            source: OperatorSource::Scripted,
            scale: 0.5,
            master_max_age_ms: 30.0,
            path_id: 0,
            path_period_s: 10.0,
            k0: 20.0,
            max_tip_speed_mps: 0.1,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrocarConfig {
    pub source: TrocarSource,
    /// Used by `fixed`, and by `registered` before a registration (`None`: the scenario's trocar).
    pub fixed_m: Option<[f64; 3]>,
    /// Older than this: FreezeTrocar at the last good value (ms).
    pub max_age_ms: f64,
    /// Older than this: SafeStop (ms).
    pub stop_age_ms: f64,
    /// Extrapolate a fresh vision estimate to now with its velocity (p + v·(now − capture)):
    /// compensates the camera-to-torque latency of a moving (breathing) trocar. The horizon is
    /// measured on one clock at a time (`trocar.rs`).
    pub predict: bool,
    /// What a vision estimate must satisfy to be used (`[trocar.gate]`).
    pub gate: TrocarGateConfig,
}

impl Default for TrocarConfig {
    fn default() -> Self {
        Self {
            source: TrocarSource::Transport,
            fixed_m: None,
            max_age_ms: 100.0,
            stop_age_ms: 500.0,
            predict: true,
            gate: TrocarGateConfig::default(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StartConfig {
    /// Mode entered automatically once the robot accepts commands.
    pub mode: StartMode,
}

impl Default for StartConfig {
    fn default() -> Self {
        Self {
            mode: StartMode::Monitor,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Torque clamp as a fraction of the URDF effort limits.
    pub torque_fraction: f64,
    /// Largest change of the commanded torque per millisecond (libfranka: ≈ 1 Nm/ms).
    pub torque_rate_nm_per_ms: f64,
    /// Closer than this to a URDF position limit: SafeStop (rad).
    pub joint_limit_margin_rad: f64,
    /// Faster than this fraction of the URDF velocity limit: SafeStop.
    pub velocity_fraction: f64,
    /// Teleop tip error ‖X_d − X‖ above this: SafeStop (m).
    pub tracking_error_m: f64,
    /// Teleop RCM error above this: SafeStop (m).
    pub rcm_error_m: f64,
    /// Torque hand-over ramp on every mode or reaction change (s).
    pub blend_s: f64,
    /// At the stop, the KRC's joint stiffness the arm is handed to while the torque ramps to
    /// zero (Nm/rad, 0..=5000; 0 = none: the arm is left to the KRC's gravity model; docs/safety.md
    /// F7). 1000 is KRL's default joint stiffness.
    pub stop_hold_stiffness_nm_rad: f64,
    /// Bound of the torque that hold takes over from the daemon, per joint (Nm, > 0): the set
    /// point is offset by it / the stiffness, so a push under way is not carried over whole.
    pub stop_hold_max_nm: f64,
    /// Cycles kept in the black box and dumped on every safety stop.
    pub blackbox_cycles: usize,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            torque_fraction: 1.0,
            torque_rate_nm_per_ms: 1.0,
            joint_limit_margin_rad: 0.05,
            velocity_fraction: 0.9,
            tracking_error_m: 0.05,
            rcm_error_m: 0.02,
            blend_s: 0.3,
            stop_hold_stiffness_nm_rad: 1000.0,
            stop_hold_max_nm: 5.0,
            blackbox_cycles: 1000,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RegistrationSettings {
    /// Recording time while the nurse pivots the tool (s).
    pub duration_s: f64,
    /// Shaft samples per second.
    pub sample_hz: f64,
    pub min_lines: usize,
    pub min_spread_deg: f64,
    pub max_residual_mm: f64,
}

impl Default for RegistrationSettings {
    fn default() -> Self {
        Self {
            duration_s: 5.0,
            sample_hz: 50.0,
            min_lines: 20,
            min_spread_deg: 5.0,
            max_residual_mm: 2.0,
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtConfig {
    /// SCHED_FIFO priority 1..=99 of the loop thread (`None`: normal scheduling).
    pub fifo_priority: Option<i32>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE).
    pub lock_memory: bool,
    /// Pin the loop thread to this CPU.
    pub cpu: Option<usize>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Run folder, used if it is missing or empty; else the run goes to the smallest free
    /// `<dir>-2`, `<dir>-3`, … (nothing is overwritten: docs/operations.md § Records).
    pub dir: PathBuf,
    /// Stop after this long (s); `None`: until SIGINT/SIGTERM.
    pub duration_s: Option<f64>,
    /// Stats line every this many seconds.
    pub stats_every_s: f64,
    /// Publish telemetry every N ticks.
    pub telemetry_every: u32,
    /// Log a joint-state record every N ticks.
    pub log_every: u32,
    /// Capacity of the RT → writer log ring (records).
    pub log_ring_capacity: usize,
    pub mcap: bool,
    /// Record every input of the tick to `inputs.bin` for `replay RUN_DIR` (≈ 0.7 MB/s).
    pub record_inputs: bool,
    /// Use the transport (telemetry, commands, vision, master). Off: no iceoryx2/UDP at all.
    pub transport: bool,
    /// Serve the recording's channels live to Foxglove (WebSocket) on this address, e.g.
    /// `"127.0.0.1:8765"`; default off. Port 0 picks a free port (printed at start).
    pub live: Option<SocketAddr>,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            dir: PathBuf::from("runs/daemon"),
            duration_s: None,
            stats_every_s: 5.0,
            telemetry_every: 1,
            log_every: 5,
            log_ring_capacity: 16384,
            mcap: true,
            record_inputs: true,
            transport: true,
            live: None,
        }
    }
}

/// The whole daemon configuration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    pub robot: RobotConfig,
    pub controller: ControllerConfig,
    pub operator: OperatorConfig,
    pub trocar: TrocarConfig,
    pub start: StartConfig,
    pub safety: SafetyConfig,
    pub registration: RegistrationSettings,
    pub rt: RtConfig,
    pub run: RunConfig,
    /// The shared transport config (`trocar_shared::Config`: iceoryx2 prefix, UDP ports, ages).
    pub transport: trocar_shared::Config,
}

impl DaemonConfig {
    /// The in-process simulator with its own vision stand-in, entering teleop at once and
    /// without the transport: what benchmarks and in-process tests run.
    pub fn in_process_teleop() -> Self {
        let mut c = Self::default();
        c.robot.backend = Backend::Sim;
        c.trocar.source = TrocarSource::Sim;
        c.start.mode = StartMode::Teleop;
        c.run.transport = false;
        c
    }

    /// Parse and validate; relative paths are resolved against `base_dir`.
    pub fn from_toml_str(text: &str, base_dir: &Path) -> Result<Self, FieldError> {
        let mut config: DaemonConfig = toml::from_str(text).map_err(|e| {
            // toml names the key ("unknown field `blend`") or the value's line; the table and the
            // key come from the span: a bad value names `table.key`, an unknown key its table.
            let at = e.span().map_or(0, |s| s.start).min(text.len());
            let line = text[..at].lines().count().max(1);
            let table = text[..at]
                .lines()
                .rev()
                .find_map(|l| l.trim().strip_prefix('[').and_then(|l| l.split(']').next()))
                .unwrap_or("(top level)");
            let line_start = text[..at].rfind('\n').map_or(0, |i| i + 1);
            let key = text[line_start..]
                .split_once('=')
                .map(|(k, _)| k.trim())
                .filter(|k| !k.is_empty() && !k.starts_with('['));
            let field = match key {
                Some(key) if !e.message().starts_with("unknown field") => format!("{table}.{key}"),
                _ => table.to_string(),
            };
            FieldError::new(field, format!("{} (line {line})", e.message().trim()))
        })?;
        if config.robot.scenario.is_relative() {
            config.robot.scenario = base_dir.join(&config.robot.scenario);
        }
        config.validate()?;
        Ok(config)
    }

    /// Read, parse and validate a file; relative paths are resolved against its folder. Every
    /// error names `path`.
    pub fn load(path: &Path) -> Result<Self, FieldError> {
        let text = std::fs::read_to_string(path).map_err(|e| FieldError::read(path, &e))?;
        Self::from_toml_str(&text, path.parent().unwrap_or(Path::new("."))).map_err(|e| e.in_file(path))
    }

    /// Every rule, each naming its field.
    pub fn validate(&self) -> Result<(), FieldError> {
        let r = &self.robot;
        if r.backend == Backend::Fri && r.fri_bind.parse::<std::net::SocketAddr>().is_err() {
            return fail("robot.fri_bind", format!("'{}' is not ip:port", r.fri_bind));
        }
        positive("robot.recv_timeout_ms", r.recv_timeout_ms)?;
        if r.recv_timeout_ms > MAX_RECV_TIMEOUT_MS {
            return fail(
                "robot.recv_timeout_ms",
                format!("must be ≤ {MAX_RECV_TIMEOUT_MS} ms (got {})", r.recv_timeout_ms),
            );
        }
        if let Some(krc) = &r.krc_addr {
            if krc.parse::<std::net::SocketAddr>().is_err() {
                return fail(
                    "robot.krc_addr",
                    format!("must be ip:port, e.g. 192.168.0.20:49938 (got {krc:?})"),
                );
            }
        }
        if let Some(cpu) = self.rt.cpu {
            if cpu >= MAX_CPUS {
                return fail("rt.cpu", format!("must be < {MAX_CPUS} (got {cpu})"));
            }
        }
        positive("robot.comm_timeout_ms", r.comm_timeout_ms)?;
        if r.model_source == ModelSource::Krc && r.backend == Backend::Sim {
            return fail(
                "robot.model_source",
                "\"krc\" needs the fri backend (the packet carries M and g)",
            );
        }
        let c = &self.controller;
        if !(c.entry_hold_s.is_finite() && (0.0..=60.0).contains(&c.entry_hold_s)) {
            return fail(
                "controller.entry_hold_s",
                format!("must be 0..=60 s, 0 = off (got {})", c.entry_hold_s),
            );
        }
        positive("controller.entry_hold_max_nm", c.entry_hold_max_nm)?;
        positive("operator.scale", self.operator.scale)?;
        positive("operator.master_max_age_ms", self.operator.master_max_age_ms)?;
        positive("operator.path_period_s", self.operator.path_period_s)?;
        positive("operator.k0", self.operator.k0)?;
        positive("operator.max_tip_speed_mps", self.operator.max_tip_speed_mps)?;
        let t = &self.trocar;
        positive("trocar.max_age_ms", t.max_age_ms)?;
        if !(t.stop_age_ms.is_finite() && t.stop_age_ms >= t.max_age_ms) {
            return fail("trocar.stop_age_ms", "must be ≥ trocar.max_age_ms");
        }
        let g = &t.gate;
        positive("trocar.gate.max_std_m", g.max_std_m)?;
        positive("trocar.gate.max_reprojection_px", g.max_reprojection_px)?;
        positive("trocar.gate.max_speed_mps", g.max_speed_mps)?;
        positive("trocar.gate.max_step_m", g.max_step_m)?;
        positive("trocar.gate.max_reacquire_m", g.max_reacquire_m)?;
        if t.source == TrocarSource::Sim && r.backend != Backend::Sim {
            return fail("trocar.source", "\"sim\" needs the sim backend");
        }
        if let Some(p) = t.fixed_m {
            if p.iter().any(|x| !x.is_finite() || x.abs() > 3.0) {
                return fail("trocar.fixed_m", "must be 3 finite numbers within ±3 m");
            }
        }
        let needs_transport = t.source == TrocarSource::Transport || self.operator.source != OperatorSource::Scripted;
        if needs_transport && !self.run.transport {
            return fail(
                "run.transport",
                "is false but trocar.source or operator.source needs the transport",
            );
        }
        let s = &self.safety;
        if !(s.torque_fraction > 0.0 && s.torque_fraction <= 1.0) {
            return fail("safety.torque_fraction", "must be in (0, 1]");
        }
        positive("safety.torque_rate_nm_per_ms", s.torque_rate_nm_per_ms)?;
        if !(s.joint_limit_margin_rad.is_finite() && s.joint_limit_margin_rad >= 0.0) {
            return fail("safety.joint_limit_margin_rad", "must be ≥ 0");
        }
        if !(s.velocity_fraction > 0.0 && s.velocity_fraction <= 1.0) {
            return fail("safety.velocity_fraction", "must be in (0, 1]");
        }
        positive("safety.tracking_error_m", s.tracking_error_m)?;
        positive("safety.rcm_error_m", s.rcm_error_m)?;
        positive("safety.blend_s", s.blend_s)?;
        if !(s.stop_hold_stiffness_nm_rad.is_finite()
            && (0.0..=trocar_fri::remote::MAX_HOLD_STIFFNESS).contains(&s.stop_hold_stiffness_nm_rad))
        {
            return fail(
                "safety.stop_hold_stiffness_nm_rad",
                format!("must be in 0..={}", trocar_fri::remote::MAX_HOLD_STIFFNESS),
            );
        }
        positive("safety.stop_hold_max_nm", s.stop_hold_max_nm)?;
        if !(1..=100_000).contains(&s.blackbox_cycles) {
            return fail("safety.blackbox_cycles", "must be in 1..=100000");
        }
        let g = &self.registration;
        positive("registration.duration_s", g.duration_s)?;
        positive("registration.sample_hz", g.sample_hz)?;
        if g.duration_s * g.sample_hz > super::state_machine::MAX_SHAFT_LINES as f64 {
            return fail(
                "registration.sample_hz",
                format!(
                    "duration_s × sample_hz must be ≤ {}",
                    super::state_machine::MAX_SHAFT_LINES
                ),
            );
        }
        positive("registration.min_spread_deg", g.min_spread_deg)?;
        positive("registration.max_residual_mm", g.max_residual_mm)?;
        if let Some(p) = self.rt.fifo_priority {
            if !(1..=99).contains(&p) {
                return fail("rt.fifo_priority", "must be in 1..=99");
            }
        }
        let u = &self.run;
        positive("run.stats_every_s", u.stats_every_s)?;
        if let Some(d) = u.duration_s {
            positive("run.duration_s", d)?;
        }
        if u.telemetry_every == 0 || u.log_every == 0 {
            return fail(
                "run.telemetry_every",
                "run.telemetry_every and run.log_every must be ≥ 1",
            );
        }
        if !(64..=1 << 22).contains(&u.log_ring_capacity) {
            return fail("run.log_ring_capacity", "must be in 64..=4194304");
        }
        self.transport.validate().map_err(|e| e.under("transport"))
    }

    /// The config as TOML (the run folder's snapshot).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot serialise config: {e}\n"))
    }
}
