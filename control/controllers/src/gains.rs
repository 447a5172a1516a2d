//! Gains of every controller, with the papers' tables as defaults, read from a scenario's
//! `[controller.gains]` table (TOML) and validated with errors that name the field.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why a scenario's `[controller]` table was refused; [`GainsError::field`] and
/// [`GainsError::rule`] give the two halves of the message.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum GainsError {
    /// `[controller.gains]` does not deserialise into the controller's gains struct (an unknown
    /// key, a wrong type, an array of the wrong length); carries the TOML parser's message.
    #[error("controller.gains: {0}")]
    Parse(String),
    /// A gain that parsed but breaks its rule (e.g. a stiffness not finite and > 0, λ outside
    /// (0, 1]), or a model the controller cannot use.
    #[error("controller.gains.{field}: {rule}")]
    Invalid {
        /// The key under `controller.gains` (e.g. `tip_stiffness`, `swivel.k_psi`), or `model`
        /// when the model lacks a frame the controller needs.
        field: String,
        /// The rule it broke, with the value (e.g. `must be finite and > 0, got -1`).
        rule: String,
    },
    /// `controller.name` is not a [`ControllerName`](crate::ControllerName); carries the name given.
    #[error("controller.name: unknown controller '{0}' (known: {known})", known = crate::ControllerName::known())]
    UnknownController(String),
}

impl GainsError {
    /// The field at fault, relative to the `[controller]` table (`name`, `gains`,
    /// `gains.<key>`).
    pub fn field(&self) -> String {
        match self {
            GainsError::Parse(_) => "gains".into(),
            GainsError::Invalid { field, .. } => format!("gains.{field}"),
            GainsError::UnknownController(_) => "name".into(),
        }
    }

    /// The rule that failed, without the field.
    pub fn rule(&self) -> String {
        match self {
            GainsError::Parse(rule) | GainsError::Invalid { rule, .. } => rule.clone(),
            GainsError::UnknownController(name) => {
                format!(
                    "unknown controller '{name}' (known: {})",
                    crate::ControllerName::known()
                )
            }
        }
    }
}

fn positive(field: &str, values: &[f64]) -> Result<(), GainsError> {
    match values.iter().find(|v| !v.is_finite() || **v <= 0.0) {
        Some(v) => Err(GainsError::Invalid {
            field: field.into(),
            rule: format!("must be finite and > 0, got {v}"),
        }),
        None => Ok(()),
    }
}

fn non_negative(field: &str, values: &[f64]) -> Result<(), GainsError> {
    match values.iter().find(|v| v.is_nan() || **v < 0.0) {
        Some(v) => Err(GainsError::Invalid {
            field: field.into(),
            rule: format!("must be ≥ 0, got {v}"),
        }),
        None => Ok(()),
    }
}

/// Parse a gains table (`None`: all defaults) into `T`, then validate it.
///
/// The table is laid over `T::default()` key by key, nested tables included: a user who writes
/// only `fuzzy.rate` for `secs` keeps `secs`' own M_Θ. (serde's `default` would fill the missing
/// keys of a nested table from *its* type's `Default`, e.g. 001's M_Θ = 0.5, silently switching
/// the compensator off.) Unknown keys survive the overlay and are refused by
/// `deny_unknown_fields`.
pub fn parse_gains<T: for<'de> Deserialize<'de> + Serialize + Default + Validate>(
    table: Option<&toml::Table>,
) -> Result<T, GainsError> {
    let gains: T = match table {
        None => T::default(),
        Some(t) => {
            let mut merged = toml::Table::try_from(T::default())
                .map_err(|e| GainsError::Parse(format!("the defaults do not serialise: {e}")))?;
            overlay(&mut merged, t);
            toml::Value::Table(merged)
                .try_into()
                .map_err(|e: toml::de::Error| GainsError::Parse(e.message().to_string()))?
        }
    };
    gains.validate()?;
    Ok(gains)
}

