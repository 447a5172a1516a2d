//! Controllers of the three papers, built from small tested blocks (docs/controllers.md).
//!
//! | block | paper |
//! |---|---|
//! | `impedance` | Cartesian impedance, 3-D and 6-D (002 eqs. 4–5, 001 eq. 10, 000 eq. 28) |
//! | `rcm` | RCM error d (000 eq. 25, 001 eq. 26), wrist target (000 eq. 24), RCM orientation (002 eq. 3) |
//! | `swivel_force` | swivel safety force with band and ρ (002 eq. 6) |
//! | `admittance` | admittance model (000 eq. 14) |
//! | `interpolator` | reference filter and master→slave map (000 eq. 23, 001 eq. 15) |
//! | `fuzzy` | adaptive fuzzy compensator with bounded update (002 eqs. 11–14, 001 eq. 21) |
//! | `rbf` | RBF neural compensator (000 eqs. 19–21, 30–31) |
//! | `observer` | generalised-momentum external-torque observer |
//!
//! Null-space projection and the inertia-weighted pseudoinverse are in `trocar_model::projector`.
//!
//! Composed controllers (names as in [`ControllerName`]): `gravity-comp`, `decoupled` and
//! `neural-admittance` (000, `decoupled.rs`), `dcac` and `ihrcc` (001, `hierarchical.rs`), `ccc`
//! and `secs` (002, `compliance.rs`). Each is a plain struct with explicit adaptive state and
//! `reset()`, does no I/O and allocates nothing per step.

pub mod admittance;
pub mod arm;
mod common;
pub mod compliance;
pub mod decoupled;
pub mod fuzzy;
pub mod gains;
pub mod hierarchical;
pub mod impedance;
pub mod interface;
pub mod interpolator;
mod name;
pub mod observer;
pub mod rbf;
pub mod rcm;
pub mod registry;
pub mod soft_limits;
pub mod swivel_force;
#[cfg(test)]
mod test_fixtures;

pub use name::ControllerName;
