//! Gains of every controller, with the papers' tables as defaults, read from a scenario's
//! `[controller.gains]` table (TOML) and validated with errors that name the field.

use serde::Deserialize;
use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum GainsError {
    #[error("controller.gains: {0}")]
    Parse(String),
    #[error("controller.gains.{field}: {rule}")]
    Invalid { field: String, rule: String },
    #[error("controller.name: unknown controller '{0}' (known: gravity-comp, joint-pd-gravity, decoupled, neural-admittance, dcac, ihrcc, ccc, secs)")]
    UnknownController(String),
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
pub fn parse_gains<T: for<'de> Deserialize<'de> + Default + Validate>(
    table: Option<&toml::Table>,
) -> Result<T, GainsError> {
    let gains: T = match table {
        None => T::default(),
        Some(t) => toml::Value::Table(t.clone())
            .try_into()
            .map_err(|e: toml::de::Error| GainsError::Parse(e.message().to_string()))?,
    };
    gains.validate()?;
    Ok(gains)
}

pub trait Validate {
    fn validate(&self) -> Result<(), GainsError>;
}

/// Damping of the joints in the lowest-priority null space (the tool roll and what the tasks
/// leave free), Nm·s/rad. Not in the papers: without it the tool roll (joint 7, which no task
/// uses) has no damping at all. Small enough for joint 7's ≈ 2·10⁻⁴ kg·m² at 1 kHz.
pub const DEFAULT_NULL_DAMPING: [f64; 7] = [2.0, 2.0, 1.0, 1.0, 0.3, 0.1, 0.02];

/// Swivel safety force (002 eq. 6; 001/002 Table I: k_ψ 150, d_ψ 5, ρ 0.06).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SwivelGains {
    pub k_psi: f64,
    pub d_psi: f64,
    pub rho: f64,
}

impl Default for SwivelGains {
    fn default() -> Self {
        Self {
            k_psi: 150.0,
            d_psi: 5.0,
            rho: 0.06,
        }
    }
}

/// Adaptive fuzzy compensator (001/002 Table I: γ = diag[0.3 ×3, 0.03 ×3], P = (14, 2),
/// M_Θ = 0.5). The papers' γ, P and M_Θ only make sense with errors in millimetres (in metres
/// the adaptation would take minutes), so errors enter in mm and outputs are N.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct FuzzyConfig {
    pub rate: [f64; 6],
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

/// `decoupled` (000's baseline, ref. [10]) and `neural-admittance` (000 eqs. 32–33).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DecoupledGains {
    /// K₁, D₁ (000 Sec. 3: 3000 N/m, 30 N·s/m).
    pub tip_stiffness: [f64; 3],
    pub tip_damping: [f64; 3],
    /// K₂, D₂ of the wrist (000 Sec. 3: 300, 3.5).
    pub wrist_stiffness: [f64; 3],
    pub wrist_damping: [f64; 3],
    /// Admittance model M_d, D_d, K_d (000 eq. 14; the paper gives no values).
    pub admittance_mass: [f64; 3],
    pub admittance_damping: [f64; 3],
    pub admittance_stiffness: [f64; 3],
    /// Tip forces below this magnitude (N) do not move the reference: the observer also sees the
    /// wall force on the shaft and model error, which must not drive the admittance.
    pub admittance_deadband_n: f64,
    /// Momentum observer bandwidth K_O (1/s).
    pub observer_gain: f64,
    /// RBF compensator (000 Sec. 3.0.2: γ = 0.2, ς = 0.05); used by `neural-admittance` only.
    pub rbf_rate: f64,
    pub rbf_leakage: f64,
    /// Also compensate the wrist (RCM) task with its own RBF network (docs/controllers.md, 20).
    pub rbf_on_wrist: bool,
    /// Add Ĉ(q, q̇) q̇ from the controller's model (000 eq. 27; the KRC adds ĝ).
    pub coriolis_compensation: bool,
    pub null_damping: [f64; 7],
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
            rbf_on_wrist: true,
            coriolis_compensation: true,
            null_damping: DEFAULT_NULL_DAMPING,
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
        non_negative("null_damping", &self.null_damping)
    }
}

/// `dcac` (Sandoval et al., 001's baseline) and `ihrcc` (001), 001 Table I.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HierarchicalGains {
    /// K_X, D_X: 3000, 30.
    pub tip_stiffness: [f64; 3],
    pub tip_damping: [f64; 3],
    /// K_N, D_N: 800, 10; λ = 0.5.
    pub rcm_stiffness: [f64; 3],
    pub rcm_damping: [f64; 3],
    pub lambda: f64,
    pub swivel: SwivelGains,
    pub fuzzy: FuzzyConfig,
    pub coriolis_compensation: bool,
    pub null_damping: [f64; 7],
}

impl Default for HierarchicalGains {
    fn default() -> Self {
        Self {
            tip_stiffness: [3000.0; 3],
            tip_damping: [30.0; 3],
            rcm_stiffness: [800.0; 3],
            rcm_damping: [10.0; 3],
            lambda: 0.5,
            swivel: SwivelGains::default(),
            fuzzy: FuzzyConfig::default(),
            coriolis_compensation: true,
            null_damping: DEFAULT_NULL_DAMPING,
        }
    }
}

fn validate_swivel(s: &SwivelGains) -> Result<(), GainsError> {
    non_negative("swivel.k_psi", &[s.k_psi])?;
    non_negative("swivel.d_psi", &[s.d_psi])?;
    non_negative("swivel.rho", &[s.rho])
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

/// `ccc` and `secs` (002 Table I).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PoseGains {
    /// K_x = diag[3000 ×3, 300 ×3], D_x = diag[30 ×3, 3.5 ×3].
    pub stiffness: [f64; 6],
    pub damping: [f64; 6],
    pub swivel: SwivelGains,
    pub fuzzy: FuzzyConfig,
    pub coriolis_compensation: bool,
    pub null_damping: [f64; 7],
}

impl Default for PoseGains {
    fn default() -> Self {
        Self {
            stiffness: [3000.0, 3000.0, 3000.0, 300.0, 300.0, 300.0],
            damping: [30.0, 30.0, 30.0, 3.5, 3.5, 3.5],
            swivel: SwivelGains::default(),
            // 002 eq. 13 has no bound.
            fuzzy: FuzzyConfig {
                bound: [0.0; 6],
                ..FuzzyConfig::default()
            },
            coriolis_compensation: true,
            null_damping: DEFAULT_NULL_DAMPING,
        }
    }
}

impl Validate for PoseGains {
    fn validate(&self) -> Result<(), GainsError> {
        positive("stiffness", &self.stiffness)?;
        non_negative("damping", &self.damping)?;
        validate_swivel(&self.swivel)?;
        validate_fuzzy(&self.fuzzy)?;
        non_negative("null_damping", &self.null_damping)
    }
}