/// Lay `top` over `base`: nested tables merge, every other value of `top` replaces `base`'s.
fn overlay(base: &mut toml::Table, top: &toml::Table) {
    for (key, value) in top {
        match (base.get_mut(key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => overlay(b, t),
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
}

/// The rules a gains struct must satisfy once parsed (signs, finiteness, ranges).
pub trait Validate {
    /// `Ok` if every gain satisfies its rule, else [`GainsError::Invalid`] naming the first field
    /// that does not.
    fn validate(&self) -> Result<(), GainsError>;
}

/// Damping of the joints in the lowest-priority null space (the tool roll and what the tasks
/// leave free), Nm·s/rad. Not in the papers: without it the tool roll (joint 7, which no task
/// uses) has no damping at all. Small enough for joint 7's ≈ 2·10⁻⁴ kg·m² at 1 kHz.
pub const DEFAULT_NULL_DAMPING: [f64; 7] = [2.0, 2.0, 1.0, 1.0, 0.3, 0.1, 0.02];

/// [`DecoupledGains::rbf_wrist_max_offset_m`]'s default (m): see docs/controllers.md, departure 20.
pub const RBF_WRIST_MAX_OFFSET_M: f64 = 0.02;

/// Swivel safety force (002 eq. 6; 001/002 Table I: k_ψ 150, d_ψ 5, ρ 0.06).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SwivelGains {
    /// k_ψ: stiffness of the swivel spring (N of elbow force per rad of ψ); ≥ 0.
    pub k_psi: f64,
    /// d_ψ: its damping (N·s/rad); ≥ 0.
    pub d_psi: f64,
    /// ρ: margin inside the band edges where the force starts (rad); ≥ 0.
    pub rho: f64,
    /// Width of the spring's soft onset (rad); ≥ 0. 0 is 002's spring, full stiffness from the
    /// activation point; w > 0 ramps the stiffness from 0 to k_ψ (and the damping from 0 to d_ψ)
    /// over the first w past it, so an elbow that arrives fast is slowed gradually
    /// (docs/controllers.md, "Swivel onset").
    pub onset: f64,
}

impl Default for SwivelGains {
    fn default() -> Self {
        Self {
            k_psi: 150.0,
            d_psi: 5.0,
            rho: 0.06,
            onset: 0.0,
        }
    }
}

/// Adaptive fuzzy compensator (001/002 Table I: γ = diag[0.3 ×3, 0.03 ×3], P = (14, 2),
/// M_Θ = 0.5). The papers' γ, P and M_Θ only make sense with errors in millimetres (in metres
/// the adaptation would take minutes), so errors enter in mm and outputs are N.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct FuzzyConfig {
    /// γ per output row; rows 0–2 compensate the tip position, rows 3–5 the RCM task (`ihrcc`)
    /// or the tip orientation (`secs`).
    pub rate: [f64; 6],
    /// P = (p₁, p₂): weights of the error (mm or mrad) and its rate in s_i = γ_i (p₁ e_i + p₂ ė_i).
    pub p: [f64; 2],
    /// M_Θ per output row; 0 or negative = unbounded (002's plain law).
    pub bound: [f64; 6],
}

impl FuzzyConfig {
    /// The update-law gains of `O` consecutive output rows starting at `first` (a bound ≤ 0 means
    /// unbounded).
    pub fn rows<const O: usize>(&self, first: usize) -> super::fuzzy::FuzzyGains<O> {
        super::fuzzy::FuzzyGains {
            rate: nalgebra::SVector::from_fn(|i, _| self.rate[first + i]),
            p: (self.p[0], self.p[1]),
            bound: nalgebra::SVector::from_fn(|i, _| {
                let b = self.bound[first + i];
                if b > 0.0 {
                    b
                } else {
                    f64::INFINITY
                }
            }),
        }
    }
}

impl Default for FuzzyConfig {
    fn default() -> Self {
        Self {
            rate: [0.3, 0.3, 0.3, 0.03, 0.03, 0.03],
            p: [14.0, 2.0],
            bound: [0.5; 6],
        }
    }
}

/// `decoupled` (000's baseline, ref. \[10\]) and `neural-admittance` (000 eqs. 32–33).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DecoupledGains {
    /// K₁, D₁ (000 Sec. 3: 3000 N/m, 30 N·s/m).
    pub tip_stiffness: [f64; 3],
    /// D₁: tip damping (N·s/m).
    pub tip_damping: [f64; 3],
    /// K₂, D₂ of the wrist (000 Sec. 3: 300, 3.5).
    pub wrist_stiffness: [f64; 3],
    /// D₂: wrist damping toward the RCM wrist target (N·s/m).
    pub wrist_damping: [f64; 3],
    /// Admittance model M_d, D_d, K_d (000 eq. 14; the paper gives no values).
    pub admittance_mass: [f64; 3],
    /// D_d: admittance damping (N·s/m).
    pub admittance_damping: [f64; 3],
    /// K_d: admittance stiffness pulling r_1c back to r_1d (N/m).
    pub admittance_stiffness: [f64; 3],
    /// Tip forces below this magnitude (N) do not move the reference: the observer also sees the
    /// wall force on the shaft and model error, which must not drive the admittance.
    pub admittance_deadband_n: f64,
    /// Momentum observer bandwidth K_O (1/s).
    pub observer_gain: f64,
    /// RBF compensator (000 Sec. 3.0.2: γ = 0.2, ς = 0.05); used by `neural-admittance` only.
    pub rbf_rate: f64,
    /// ς: leakage of the RBF update Ω̇ = γ (e ξᵀ − ς Ω) (dimensionless).
    pub rbf_leakage: f64,
    /// Also compensate the wrist (RCM) task with its own RBF network: not in 000, the labelled
    /// variant `neural-admittance (wrist RBF)` of `reproduce` (docs/controllers.md, 20).
    pub rbf_on_wrist: bool,
    /// Largest offset the wrist network may add to the wrist target (m; `rbf_on_wrist` only):
    /// the wall opposes the wrist task, so an unbounded offset learns to push the shaft into it.
    pub rbf_wrist_max_offset_m: f64,
    /// RBF inputs Z = ((r₁ − r₁,₀) / s_r, ṙ₁ / s_v): s_r (m) and s_v (m/s) map the workspace the
    /// 000 paths use (±0.1 m from the start r₁,₀, ±0.15 m/s) onto the centres −3 … 3.5.
    pub rbf_position_scale_m: f64,
    /// s_v (m/s), see `rbf_position_scale_m`.
    pub rbf_velocity_scale_m_s: f64,
    /// Split the observer's τ̂_ext into a tip force and a force on the shaft at the trocar
    /// (000 Sec. 2: F_e = F_eX + F_eN) and feed only the tip force to the admittance; false: the
    /// whole τ̂_ext read as a tip force (the shaft force then drives the admittance).
    pub admittance_excludes_shaft_force: bool,
    /// Add Ĉ(q, q̇) q̇ from the controller's model (000 eq. 27; the KRC adds ĝ).
    pub coriolis_compensation: bool,
    /// Joint damping in the null space of the tip and the wrist's lateral rows (Nm·s/rad); see
    /// [`DEFAULT_NULL_DAMPING`].
    pub null_damping: [f64; 7],
    /// Soft joint limits (`soft_limits.rs`, not in the papers) through the same null space; on by
    /// default, `false` for the ablation.
    pub soft_joint_limits: bool,
}

