//! The robot model: URDF → serial chain → fixed-size kinematics and dynamics.
//!
//! | file | concept |
//! |---|---|
//! | `spatial` | base-frame spatial algebra (motion, force, inertia, transforms) |
//! | `chain`, `urdf` | the run-time chain description and the URDF loader with its checks |
//! | `multibody` | `Model<N>` (immutable) and `Data<N>` (workspace), Pinocchio's split |
//! | `kinematics` | FK, Jacobians of frames and points, J̇q̇ |
//! | `dynamics` | RNEA, CRBA, g, C q̇, forward dynamics with external wrenches |
//! | `coriolis` | the Coriolis matrix with Ṁ − 2C skew |
//! | `projector` | inertia-weighted pseudoinverse, null-space projectors, two-level hierarchy |
//! | `swivel` | swivel angle ψ and ∂ψ/∂q |
//! | `eval` | every quantity at one state, run-time sized (CLI and oracle tests) |
//!
//! ```no_run
//! use trocar_model::{Chain, Data, LoadOptions, Model};
//! use nalgebra::SVector;
//! let chain = Chain::from_urdf_file("control/robots/lwr4plus.urdf", "lwr_base", "tool_tip", &LoadOptions::default())?;
//! let model: Model<7> = chain.to_model()?;
//! let mut data = Data::<7>::new();
//! let q = SVector::<f64, 7>::zeros();
//! model.forward_kinematics(&mut data, &q);
//! let jacobian = model.tip_jacobian(&data);
//! let mass_matrix = model.crba(&mut data, &q);
//! # Ok::<(), trocar_model::ModelError>(())
//! ```

pub mod arm_frames;
mod chain;
mod coriolis;
mod dynamics;
mod error;
pub mod eval;
mod kinematics;
mod multibody;
pub mod projector;
pub mod registration;
pub mod spatial;
mod swivel;
mod urdf;

pub use arm_frames::{ArmFrameIds, ArmFrameNames};
pub use chain::{Chain, ChainFrame, ChainJoint, JointKind, JointLimits};
pub use dynamics::{AllTerms, ExternalWrench};
pub use error::ModelError;
pub use multibody::{Data, FrameId, Model, STANDARD_GRAVITY};
pub use swivel::{Swivel, SwivelFrames};
pub use urdf::LoadOptions;

/// The LWR4+ description shipped with trocar (`control/robots/lwr4plus.urdf`).
pub const LWR4PLUS_URDF: &str = include_str!("../../robots/lwr4plus.urdf");
/// Base link of the shipped LWR4+ description: its frame is the robot base frame.
pub const LWR4PLUS_BASE: &str = "lwr_base";
/// Tip frame of the shipped description: the tool tip, 0.22 m from the flange along its z axis.
pub const LWR4PLUS_TIP: &str = "tool_tip";
/// Link where the tool is mounted (the shaft runs from its origin to the tip).
pub const LWR4PLUS_FLANGE: &str = "lwr_flange";
/// Link whose origin is the shoulder S of the swivel angle ψ.
pub const LWR4PLUS_SHOULDER: &str = "lwr_link_2";
/// Link whose origin is the elbow E of the swivel angle ψ.
pub const LWR4PLUS_ELBOW: &str = "lwr_link_4";
/// Link whose origin is the wrist centre W of the swivel angle ψ.
pub const LWR4PLUS_WRIST: &str = "lwr_link_6";

/// The shipped LWR4+ with its surgical tool, as a 7-DoF model.
pub fn lwr4plus() -> Model<7> {
    Chain::from_urdf_str(LWR4PLUS_URDF, LWR4PLUS_BASE, LWR4PLUS_TIP, &LoadOptions::default())
        .and_then(|c| c.to_model())
        .and_then(|m| m.with_arm_frames(&ArmFrameNames::lwr4plus()))
        .expect("the shipped LWR4+ URDF is valid (tested)")
}
