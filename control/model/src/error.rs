//! Errors of the robot model: each names the URDF element and the rule it broke.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    #[error("cannot read URDF '{path}': {reason}")]
    Read { path: String, reason: String },
    #[error("URDF is not valid XML/URDF: {0}")]
    Parse(String),
    #[error("link '{link}' is defined more than once")]
    DuplicateLink { link: String },
    #[error("joint '{joint}' is defined more than once")]
    DuplicateJoint { joint: String },
    #[error("{what} '{link}' is not a link of the URDF")]
    UnknownLink { what: String, link: String },
    #[error("kinematic loop: link '{link}' is the child of joints '{first}' and '{second}'")]
    LinkHasTwoParents {
        link: String,
        first: String,
        second: String,
    },
    #[error("kinematic loop through link '{link}'")]
    Loop { link: String },
    #[error("tip frame '{tip}' is not below base link '{base}'")]
    TipNotBelowBase { base: String, tip: String },
    #[error("joint '{joint}' ({kind}) moves link '{link}', which is off the {base}→{tip} chain; lock it (LoadOptions::lock_joint) or choose a tip below it")]
    MovingSideJoint {
        joint: String,
        kind: String,
        link: String,
        base: String,
        tip: String,
    },
    #[error(
        "joint '{joint}': type '{kind}' is not supported on a serial arm (revolute, continuous, prismatic, fixed)"
    )]
    UnsupportedJoint { joint: String, kind: String },
    #[error("joint '{joint}': mimic joints are not supported")]
    MimicJoint { joint: String },
    #[error("joint '{joint}': axis {axis:?} has zero length")]
    ZeroAxis { joint: String, axis: [f64; 3] },
    #[error("joint '{joint}': {rule}")]
    InvalidLimits { joint: String, rule: String },
    #[error("{element}: value {value} is not finite")]
    NonFinite { element: String, value: f64 },
    #[error("link '{link}': physically invalid inertia: {rule}")]
    InvalidInertia { link: String, rule: String },
    #[error("joint '{joint}' moves a body without mass (link '{link}' and everything fixed to it weigh 0 kg)")]
    MasslessBody { joint: String, link: String },
    #[error("lock request for joint '{joint}': {rule}")]
    InvalidLock { joint: String, rule: String },
    #[error("the chain has {found} moving joints but the model was asked for {expected}")]
    DofMismatch { expected: usize, found: usize },
    #[error("frame '{frame}' is not a link of the chain's tree")]
    UnknownFrame { frame: String },
    #[error("input '{name}' has {found} values, expected {expected}")]
    InputLength {
        name: String,
        expected: usize,
        found: usize,
    },
    #[error("input '{name}'[{index}] = {value} is not finite")]
    InputNotFinite { name: String, index: usize, value: f64 },
    #[error("the mass matrix is not positive definite at this configuration")]
    SingularMassMatrix,
}