impl Default for DecoupledGains {
    fn default() -> Self {
        Self {
            tip_stiffness: [3000.0; 3],
            tip_damping: [30.0; 3],
            wrist_stiffness: [300.0; 3],
            wrist_damping: [3.5; 3],
            admittance_mass: [2.0; 3],
            admittance_damping: [200.0; 3],
            admittance_stiffness: [2000.0; 3],
            admittance_deadband_n: 5.0,
            observer_gain: 50.0,
            rbf_rate: 0.2,
            rbf_leakage: 0.05,
            rbf_on_wrist: false,
            rbf_wrist_max_offset_m: RBF_WRIST_MAX_OFFSET_M,
            rbf_position_scale_m: 0.1 / 3.0,
            rbf_velocity_scale_m_s: 0.05,
            admittance_excludes_shaft_force: true,
            coriolis_compensation: true,
            null_damping: DEFAULT_NULL_DAMPING,
            soft_joint_limits: true,
        }
    }
}

impl Validate for DecoupledGains {
    fn validate(&self) -> Result<(), GainsError> {
        positive("tip_stiffness", &self.tip_stiffness)?;
        non_negative("tip_damping", &self.tip_damping)?;
        positive("wrist_stiffness", &self.wrist_stiffness)?;
        non_negative("wrist_damping", &self.wrist_damping)?;
        positive("admittance_mass", &self.admittance_mass)?;
        non_negative("admittance_damping", &self.admittance_damping)?;
        positive("admittance_stiffness", &self.admittance_stiffness)?;
        non_negative("admittance_deadband_n", &[self.admittance_deadband_n])?;
        positive("observer_gain", &[self.observer_gain])?;
        non_negative("rbf_rate", &[self.rbf_rate])?;
        non_negative("rbf_leakage", &[self.rbf_leakage])?;
        positive("rbf_position_scale_m", &[self.rbf_position_scale_m])?;
        positive("rbf_velocity_scale_m_s", &[self.rbf_velocity_scale_m_s])?;
        positive("rbf_wrist_max_offset_m", &[self.rbf_wrist_max_offset_m])?;
        non_negative("null_damping", &self.null_damping)
    }
}

