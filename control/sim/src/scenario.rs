//! Scenario files (TOML): robot + tool, initial configuration, trocar, wall, breathing, tissue,
//! disturbances (nurse), reference (teleoperator), controller and gains, rates, duration, seed.
//!
//! Loading parses with unknown fields refused, then validates every field; each error names the
//! field and the rule as a [`FieldError`] (`breathing.amplitude_m: must be ≥ 0`; from a file, the
//! file too). The schema, with defaults, is in
//! docs/simulator.md §Scenario files; `scenarios/*.toml` are examples.

use super::breathing::{Breathing, BreathingProfile, MAX_HARMONICS};
use super::krc::{KrcConfig, MAX_COMMAND_DELAY};
use super::nurse::{Push, PushDirection, MAX_PUSHES};
use super::plant::{drive_ranges, DriveConfig, DriveModel, PlantConfig};
use super::teleoperator::TaskPath;
use nalgebra::{SMatrix, SVector, Vector3};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use trocar_model::{
    lwr4plus, ArmFrameNames, Chain, Data, LoadOptions, Model, LWR4PLUS_BASE, LWR4PLUS_ELBOW, LWR4PLUS_FLANGE,
    LWR4PLUS_SHOULDER, LWR4PLUS_TIP, LWR4PLUS_WRIST,
};
use trocar_shared::field_error::fail;
use trocar_shared::FieldError;

fn finite(field: &str, x: f64) -> Result<(), FieldError> {
    if x.is_finite() {
        Ok(())
    } else {
        fail(field, "must be a finite number")
    }
}

fn non_negative(field: &str, x: f64) -> Result<(), FieldError> {
    finite(field, x)?;
    if x >= 0.0 {
        Ok(())
    } else {
        fail(field, format!("must be ≥ 0 (got {x})"))
    }
}

fn positive(field: &str, x: f64) -> Result<(), FieldError> {
    finite(field, x)?;
    if x > 0.0 {
        Ok(())
    } else {
        fail(field, format!("must be > 0 (got {x})"))
    }
}

fn finite_all(field: &str, xs: &[f64]) -> Result<(), FieldError> {
    for (i, x) in xs.iter().enumerate() {
        finite(&format!("{field}[{i}]"), *x)?;
    }
    Ok(())
}

fn unit_vector(field: &str, v: [f64; 3]) -> Result<Vector3<f64>, FieldError> {
    finite_all(field, &v)?;
    let v = Vector3::from(v);
    if v.norm() < 1e-9 {
        return fail(field, "must be a non-zero vector");
    }
    Ok(v.normalize())
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Rates {
    pub control_hz: f64,
    pub physics_hz: f64,
    pub log_hz: f64,
}

impl Default for Rates {
    fn default() -> Self {
        Self {
            control_hz: 1000.0,
            physics_hz: 5000.0,
            log_hz: 200.0,
        }
    }
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RobotSpec {
    /// `builtin:lwr4plus` or a URDF path relative to the scenario file.
    pub urdf: String,
    pub base: String,
    pub tip: String,
    /// The arm's named frames (URDF links): the tool's mount, and the shoulder, elbow and
    /// wrist of the swivel angle. With `urdf`, `base` and `tip` they describe the robot once
    /// for the controllers, the simulator and the daemon (`trocar_model::ArmFrameNames`).
    pub flange: String,
    pub shoulder: String,
    pub elbow: String,
    pub wrist: String,
    pub q0: [f64; 7],
    pub friction_scale: f64,
    pub coulomb_velocity_rad_s: f64,
    pub armature: [f64; 7],
    pub end_stop_stiffness: f64,
    pub end_stop_damping: f64,
    pub saturate_torque: bool,
    /// Plant ≠ controller model: per-link mass (and inertia) scale, payload on the tool.
    pub mass_scale: [f64; 7],
    pub payload_kg: f64,
    /// Payload position in the tip frame (m).
    pub payload_point: [f64; 3],
}

impl Default for RobotSpec {
    fn default() -> Self {
        Self {
            urdf: "builtin:lwr4plus".into(),
            base: LWR4PLUS_BASE.into(),
            tip: LWR4PLUS_TIP.into(),
            flange: LWR4PLUS_FLANGE.into(),
            shoulder: LWR4PLUS_SHOULDER.into(),
            elbow: LWR4PLUS_ELBOW.into(),
            wrist: LWR4PLUS_WRIST.into(),
            q0: DEFAULT_Q0,
            friction_scale: 1.0,
            coulomb_velocity_rad_s: 0.01,
            armature: [0.0; 7],
            end_stop_stiffness: 2000.0,
            end_stop_damping: 5.0,
            saturate_torque: true,
            mass_scale: [1.0; 7],
            payload_kg: 0.0,
            payload_point: [0.0, 0.0, -0.15],
        }
    }
}

/// Tool tip near the paper's r_{1f,0} = (−0.2285, 0.4835, 0.2095) m (000 Sec. 3), tool leaning
/// ≈ 10° from vertical, elbow bent by 97° (swivel well defined), every joint ≥ 0.39 rad from its
/// limit (docs/simulator.md §Initial configuration).
pub const DEFAULT_Q0: [f64; 7] = [-1.13, 0.36, 0.0, -1.7, 0.0, 0.91, 0.0];

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct KrcSpec {
    pub gravity: bool,
    pub coriolis: bool,
    pub encoder_resolution_rad: f64,
    pub torque_noise_nm: f64,
    pub torque_bias_nm: f64,
    pub command_delay_cycles: usize,
    pub max_delta_torque_nm: [f64; 7],
}

impl Default for KrcSpec {
    fn default() -> Self {
        let d = KrcConfig::default();
        Self {
            gravity: d.gravity,
            coriolis: d.coriolis,
            encoder_resolution_rad: d.encoder_resolution_rad,
            torque_noise_nm: d.torque_noise_nm,
            torque_bias_nm: d.torque_bias_nm,
            command_delay_cycles: d.command_delay_cycles,
            max_delta_torque_nm: d.max_delta_torque_nm.into(),
        }
    }
}

/// Scenario `[drive]`: the joints' drives (docs/lwr4plus-model.md §8; defaults = the middle of
/// each published range).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DriveSpec {
    /// `elastic` (default: elastic joints + rotor inertia + the KRC's torque loop) or `rigid`
    /// (Simulator I).
    pub model: DriveModel,
    pub stiffness_nm_rad: [f64; 7],
    /// Damping ratio ζ of each joint mode: D = 2 ζ √(K B/(1+K_T)).
    pub damping_ratio: f64,
    pub rotor_inertia_kg_m2: [f64; 7],
    /// The KRC's torque-loop gain K_T.
    pub torque_gain: f64,
}

impl Default for DriveSpec {
    fn default() -> Self {
        Self {
            model: DriveModel::Elastic,
            stiffness_nm_rad: drive_ranges::stiffness_mid(),
            damping_ratio: drive_ranges::DAMPING_RATIO,
            rotor_inertia_kg_m2: drive_ranges::ROTOR_INERTIA,
            torque_gain: drive_ranges::torque_gain_mid(),
        }
    }
}

/// A named set of plant settings applied on top of the file (`envelope = "hardware"`).
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Envelope {
    /// The file as written.
    #[default]
    None,
    /// The pessimistic hardware envelope ([`HARDWARE_ENVELOPE`]).
    Hardware,
}

/// The hardware envelope: what a gain set must survive before it goes near the real arm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvelopeSettings {
    /// Total command delay (cycles): one more than the hardware's next-cycle rule.
    pub command_delay_cycles: usize,
    /// Joint stiffness: the lower end of each range (Nm/rad).
    pub stiffness_nm_rad: [f64; 7],
    /// Payload error: the plant's last body (link 7 + tool + the file's payload) this much
    /// heavier than the controller's model, added at `robot.payload_point`.
    pub payload_error: f64,
    /// Factor on `robot.friction_scale`.
    pub friction_factor: f64,
}

