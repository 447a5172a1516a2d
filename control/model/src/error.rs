//! Errors of the robot model: each names the URDF element and the rule it broke.

use thiserror::Error;

/// Why a URDF, a chain or an input to the model was refused.
///
/// The URDF loader (`Chain::from_urdf_*`) returns the structural and physical rules below;
/// [`Chain::to_model`](crate::Chain::to_model), [`Model::frame_id`](crate::Model::frame_id),
/// [`eval::evaluate`](crate::eval::evaluate) and the forward dynamics return the last five.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    /// The URDF file could not be read from disk.
    #[error("cannot read URDF '{path}': {reason}")]
    Read {
        /// The path as given to [`Chain::from_urdf_file`](crate::Chain::from_urdf_file).
        path: String,
        /// The I/O error (not found, permission denied, not UTF-8, …).
        reason: String,
    },
    /// The text is not well-formed XML or lacks a required URDF element or attribute; carries
    /// the `urdf-rs` parser's message.
    #[error("URDF is not valid XML/URDF: {0}")]
    Parse(String),
    /// Two `<link>` elements share a name (link names must be unique).
    #[error("link '{link}' is defined more than once")]
    DuplicateLink {
        /// The repeated link name.
        link: String,
    },
    /// Two `<joint>` elements share a name (joint names must be unique).
    #[error("joint '{joint}' is defined more than once")]
    DuplicateJoint {
        /// The repeated joint name.
        joint: String,
    },
    /// A name that must be a `<link>` of the URDF is not: a joint's parent or child, the
    /// requested base link or the requested tip frame.
    #[error("{what} '{link}' is not a link of the URDF")]
    UnknownLink {
        /// Who refers to it: `joint 'j' parent link`, `joint 'j' child link`, `base link` or
        /// `tip frame`.
        what: String,
        /// The name that matches no link.
        link: String,
    },
    /// A link is the child of two joints: the URDF is not a tree (a closed kinematic loop).
    #[error("kinematic loop: link '{link}' is the child of joints '{first}' and '{second}'")]
    LinkHasTwoParents {
        /// The link with two parent joints.
        link: String,
        /// The joint that names it as child first (document order).
        first: String,
        /// The second joint that names it as child.
        second: String,
    },
    /// A joint whose parent and child are the same link, or a cycle met while walking from the
    /// tip up to the base or down the subtree below the base.
    #[error("kinematic loop through link '{link}'")]
    Loop {
        /// A link on the loop (where the walk noticed it).
        link: String,
    },
    /// Walking parent joints up from the tip never reaches the base: the tip frame is not in
    /// the subtree below the base link.
    #[error("tip frame '{tip}' is not below base link '{base}'")]
    TipNotBelowBase {
        /// The requested base link.
        base: String,
        /// The requested tip frame.
        tip: String,
    },
    /// A moving joint in the subtree below the base but off the base→tip path (a gripper
    /// finger, a sensor on a pan joint): its body cannot be merged into the body it hangs on
    /// unless [`LoadOptions::lock_joint`](crate::LoadOptions::lock_joint) fixes it.
    #[error("joint '{joint}' ({kind}) moves link '{link}', which is off the {base}→{tip} chain; lock it (LoadOptions::lock_joint) or choose a tip below it")]
    MovingSideJoint {
        /// The moving side joint.
        joint: String,
        /// Its URDF type: `revolute`, `continuous` or `prismatic`.
        kind: String,
        /// The child link it moves.
        link: String,
        /// The requested base link.
        base: String,
        /// The requested tip frame.
        tip: String,
    },
    /// A `floating`, `planar` or `spherical` joint below the base: a serial arm has only
    /// one-DoF joints (revolute, continuous, prismatic) and fixed ones.
    #[error(
        "joint '{joint}': type '{kind}' is not supported on a serial arm (revolute, continuous, prismatic, fixed)"
    )]
    UnsupportedJoint {
        /// The unsupported joint.
        joint: String,
        /// Its URDF type: `floating`, `planar` or `spherical`.
        kind: String,
    },
    /// A `<mimic>` joint on the base→tip path: every moving joint of the chain must be an
    /// independent coordinate of q.
    #[error("joint '{joint}': mimic joints are not supported")]
    MimicJoint {
        /// The mimic joint.
        joint: String,
    },
    /// A moving joint's `<axis xyz>` has a norm below 1e-12, so it has no direction to normalise.
    #[error("joint '{joint}': axis {axis:?} has zero length")]
    ZeroAxis {
        /// The joint with the zero axis.
        joint: String,
        /// The `<axis xyz>` as written in the URDF.
        axis: [f64; 3],
    },
    /// A moving joint on the base→tip path has an unusable `<limit>`: lower or upper is NaN,
    /// lower > upper (unless continuous), velocity ≤ 0 or effort ≤ 0.
    #[error("joint '{joint}': {rule}")]
    InvalidLimits {
        /// The joint whose limits are invalid.
        joint: String,
        /// The rule it broke, with the values (e.g. `limit lower 1 > upper 0`).
        rule: String,
    },
    /// A NaN or infinite number in an `<origin>`, `<axis>`, `<inertial>` or `<dynamics>`.
    #[error("{element}: value {value} is not finite")]
    NonFinite {
        /// The element holding it, e.g. `joint 'j' <origin xyz>` or `link 'l' <inertial>`.
        element: String,
        /// The offending value.
        value: f64,
    },
    /// An `<inertial>` no rigid body can have: negative mass, rotational inertia without mass,
    /// an inertia tensor that is not positive semi-definite, or principal moments that violate
    /// the triangle inequality I₁ + I₂ ≥ I₃.
    #[error("link '{link}': physically invalid inertia: {rule}")]
    InvalidInertia {
        /// The link whose `<inertial>` is invalid.
        link: String,
        /// The rule it broke, with the mass (kg) or the principal moments (kg·m²).
        rule: String,
    },
    /// A moving joint whose body (its child link and everything fixed to it) has zero total
    /// mass, which would make M(q) singular.
    #[error("joint '{joint}' moves a body without mass (link '{link}' and everything fixed to it weigh 0 kg)")]
    MasslessBody {
        /// The moving joint.
        joint: String,
        /// Its child link.
        link: String,
    },
    /// A [`LoadOptions::lock_joint`](crate::LoadOptions::lock_joint) request that cannot be
    /// honoured: no such joint, the joint is on the base→tip chain, or the position is not finite.
    #[error("lock request for joint '{joint}': {rule}")]
    InvalidLock {
        /// The joint named in the request.
        joint: String,
        /// The rule it broke.
        rule: String,
    },
    /// The chain's number of moving joints is not the `N` of the requested
    /// [`Model<N>`](crate::Model), or is outside `1..=`[`MAX_DOF`](crate::eval::MAX_DOF) for
    /// the run-time dispatch of [`eval::evaluate`](crate::eval::evaluate).
    #[error("the chain has {found} moving joints but the model was asked for {expected}")]
    DofMismatch {
        /// The `N` asked for (for `eval::evaluate`: `MAX_DOF`).
        expected: usize,
        /// Moving joints of the chain.
        found: usize,
    },
    /// A frame name (e.g. for [`Model::frame_id`](crate::Model::frame_id) or the swivel frames)
    /// that is not a link of the chain's tree below the base.
    #[error("frame '{frame}' is not a link of the chain's tree")]
    UnknownFrame {
        /// The name asked for.
        frame: String,
    },
    /// A run-time sized input of [`eval::evaluate`](crate::eval::evaluate) does not have one
    /// value per moving joint.
    #[error("input '{name}' has {found} values, expected {expected}")]
    InputLength {
        /// The input: `q` or `qd`.
        name: String,
        /// The chain's number of moving joints.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// A value of a run-time sized input is NaN or infinite.
    #[error("input '{name}'[{index}] = {value} is not finite")]
    InputNotFinite {
        /// The input: `q` or `qd`.
        name: String,
        /// Joint index of the value (base → tip).
        index: usize,
        /// The offending value (rad or m for `q`, rad/s or m/s for `qd`).
        value: f64,
    },
    /// Forward dynamics could not factor M(q) by Cholesky: the mass matrix is not positive
    /// definite (an invalid model; the loader's mass and inertia checks should prevent it).
    #[error("the mass matrix is not positive definite at this configuration")]
    SingularMassMatrix,
}