/// `dcac` (Sandoval et al., 001's baseline) and `ihrcc` (001), 001 Table I.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HierarchicalGains {
    /// K_X, D_X: 3000, 30.
    pub tip_stiffness: [f64; 3],
    /// D_X: tip damping (N·s/m).
    pub tip_damping: [f64; 3],
    /// K_N, D_N: 800, 10; λ = 0.5.
    pub rcm_stiffness: [f64; 3],
    /// D_N: damping of the RCM wrist task (N·s/m).
    pub rcm_damping: [f64; 3],
    /// λ ∈ (0, 1] of 001 eq. 16: the tip-to-trocar over tip-to-holder distance ratio; the wrist
    /// error e_N1 is the trocar's lateral offset from the shaft divided by λ.
    pub lambda: f64,
    /// Swivel safety force in the second null space (`ihrcc` only).
    pub swivel: SwivelGains,
    /// Fuzzy compensators (`ihrcc` only): rows 0–2 the tip task θ_X, rows 3–5 the RCM task θ_N;
    /// bounded by [`IHRCC_FUZZY_BOUND`] by default.
    pub fuzzy: FuzzyConfig,
    /// τ_T2 and τ_N12 on (`ihrcc` only): false zeroes both fuzzy terms (the compensator ablation).
    pub compensator: bool,
    /// Add Ĉ(q, q̇) q̇ from the controller's model (the KRC adds ĝ).
    pub coriolis_compensation: bool,
    /// Joint damping in N_{T,W}ᵀ, the deepest null space (Nm·s/rad); see [`DEFAULT_NULL_DAMPING`].
    pub null_damping: [f64; 7],
    /// Soft joint limits (`soft_limits.rs`, not in the papers) through the same null space; on by
    /// default, `false` for the ablation.
    pub soft_joint_limits: bool,
}

/// `ihrcc`'s bound M_Θ on each row of Θ (N; rows 0–2 θ_X of the tip task, rows 3–5 θ_N of the
/// RCM wrist task), derived from the model error the compensators must absorb
/// (docs/controllers.md, "IHRCC and DCAC"): the output is |θ_iᵀξ| ≤ M_Θ‖ξ‖ with ‖ξ‖ = 0.48
/// (tip and wrist inputs, constant to < 1 % over the 001 workspace), and the largest 3-s mean of
/// the springs DCAC carries on the 001 experiments is 10.6 N for K_X(X_d − X) (nurse push, x)
/// and 8.6 N for K_N e_N1 (half ellipse): M_Θ = 10.6/0.48 → 25 N and 8.6/0.48 → 20 N (up to the
/// next 5 N). 001 Table I's M_Θ = 0.5 caps the output at 0.24 N, 0.08 mm of tip correction: inert.
pub const IHRCC_FUZZY_BOUND: [f64; 6] = [25.0, 25.0, 25.0, 20.0, 20.0, 20.0];