pub const HARDWARE_ENVELOPE: EnvelopeSettings = EnvelopeSettings {
    command_delay_cycles: 2,
    stiffness_nm_rad: drive_ranges::STIFFNESS_LOW,
    payload_error: 0.2,
    friction_factor: 2.0,
};

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TrocarSpec {
    /// Explicit trocar position (base frame, m); default: on the shaft at `insertion_depth_m`.
    pub position: Option<[f64; 3]>,
    /// Distance from the tip up the shaft to the trocar at q0 (m).
    pub insertion_depth_m: f64,
    /// Standard deviation of the position noise of the trocar estimate given to the controller (m).
    pub estimate_noise_m: f64,
    /// Frame rate of the trocar estimate (Hz; held between frames, as a camera pipeline
    /// delivers it); 0 = a fresh estimate every control cycle.
    pub estimate_rate_hz: f64,
    /// Latency of the trocar estimate (ms, ≤ 200): each frame shows the trocar of this long ago.
    pub estimate_delay_ms: f64,
    /// Predict each frame to the control cycle with its velocity, p + v·(now − capture), as the
    /// daemon does with vision's samples (`trocar_estimate.rs`).
    pub estimate_predict: bool,
}

impl Default for TrocarSpec {
    fn default() -> Self {
        Self {
            position: None,
            insertion_depth_m: 0.10,
            estimate_noise_m: 0.0,
            estimate_rate_hz: 0.0,
            estimate_delay_ms: 0.0,
            estimate_predict: false,
        }
    }
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct WallSpec {
    pub contact_stiffness_n_m: f64,
    pub contact_damping_ns_m: f64,
    pub trocar_mass_kg: f64,
    pub tissue_stiffness_n_m: f64,
    pub tissue_damping_ns_m: f64,
    /// How the breathing moves the trocar: `compliant` (default) moves the rest point of the
    /// trocar's tissue spring; `kinematic` prescribes the trocar's position itself, the moving
    /// RCM r₀(t) of 000 Sec. 3 (the shaft cannot push it away).
    pub trocar_motion: TrocarMotionMode,
}

/// `[wall] trocar_motion`: what the breathing model moves.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum TrocarMotionMode {
    /// The breathing moves the rest point of the trocar's tissue spring (000 eq. 4).
    #[default]
    Compliant,
    /// The trocar follows the breathing exactly (000 Sec. 3's moving RCM r₀(t)).
    Kinematic,
}