/// `[controller.gains]` of `ihrcc (fast RCM adaptation)`: the RCM compensator's rate γ (rows 4–6)
/// 100× 001 Table I's 0.03. At Table I's rate it adapts in ≈ 8 s, while DCAC's wall force
/// reverses along the teleoperated paths within 1–3 s, so it cannot narrow d or ‖F_e‖
/// (docs/controllers.md, "IHRCC and DCAC", rate ablation: d falls monotonically with the rate up
/// to 1000×, stable). Everything else is Table I's. Run by `reproduce` and the 001 claims tests.
pub const IHRCC_FAST_RCM: &str = "fuzzy.rate = [0.3, 0.3, 0.3, 3.0, 3.0, 3.0]\n";

impl Default for HierarchicalGains {
    fn default() -> Self {
        Self {
            tip_stiffness: [3000.0; 3],
            tip_damping: [30.0; 3],
            rcm_stiffness: [800.0; 3],
            rcm_damping: [10.0; 3],
            lambda: 0.5,
            swivel: SwivelGains::default(),
            fuzzy: FuzzyConfig {
                bound: IHRCC_FUZZY_BOUND,
                ..FuzzyConfig::default()
            },
            compensator: true,
            coriolis_compensation: true,
            null_damping: DEFAULT_NULL_DAMPING,
            soft_joint_limits: true,
        }
    }
}

fn validate_swivel(s: &SwivelGains) -> Result<(), GainsError> {
    non_negative("swivel.k_psi", &[s.k_psi])?;
    non_negative("swivel.d_psi", &[s.d_psi])?;
    non_negative("swivel.rho", &[s.rho])?;
    non_negative("swivel.onset", &[s.onset])
}

fn validate_fuzzy(f: &FuzzyConfig) -> Result<(), GainsError> {
    non_negative("fuzzy.rate", &f.rate)?;
    non_negative("fuzzy.p", &f.p)
}

impl Validate for HierarchicalGains {
    fn validate(&self) -> Result<(), GainsError> {
        positive("tip_stiffness", &self.tip_stiffness)?;
        non_negative("tip_damping", &self.tip_damping)?;
        positive("rcm_stiffness", &self.rcm_stiffness)?;
        non_negative("rcm_damping", &self.rcm_damping)?;
        if !(self.lambda > 0.0 && self.lambda <= 1.0) {
            return Err(GainsError::Invalid {
                field: "lambda".into(),
                rule: format!("must be in (0, 1], got {}", self.lambda),
            });
        }
        validate_swivel(&self.swivel)?;
        validate_fuzzy(&self.fuzzy)?;
        non_negative("null_damping", &self.null_damping)
    }
}