impl Default for WallSpec {
    fn default() -> Self {
        let d = super::wall::WallConfig::default();
        Self {
            contact_stiffness_n_m: d.contact_stiffness,
            contact_damping_ns_m: d.contact_damping,
            trocar_mass_kg: d.trocar_mass,
            tissue_stiffness_n_m: d.tissue_stiffness,
            tissue_damping_ns_m: d.tissue_damping,
            trocar_motion: TrocarMotionMode::Compliant,
        }
    }
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct BreathingSpec {
    /// `none`, `sine`, `lujan`, `harmonics` or `waveform`.
    pub profile: String,
    pub amplitude_m: f64,
    pub frequency_hz: f64,
    pub period_s: f64,
    pub exponent: u32,
    pub axis: [f64; 3],
    /// `[[amplitude_m, phase_rad], …]` of harmonics 1, 2, … (profile `harmonics`).
    pub harmonics: Vec<[f64; 2]>,
    /// Breathing that is not a sine (profile `waveform`, `[breathing.waveform]`): period and
    /// amplitude variability, sighs, drift, a hold, a ventilator's shape
    /// (`trocar_shared::respiration::Waveform`; `amplitude_m` is its nominal excursion).
    pub waveform: Option<trocar_shared::respiration::Waveform>,
}

impl Default for BreathingSpec {
    fn default() -> Self {
        Self {
            profile: "none".into(),
            amplitude_m: 0.0,
            frequency_hz: 0.25,
            period_s: 4.0,
            exponent: 2,
            axis: [0.0, 0.0, 1.0],
            harmonics: Vec::new(),
            waveform: None,
        }
    }
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TissueSpec {
    /// A point of the plane (m); default: `depth_below_tip_m` below the initial tip along −normal
    /// (negative: the plane is above the tip, i.e. the tip starts pressed into the tissue).
    pub point: Option<[f64; 3]>,
    pub depth_below_tip_m: f64,
    pub normal: [f64; 3],
    pub stiffness_n_m: f64,
    pub damping_ns_m: f64,
}

impl Default for TissueSpec {
    fn default() -> Self {
        Self {
            point: None,
            depth_below_tip_m: 0.01,
            normal: [0.0, 0.0, 1.0],
            stiffness_n_m: 500.0,
            damping_ns_m: 5.0,
        }
    }
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum DirectionSpec {
    Named(String),
    Vector([f64; 3]),
    /// `{ swivel_to_rad = ψ_goal }`: a hand guiding the arm to ψ_goal and letting go there
    /// (`nurse::PushDirection::SwivelTo`).
    Goal {
        swivel_to_rad: f64,
    },
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PushSpec {
    pub start_s: f64,
    #[serde(default = "one")]
    pub ramp_s: f64,
    #[serde(default = "one")]
    pub hold_s: f64,
    #[serde(default = "one")]
    pub release_s: f64,
    pub force_n: f64,
    /// `"swivel+"`, `"swivel-"` or a base-frame vector.
    pub direction: DirectionSpec,
}

fn one() -> f64 {
    1.0
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ReferenceSpec {
    /// `fixed`, `line`, `sine_sweep`, `helix`, `half_ellipse`, `sine`, `triangle`.
    pub path: String,
    pub velocity_m_s: [f64; 3],
    pub speed_m_s: f64,
    pub amplitude_m: f64,
    pub frequency_hz: f64,
    pub radius_m: f64,
    pub radius_rate_m_s: f64,
    pub climb_m_s: f64,
    pub width_m: f64,
    pub height_m: f64,
    pub period_s: f64,
    pub waves: f64,
    /// Motion scale σ (slave/master) and master→slave rotation (URDF rpy, rad).
    pub scale: f64,
    pub rotation_rpy: [f64; 3],
    pub anchor_offset_m: [f64; 3],
    /// Interpolation gain k₀ of 001 eq. 15 (1/s).
    pub k0: f64,
    pub hold_after_s: Option<f64>,
}

impl Default for ReferenceSpec {
    fn default() -> Self {
        Self {
            path: "fixed".into(),
            velocity_m_s: [0.013, 0.1, 0.0095],
            speed_m_s: 0.1,
            amplitude_m: 0.05,
            frequency_hz: 2.0,
            radius_m: 0.025,
            radius_rate_m_s: 0.02,
            climb_m_s: 0.02,
            width_m: 0.15,
            height_m: 0.08,
            period_s: 10.0,
            waves: 1.5,
            scale: 1.0,
            rotation_rpy: [0.0; 3],
            anchor_offset_m: [0.0; 3],
            k0: 0.1,
            hold_after_s: None,
        }
    }
}

#[derive(Clone, Debug, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SwivelSpec {
    /// Safe band [ψ_minf, ψ_maxf] (rad); default ψ(q0) ∓ 0.35.
    pub band_min_rad: Option<f64>,
    pub band_max_rad: Option<f64>,
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsSpec {
    /// Thresholds that count a safety event (they do not stop the run).
    pub tip_error_m: f64,
    pub rcm_error_m: f64,
    pub wall_force_n: f64,
}

impl Default for LimitsSpec {
    fn default() -> Self {
        Self {
            tip_error_m: 0.02,
            rcm_error_m: 0.01,
            wall_force_n: 10.0,
        }
    }
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSpec {
    pub name: String,
    /// Free-form gains, interpreted by the controller named.
    pub gains: toml::Table,
}

impl Default for ControllerSpec {
    fn default() -> Self {
        Self {
            name: "joint-pd-gravity".into(),
            gains: toml::Table::new(),
        }
    }
}

/// The file as written (after defaults).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub duration_s: f64,
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub envelope: Envelope,
    #[serde(default)]
    pub drive: DriveSpec,
    #[serde(default)]
    pub rates: Rates,
    #[serde(default)]
    pub robot: RobotSpec,
    #[serde(default)]
    pub krc: KrcSpec,
    #[serde(default)]
    pub trocar: TrocarSpec,
    #[serde(default)]
    pub wall: WallSpec,
    #[serde(default)]
    pub breathing: BreathingSpec,
    pub tissue: Option<TissueSpec>,
    #[serde(default)]
    pub nurse: Vec<PushSpec>,
    #[serde(default)]
    pub reference: ReferenceSpec,
    #[serde(default)]
    pub swivel: SwivelSpec,
    #[serde(default)]
    pub limits: LimitsSpec,
    #[serde(default)]
    pub controller: ControllerSpec,
}

/// A validated scenario: the spec, its source folder, and the typed pieces the world is built of.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub spec: ScenarioSpec,
    /// The TOML text it was loaded from (copied into the run folder).
    pub source: String,
    pub base_dir: PathBuf,
    /// The controller's (and KRC's) nominal model and the plant's perturbed one.
    pub nominal: Model<7>,
    pub plant_model: Model<7>,
    pub breathing: Breathing,
    pub pushes: Vec<Push>,
    pub path: TaskPath,
    /// Physics sub-steps per control cycle and control cycles per log sample.
    pub substeps: u32,
    pub log_every: u32,
    /// Stiffest-mode estimate at q0 (rad/s) and what it comes from (docs/simulator.md).
    pub stiffest_mode: (f64, String),
    /// The plant and KRC the world is built with: the file's values with the envelope applied.
    pub plant_config: PlantConfig,
    pub krc_config: KrcConfig,
}

/// Safety factor on the symplectic-Euler limit ω h < 2: validation asks ω h ≤ 1, because the
/// estimate is taken at q0 and the crossing point and configuration change during a run.
pub const STABILITY_MARGIN: f64 = 0.5;

impl Scenario {
    /// The tool tip at the scenario's initial joint angles (the nominal model).
    pub fn initial_tip(&self) -> nalgebra::Vector3<f64> {
        let mut data = trocar_model::Data::<7>::new();
        self.nominal
            .forward_kinematics(&mut data, &nalgebra::SVector::<f64, 7>::from(self.spec.robot.q0));
        self.nominal.frame_position(&data, self.nominal.tip_frame())
    }

    pub fn from_file(path: &Path) -> Result<Self, FieldError> {
        let text = std::fs::read_to_string(path).map_err(|e| FieldError::read(path, &e))?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Self::from_toml_str(&text, &dir).map_err(|e| e.in_file(path))
    }

    /// Parse and validate; `base_dir` resolves relative URDF paths.
    pub fn from_toml_str(text: &str, base_dir: &Path) -> Result<Self, FieldError> {
        let spec: ScenarioSpec = toml::from_str(text).map_err(|e| FieldError::from_toml(text, &e))?;
        Self::from_spec(spec, text.to_string(), base_dir)
    }

    pub fn from_spec(spec: ScenarioSpec, source: String, base_dir: &Path) -> Result<Self, FieldError> {
        if spec.name.trim().is_empty() {
            return fail("name", "must not be empty");
        }
        positive("duration_s", spec.duration_s)?;
        let (substeps, log_every) = validate_rates(&spec.rates)?;
        let envelope = match spec.envelope {
            Envelope::None => None,
            Envelope::Hardware => Some(HARDWARE_ENVELOPE),
        };
        let (nominal, plant_model) = build_models(&spec.robot, envelope.map_or(0.0, |e| e.payload_error), base_dir)?;
        validate_robot(&spec.robot, &nominal)?;
        validate_krc(&spec.krc)?;
        validate_drive(&spec.drive)?;
        let (plant_config, krc_config) = effective_configs(&spec, envelope.as_ref());
        validate_trocar(&spec.trocar)?;
        validate_wall(&spec.wall)?;
        let breathing = build_breathing(&spec.breathing)?;
        if let Some(t) = &spec.tissue {
            validate_tissue(t)?;
        }
        let pushes = build_pushes(&spec.nurse)?;
        let path = build_path(&spec.reference)?;
        validate_band_and_limits(&spec)?;
        if spec.controller.name.trim().is_empty() {
            return fail("controller.name", "must not be empty");
        }
        let mut s = Scenario {
            spec,
            source,
            base_dir: base_dir.to_path_buf(),
            nominal,
            plant_model,
            breathing,
            pushes,
            path,
            substeps,
            log_every,
            stiffest_mode: (0.0, String::new()),
            plant_config,
            krc_config,
        };
        s.stiffest_mode = s.check_stability()?;
        Ok(s)
    }

    /// Initial trocar position (explicit, or on the shaft at the insertion depth at q0).
    pub fn trocar_position(&self) -> Vector3<f64> {
        if let Some(p) = self.spec.trocar.position {
            return Vector3::from(p);
        }
        let mut data = Data::<7>::new();
        let q0 = SVector::<f64, 7>::from(self.spec.robot.q0);
        self.plant_model.forward_kinematics(&mut data, &q0);
        let tip = self.plant_model.tip_placement(&data);
        let axis: Vector3<f64> = tip.rot.column(2).into();
        tip.trans - axis * self.spec.trocar.insertion_depth_m
    }

    /// ω_max h ≤ 2·[`STABILITY_MARGIN`] for the stiffest spring the plant integrates explicitly,
    /// estimated at q0 (docs/simulator.md §Integrator).
    fn check_stability(&self) -> Result<(f64, String), FieldError> {
        let m = &self.plant_model;
        let mut data = Data::<7>::new();
        let q0 = SVector::<f64, 7>::from(self.spec.robot.q0);
        let mass =
            m.crba(&mut data, &q0) + SMatrix::<f64, 7, 7>::from_diagonal(&SVector::from(self.spec.robot.armature));
        let Some(m_inv) = mass.try_inverse() else {
            return fail("robot.q0", "mass matrix is singular at q0");
        };
        let flange = m.frame_id(&self.spec.robot.flange).expect("validated");
        let tool_body = m.frame_body(m.tip_frame()).unwrap_or(6);
        let a = m.frame_position(&data, flange);
        let b = m.tip_placement(&data).trans;
        let trocar = self.trocar_position();
        let (c, _, _, _) = super::wall::shaft_closest_point(&a, &b, &trocar);
        let lambda_max = |p: &Vector3<f64>| {
            let j = m.point_position_jacobian(&data, Some(tool_body), p);
            let inv_lambda = j * m_inv * j.transpose();
            inv_lambda.symmetric_eigenvalues().max()
        };
        let mobility = lambda_max(&c).max(lambda_max(&b));
        let mut modes: Vec<(f64, String)> = vec![(
            (self.spec.wall.contact_stiffness_n_m * mobility).sqrt(),
            "wall.contact_stiffness_n_m".into(),
        )];
        if let Some(t) = &self.spec.tissue {
            modes.push(((t.stiffness_n_m * lambda_max(&b)).sqrt(), "tissue.stiffness_n_m".into()));
        }
        let diag_max = (0..7).map(|i| m_inv[(i, i)]).fold(0.0, f64::max);
        modes.push((
            (self.spec.robot.end_stop_stiffness * diag_max).sqrt(),
            "robot.end_stop_stiffness".into(),
        ));
        let (omega, source) = modes
            .into_iter()
            .fold((0.0, String::new()), |best, m| if m.0 > best.0 { m } else { best });
        let h = 1.0 / self.spec.rates.physics_hz;
        if omega * h > 2.0 * STABILITY_MARGIN {
            return fail(
                "rates.physics_hz",
                format!(
                    "{} Hz is too slow for the stiffest spring ({source}: ω ≈ {omega:.0} rad/s at q0); the \
                     semi-implicit integrator needs ω·h ≤ {:.1}, i.e. physics_hz ≥ {:.0}",
                    self.spec.rates.physics_hz,
                    2.0 * STABILITY_MARGIN,
                    omega / (2.0 * STABILITY_MARGIN)
                ),
            );
        }
        Ok((omega, source))
    }
}

fn validate_rates(r: &Rates) -> Result<(u32, u32), FieldError> {
    positive("rates.control_hz", r.control_hz)?;
    positive("rates.physics_hz", r.physics_hz)?;
    positive("rates.log_hz", r.log_hz)?;
    let ratio = r.physics_hz / r.control_hz;
    if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-9 {
        return fail(
            "rates.physics_hz",
            format!(
                "must be a whole multiple of rates.control_hz ({} / {})",
                r.physics_hz, r.control_hz
            ),
        );
    }
    if r.log_hz > r.control_hz {
        return fail("rates.log_hz", "must be ≤ rates.control_hz");
    }
    let every = r.control_hz / r.log_hz;
    if (every - every.round()).abs() > 1e-9 {
        return fail("rates.log_hz", "must divide rates.control_hz");
    }
    Ok((ratio.round() as u32, every.round() as u32))
}

/// The plant and KRC parameters of `spec` after the envelope (if any).
fn effective_configs(spec: &ScenarioSpec, envelope: Option<&EnvelopeSettings>) -> (PlantConfig, KrcConfig) {
    let r = &spec.robot;
    let d = &spec.drive;
    let mut stiffness = SVector::from(d.stiffness_nm_rad);
    let mut friction_scale = r.friction_scale;
    let mut delay = spec.krc.command_delay_cycles;
    if let Some(e) = envelope {
        stiffness = stiffness.inf(&SVector::from(e.stiffness_nm_rad));
        friction_scale *= e.friction_factor;
        delay = delay.max(e.command_delay_cycles);
    }
    let mut drive = DriveConfig::with(
        stiffness,
        SVector::from(d.rotor_inertia_kg_m2),
        d.torque_gain,
        d.damping_ratio,
    );
    drive.model = d.model;
    let plant = PlantConfig {
        physics_hz: spec.rates.physics_hz,
        friction_scale,
        coulomb_velocity: r.coulomb_velocity_rad_s,
        armature: SVector::from(r.armature),
        end_stop_stiffness: r.end_stop_stiffness,
        end_stop_damping: r.end_stop_damping,
        saturate_torque: r.saturate_torque,
        drive,
    };
    let k = &spec.krc;
    let krc = KrcConfig {
        gravity: k.gravity,
        coriolis: k.coriolis,
        encoder_resolution_rad: k.encoder_resolution_rad,
        torque_noise_nm: k.torque_noise_nm,
        torque_bias_nm: k.torque_bias_nm,
        command_delay_cycles: delay,
        max_delta_torque_nm: SVector::from(k.max_delta_torque_nm),
    };
    (plant, krc)
}

fn validate_drive(d: &DriveSpec) -> Result<(), FieldError> {
    for i in 0..7 {
        positive(&format!("drive.stiffness_nm_rad[{i}]"), d.stiffness_nm_rad[i])?;
        non_negative(&format!("drive.rotor_inertia_kg_m2[{i}]"), d.rotor_inertia_kg_m2[i])?;
    }
    non_negative("drive.damping_ratio", d.damping_ratio)?;
    non_negative("drive.torque_gain", d.torque_gain)
}

fn build_models(r: &RobotSpec, payload_error: f64, base_dir: &Path) -> Result<(Model<7>, Model<7>), FieldError> {
    let nominal = if r.urdf == "builtin:lwr4plus" && r.base == LWR4PLUS_BASE && r.tip == LWR4PLUS_TIP {
        lwr4plus()
    } else {
        let chain = if r.urdf == "builtin:lwr4plus" {
            Chain::from_urdf_str(trocar_model::LWR4PLUS_URDF, &r.base, &r.tip, &LoadOptions::default())
        } else {
            let p = base_dir.join(&r.urdf);
            Chain::from_urdf_file(&p, &r.base, &r.tip, &LoadOptions::default())
        };
        chain.and_then(|c| c.to_model::<7>()).map_err(|e| {
            FieldError::new(
                "robot.urdf",
                format!("cannot load a 7-DoF chain {} → {}: {e}", r.base, r.tip),
            )
        })?
    };
    let names = ArmFrameNames {
        flange: r.flange.clone(),
        shoulder: r.shoulder.clone(),
        elbow: r.elbow.clone(),
        wrist: r.wrist.clone(),
    };
    let nominal = nominal.with_arm_frames(&names).map_err(|e| {
        // Name the [robot] key whose link is missing.
        let field = [
            ("robot.flange", &r.flange),
            ("robot.shoulder", &r.shoulder),
            ("robot.elbow", &r.elbow),
            ("robot.wrist", &r.wrist),
        ]
        .into_iter()
        .find(|(_, name)| nominal_has_no(&e, name))
        .map_or("robot", |(f, _)| f);
        FieldError::new(field, format!("{e} (a link of {} → {})", r.base, r.tip))
    })?;
    for (i, s) in r.mass_scale.iter().enumerate() {
        positive(&format!("robot.mass_scale[{i}]"), *s)?;
    }
    non_negative("robot.payload_kg", r.payload_kg)?;
    finite_all("robot.payload_point", &r.payload_point)?;
    let last_body = nominal.body_masses()[6] * r.mass_scale[6] + r.payload_kg;
    let payload = r.payload_kg + payload_error * last_body;
    let plant = nominal.with_inertial_error(&r.mass_scale, payload, &Vector3::from(r.payload_point));
    Ok((nominal, plant))
}

/// Whether `e` is the missing-frame error for `name`.
fn nominal_has_no(e: &trocar_model::ModelError, name: &str) -> bool {
    matches!(e, trocar_model::ModelError::UnknownFrame { frame } if frame == name)
}

/// The [robot] values `build_models` does not already check (it resolves the frame names).
fn validate_robot(r: &RobotSpec, model: &Model<7>) -> Result<(), FieldError> {
    for i in 0..7 {
        let f = format!("robot.q0[{i}]");
        finite(&f, r.q0[i])?;
        let l = model.limits[i];
        if r.q0[i] < l.lower || r.q0[i] > l.upper {
            return fail(
                f,
                format!("{} rad is outside the joint limits [{}, {}]", r.q0[i], l.lower, l.upper),
            );
        }
        non_negative(&format!("robot.armature[{i}]"), r.armature[i])?;
    }
    non_negative("robot.friction_scale", r.friction_scale)?;
    if r.friction_scale > 1.0 {
        return fail(
            "robot.friction_scale",
            "must be ≤ 1 (1 = the full Jubien drive-chain friction)",
        );
    }
    positive("robot.coulomb_velocity_rad_s", r.coulomb_velocity_rad_s)?;
    non_negative("robot.end_stop_stiffness", r.end_stop_stiffness)?;
    non_negative("robot.end_stop_damping", r.end_stop_damping)?;
    Ok(())
}

fn validate_krc(k: &KrcSpec) -> Result<(), FieldError> {
    non_negative("krc.encoder_resolution_rad", k.encoder_resolution_rad)?;
    if k.encoder_resolution_rad > 0.01 {
        return fail("krc.encoder_resolution_rad", "must be ≤ 0.01 rad");
    }
    non_negative("krc.torque_noise_nm", k.torque_noise_nm)?;
    non_negative("krc.torque_bias_nm", k.torque_bias_nm)?;
    if k.command_delay_cycles > MAX_COMMAND_DELAY {
        return fail(
            "krc.command_delay_cycles",
            format!("must be ≤ {MAX_COMMAND_DELAY} (got {})", k.command_delay_cycles),
        );
    }
    for i in 0..7 {
        positive(&format!("krc.max_delta_torque_nm[{i}]"), k.max_delta_torque_nm[i])?;
    }
    Ok(())
}

fn validate_trocar(t: &TrocarSpec) -> Result<(), FieldError> {
    if let Some(p) = t.position {
        finite_all("trocar.position", &p)?;
    }
    positive("trocar.insertion_depth_m", t.insertion_depth_m)?;
    if t.insertion_depth_m >= 0.22 {
        return fail("trocar.insertion_depth_m", "must be shorter than the 0.22 m tool");
    }
    non_negative("trocar.estimate_noise_m", t.estimate_noise_m)?;
    non_negative("trocar.estimate_rate_hz", t.estimate_rate_hz)?;
    non_negative("trocar.estimate_delay_ms", t.estimate_delay_ms)?;
    if t.estimate_delay_ms > super::trocar_estimate::MAX_DELAY_MS {
        return fail(
            "trocar.estimate_delay_ms",
            format!("must be ≤ {} ms", super::trocar_estimate::MAX_DELAY_MS),
        );
    }
    Ok(())
}

fn validate_wall(w: &WallSpec) -> Result<(), FieldError> {
    non_negative("wall.contact_stiffness_n_m", w.contact_stiffness_n_m)?;
    non_negative("wall.contact_damping_ns_m", w.contact_damping_ns_m)?;
    positive("wall.trocar_mass_kg", w.trocar_mass_kg)?;
    non_negative("wall.tissue_stiffness_n_m", w.tissue_stiffness_n_m)?;
    non_negative("wall.tissue_damping_ns_m", w.tissue_damping_ns_m)
}

fn build_breathing(b: &BreathingSpec) -> Result<Breathing, FieldError> {
    let axis = unit_vector("breathing.axis", b.axis)?;
    let profile = match b.profile.as_str() {
        "none" => BreathingProfile::None,
        "sine" => {
            non_negative("breathing.amplitude_m", b.amplitude_m)?;
            positive("breathing.frequency_hz", b.frequency_hz)?;
            BreathingProfile::Sine {
                amplitude: b.amplitude_m,
                frequency: b.frequency_hz,
            }
        }
        "lujan" => {
            non_negative("breathing.amplitude_m", b.amplitude_m)?;
            positive("breathing.period_s", b.period_s)?;
            if !(1..=6).contains(&b.exponent) {
                return fail("breathing.exponent", format!("must be in 1..=6 (got {})", b.exponent));
            }
            BreathingProfile::Lujan {
                amplitude: b.amplitude_m,
                period: b.period_s,
                exponent: b.exponent,
            }
        }
        "harmonics" => {
            positive("breathing.period_s", b.period_s)?;
            if b.harmonics.is_empty() || b.harmonics.len() > MAX_HARMONICS {
                return fail(
                    "breathing.harmonics",
                    format!("must list 1..={MAX_HARMONICS} [amplitude_m, phase_rad] pairs"),
                );
            }
            let mut amplitude = [0.0; MAX_HARMONICS];
            let mut phase = [0.0; MAX_HARMONICS];
            for (k, h) in b.harmonics.iter().enumerate() {
                finite_all(&format!("breathing.harmonics[{k}]"), h)?;
                amplitude[k] = h[0];
                phase[k] = h[1];
            }
            BreathingProfile::Harmonics {
                period: b.period_s,
                count: b.harmonics.len(),
                amplitude,
                phase,
            }
        }
        "waveform" => {
            non_negative("breathing.amplitude_m", b.amplitude_m)?;
            let Some(waveform) = b.waveform else {
                return fail(
                    "breathing.waveform",
                    "profile `waveform` needs a [breathing.waveform] table",
                );
            };
            waveform.validate("breathing.waveform")?;
            BreathingProfile::Waveform {
                amplitude: b.amplitude_m,
                waveform,
            }
        }
        other => {
            return fail(
                "breathing.profile",
                format!("unknown profile '{other}' (none, sine, lujan, harmonics, waveform)"),
            )
        }
    };
    Ok(Breathing { profile, axis })
}

fn validate_tissue(t: &TissueSpec) -> Result<(), FieldError> {
    if let Some(p) = t.point {
        finite_all("tissue.point", &p)?;
    }
    finite("tissue.depth_below_tip_m", t.depth_below_tip_m)?;
    unit_vector("tissue.normal", t.normal)?;
    non_negative("tissue.stiffness_n_m", t.stiffness_n_m)?;
    non_negative("tissue.damping_ns_m", t.damping_ns_m)
}

fn build_pushes(specs: &[PushSpec]) -> Result<Vec<Push>, FieldError> {
    if specs.len() > MAX_PUSHES {
        return fail("nurse", format!("at most {MAX_PUSHES} pushes"));
    }
    specs
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let f = |name: &str| format!("nurse[{i}].{name}");
            non_negative(&f("start_s"), p.start_s)?;
            positive(&f("ramp_s"), p.ramp_s)?;
            non_negative(&f("hold_s"), p.hold_s)?;
            positive(&f("release_s"), p.release_s)?;
            non_negative(&f("force_n"), p.force_n)?;
            let direction = match &p.direction {
                DirectionSpec::Named(n) if n == "swivel+" => PushDirection::SwivelPositive,
                DirectionSpec::Named(n) if n == "swivel-" => PushDirection::SwivelNegative,
                DirectionSpec::Named(n) => {
                    return fail(
                        f("direction"),
                        format!("unknown direction '{n}' (swivel+, swivel- or [x, y, z])"),
                    )
                }
                DirectionSpec::Vector(v) => PushDirection::Fixed(unit_vector(&f("direction"), *v)?),
                DirectionSpec::Goal { swivel_to_rad } => {
                    finite(&f("direction.swivel_to_rad"), *swivel_to_rad)?;
                    PushDirection::SwivelTo(*swivel_to_rad)
                }
            };
            Ok(Push {
                start: p.start_s,
                ramp: p.ramp_s,
                hold: p.hold_s,
                release: p.release_s,
                force: p.force_n,
                direction,
            })
        })
        .collect()
}

fn build_path(r: &ReferenceSpec) -> Result<TaskPath, FieldError> {
    positive("reference.scale", r.scale)?;
    finite_all("reference.rotation_rpy", &r.rotation_rpy)?;
    finite_all("reference.anchor_offset_m", &r.anchor_offset_m)?;
    non_negative("reference.k0", r.k0)?;
    if let Some(h) = r.hold_after_s {
        non_negative("reference.hold_after_s", h)?;
    }
    let curve = |r: &ReferenceSpec| -> Result<(), FieldError> {
        non_negative("reference.width_m", r.width_m)?;
        non_negative("reference.height_m", r.height_m)?;
        positive("reference.period_s", r.period_s)
    };
    let waves = |r: &ReferenceSpec| positive("reference.waves", r.waves);
    Ok(match r.path.as_str() {
        "fixed" => TaskPath::Fixed,
        "line" => {
            finite_all("reference.velocity_m_s", &r.velocity_m_s)?;
            TaskPath::Line {
                velocity: Vector3::from(r.velocity_m_s),
            }
        }
        "sine_sweep" => {
            finite("reference.speed_m_s", r.speed_m_s)?;
            non_negative("reference.amplitude_m", r.amplitude_m)?;
            non_negative("reference.frequency_hz", r.frequency_hz)?;
            TaskPath::SineSweep {
                speed: r.speed_m_s,
                amplitude: r.amplitude_m,
                frequency: r.frequency_hz,
            }
        }
        "helix" => {
            non_negative("reference.radius_m", r.radius_m)?;
            finite("reference.radius_rate_m_s", r.radius_rate_m_s)?;
            non_negative("reference.frequency_hz", r.frequency_hz)?;
            finite("reference.climb_m_s", r.climb_m_s)?;
            TaskPath::Helix {
                radius: r.radius_m,
                radius_rate: r.radius_rate_m_s,
                frequency: r.frequency_hz,
                climb: r.climb_m_s,
            }
        }
        "half_ellipse" => {
            curve(r)?;
            TaskPath::HalfEllipse {
                width: r.width_m,
                height: r.height_m,
                period: r.period_s,
            }
        }
        "sine" => {
            curve(r)?;
            waves(r)?;
            TaskPath::Sine {
                width: r.width_m,
                height: r.height_m,
                period: r.period_s,
                waves: r.waves,
            }
        }
        "triangle" => {
            curve(r)?;
            waves(r)?;
            TaskPath::Triangle {
                width: r.width_m,
                height: r.height_m,
                period: r.period_s,
                waves: r.waves,
            }
        }
        other => {
            return fail(
                "reference.path",
                format!("unknown path '{other}' (fixed, line, sine_sweep, helix, half_ellipse, sine, triangle)"),
            )
        }
    })
}

fn validate_band_and_limits(s: &ScenarioSpec) -> Result<(), FieldError> {
    let pi = std::f64::consts::PI;
    for (name, v) in [
        ("swivel.band_min_rad", s.swivel.band_min_rad),
        ("swivel.band_max_rad", s.swivel.band_max_rad),
    ] {
        if let Some(v) = v {
            finite(name, v)?;
            if v.abs() > pi {
                return fail(name, "must be in [−π, π]");
            }
        }
    }
    if let (Some(lo), Some(hi)) = (s.swivel.band_min_rad, s.swivel.band_max_rad) {
        if lo >= hi {
            return fail("swivel.band_max_rad", "must be > swivel.band_min_rad");
        }
    }
    positive("limits.tip_error_m", s.limits.tip_error_m)?;
    positive("limits.rcm_error_m", s.limits.rcm_error_m)?;
    positive("limits.wall_force_n", s.limits.wall_force_n)
}