/// `ccc` and `secs` (002 Table I; docs/controllers.md, "SECS and CCC", says how each value was
/// chosen).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PoseGains {
    /// K_x = diag[3000 ×3, 300 ×3], D_x = diag[30 ×3, 3.5 ×3].
    pub stiffness: [f64; 6],
    /// D_x: tip damping, N·s/m on the position rows and Nm·s/rad on the rotation rows.
    pub damping: [f64; 6],
    /// Swivel safety force in the tip's null space (`secs` only).
    pub swivel: SwivelGains,
    /// MIMO fuzzy compensator (`secs` only): rows 0–2 position (errors in mm, forces in N), rows
    /// 3–5 orientation (mrad, Nm); bounded by [`SECS_FUZZY_BOUND`] by default.
    pub fuzzy: FuzzyConfig,
    /// τ_F on (`secs` only): false zeroes the fuzzy term (the compensator ablation).
    pub compensator: bool,
    /// 002 eq. 2's +τ̂_EXT with eq. 7's −N τ̂_EXT, i.e. (I − N) τ̂_EXT (`secs` only): the KRC's
    /// external-torque estimate rejected in the task space, left alone in the null space. Off by
    /// default: on our plant it rejects the abdominal wall's reaction and misplaces the hand's
    /// torque in a friction-held null space, and SECS's tip RMSE rises 30–65 % on every 002
    /// experiment (docs/controllers.md, "SECS and CCC").
    pub external_torque: bool,
    /// Cut-off of the first-order low-pass on τ̂_EXT (Hz; 002: "the filtered torque"). The
    /// KRC's estimate is static (it leaves out M q̈), so through (I − N) it feeds the task inertia
    /// back positively; below ≈ D_x/(2πΛ) (≈ 1 Hz for 30 N·s/m and a few kg) that stays stable.
    pub external_torque_cutoff_hz: f64,
    /// Add Ĉ(q, q̇) q̇ from the controller's model (the KRC adds ĝ).
    pub coriolis_compensation: bool,
    /// Joint damping in N₆ᵀ, the null space of the 6-D tip task (Nm·s/rad); see
    /// [`DEFAULT_NULL_DAMPING`].
    pub null_damping: [f64; 7],
    /// Soft joint limits (`soft_limits.rs`, not in the papers) through the same null space; on by
    /// default, `false` for the ablation.
    pub soft_joint_limits: bool,
    /// Damping of the tool roll about its own axis (Nm·s/rad), in place of D_x's rotation rows
    /// there; `None` (the paper): D_x damps all three rotation rates. R_d leaves the roll free
    /// (002 eq. 3), so its damping only has to be sized for the roll's own inertia (joint 7,
    /// ≈ 2·10⁻⁴ kg·m²): a few Nm·s/rad of D_x there, behind the FRI round trip and the daemon's
    /// torque-rate limit, makes joint 7 oscillate at the control rate (docs/controllers.md,
    /// "The vision loop").
    pub roll_damping: Option<f64>,
}

/// `secs`' bound M_Θ on each row of Θ (N for rows 0–2, Nm for rows 3–5), derived from the model
/// error the compensator must absorb (docs/controllers.md, "SECS and CCC"): the compensator's
/// output is |θ_iᵀξ| ≤ M_Θ ‖ξ‖ with ‖ξ‖ = 0.486 (constant to < 1 % over the 002 workspace), it
/// adapts with a time constant ≈ 3 s, and the largest 3-s mean of the spring wrench K_x x̃ that
/// CCC carries on the 002 experiments is 6.5 N and 4.8 Nm: M_Θ = 6.5/0.486 → 15 N and
/// 4.8/0.486 → 10 Nm. (001's M_Θ = 0.5 caps the output at 0.24 N, 0.08 mm of tip correction.)
pub const SECS_FUZZY_BOUND: [f64; 6] = [15.0, 15.0, 15.0, 10.0, 10.0, 10.0];

impl Default for PoseGains {
    fn default() -> Self {
        Self {
            stiffness: [3000.0, 3000.0, 3000.0, 300.0, 300.0, 300.0],
            damping: [30.0, 30.0, 30.0, 3.5, 3.5, 3.5],
            swivel: SwivelGains::default(),
            fuzzy: FuzzyConfig {
                bound: SECS_FUZZY_BOUND,
                ..FuzzyConfig::default()
            },
            compensator: true,
            external_torque: false,
            external_torque_cutoff_hz: 1.0,
            coriolis_compensation: true,
            null_damping: DEFAULT_NULL_DAMPING,
            soft_joint_limits: true,
            roll_damping: None,
        }
    }
}

impl Validate for PoseGains {
    fn validate(&self) -> Result<(), GainsError> {
        positive("stiffness", &self.stiffness)?;
        non_negative("damping", &self.damping)?;
        validate_swivel(&self.swivel)?;
        validate_fuzzy(&self.fuzzy)?;
        positive("external_torque_cutoff_hz", &[self.external_torque_cutoff_hz])?;
        if let Some(d) = self.roll_damping {
            non_negative("roll_damping", &[d])?;
        }
        non_negative("null_damping", &self.null_damping)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse<T: for<'de> Deserialize<'de> + Serialize + Default + Validate>(text: &str) -> Result<T, GainsError> {
        parse_gains(Some(&text.parse::<toml::Table>().unwrap()))
    }

    #[test]
    fn a_nested_table_given_in_part_keeps_the_controllers_own_defaults_for_the_rest() {
        let g: PoseGains = parse("fuzzy.rate = [1.0, 1.0, 1.0, 0.1, 0.1, 0.1]\nswivel.k_psi = 600.0").unwrap();
        assert_eq!(g.fuzzy.rate, [1.0, 1.0, 1.0, 0.1, 0.1, 0.1]);
        // `secs`' M_Θ, not FuzzyConfig's (001's 0.5): the bug this overlay fixes.
        assert_eq!(g.fuzzy.bound, SECS_FUZZY_BOUND);
        assert_eq!(g.fuzzy.p, PoseGains::default().fuzzy.p);
        assert_eq!(g.swivel.k_psi, 600.0);
        assert_eq!(g.swivel.rho, SwivelGains::default().rho);
        let h: HierarchicalGains = parse("fuzzy.p = [10.0, 1.0]").unwrap();
        assert_eq!(h.fuzzy.bound, IHRCC_FUZZY_BOUND);
        // Everything not written is the default, top level included.
        assert_eq!(parse::<PoseGains>("").unwrap(), PoseGains::default());
    }

    #[test]
    fn unknown_and_mistyped_keys_are_still_refused_at_any_depth() {
        let e = parse::<PoseGains>("fuzzy.rates = [1.0, 1.0, 1.0, 0.1, 0.1, 0.1]").unwrap_err();
        assert!(matches!(&e, GainsError::Parse(m) if m.contains("rates")), "{e}");
        let e = parse::<PoseGains>("stifness = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]").unwrap_err();
        assert!(matches!(&e, GainsError::Parse(m) if m.contains("stifness")), "{e}");
        let e = parse::<PoseGains>("fuzzy = 3").unwrap_err();
        assert!(matches!(e, GainsError::Parse(_)), "{e}");
        let e = parse::<PoseGains>("stiffness = [1.0, -1.0, 1.0, 1.0, 1.0, 1.0]").unwrap_err();
        assert_eq!(e.field(), "gains.stiffness");
    }

    #[test]
    fn the_roll_damping_is_off_unless_written_and_must_not_be_negative() {
        assert_eq!(parse::<PoseGains>("").unwrap().roll_damping, None);
        assert_eq!(
            parse::<PoseGains>("roll_damping = 0.06").unwrap().roll_damping,
            Some(0.06)
        );
        let e = parse::<PoseGains>("roll_damping = -0.1").unwrap_err();
        assert_eq!(e.field(), "gains.roll_damping");
        assert!(e.rule().contains("≥ 0"), "{e}");
    }

    #[test]
    fn the_wrist_networks_offset_bound_must_be_positive() {
        assert_eq!(
            parse::<DecoupledGains>("").unwrap().rbf_wrist_max_offset_m,
            RBF_WRIST_MAX_OFFSET_M
        );
        for bad in ["0.0", "-0.01", "inf"] {
            let e = parse::<DecoupledGains>(&format!("rbf_wrist_max_offset_m = {bad}")).unwrap_err();
            assert_eq!(e.field(), "gains.rbf_wrist_max_offset_m", "{bad}");
        }
    }

    #[test]
    fn the_swivel_onset_is_002s_spring_unless_written_and_must_not_be_negative() {
        assert_eq!(parse::<PoseGains>("").unwrap().swivel.onset, 0.0);
        assert_eq!(
            parse::<HierarchicalGains>("swivel.onset = 0.2").unwrap().swivel.onset,
            0.2
        );
        for bad in ["-0.1", "nan"] {
            let e = parse::<PoseGains>(&format!("swivel.onset = {bad}")).unwrap_err();
            assert_eq!(e.field(), "gains.swivel.onset", "{bad}");
        }
    }
}
