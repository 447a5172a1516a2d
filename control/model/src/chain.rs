//! The serial chain a URDF reduces to: the robot description every algorithm starts from.
//!
//! A [`Chain`] is the run-time-sized, owned description (names, limits, merged inertias). It is
//! built once at start-up by [`crate::urdf`] and turned into the fixed-size
//! [`crate::Model`] that the hot path uses.

use super::spatial::{Inertia, Transform};
use nalgebra::Vector3;

/// How a moving joint moves its child body.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// Rotation about `axis`; `continuous` joints are revolute joints without position limits.
    Revolute,
    /// Translation along `axis`.
    Prismatic,
}

/// Position, velocity and effort limits of one joint (SI units: rad or m, rad/s or m/s, Nm or N).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct JointLimits {
    /// Lowest position (rad or m); −∞ for a continuous joint.
    pub lower: f64,
    /// Highest position (rad or m); +∞ for a continuous joint.
    pub upper: f64,
    /// Largest speed |q̇| (rad/s or m/s); > 0.
    pub velocity: f64,
    /// Largest effort |τ| (Nm or N); > 0.
    pub effort: f64,
}

impl JointLimits {
    /// No limit on position, velocity or effort (every bound ±∞).
    pub const UNLIMITED: JointLimits = JointLimits {
        lower: f64::NEG_INFINITY,
        upper: f64::INFINITY,
        velocity: f64::INFINITY,
        effort: f64::INFINITY,
    };
}

/// One moving joint of the chain and the rigid body it carries.
#[derive(Clone, Debug)]
pub struct ChainJoint {
    /// URDF name of the joint.
    pub name: String,
    /// URDF name of the child link (the body frame of this joint).
    pub child_link: String,
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// URDF type `continuous`: a revolute joint whose `limits` have no position bounds.
    pub continuous: bool,
    /// Joint frame at q = 0, in the frame of the previous moving body (or the base): all fixed
    /// joints between the two are folded in.
    pub origin: Transform,
    /// Unit axis in the joint's own frame.
    pub axis: Vector3<f64>,
    /// URDF `<limit>` (position bounds ±∞ when `continuous`).
    pub limits: JointLimits,
    /// URDF `<dynamics damping friction>` (viscous Nm·s/rad, Coulomb Nm); 0 when absent.
    pub damping: f64,
    /// Coulomb friction from URDF `<dynamics friction>` (Nm, or N for a prismatic joint); 0 when
    /// absent.
    pub friction: f64,
    /// Inertia of everything rigidly attached to this joint's body (the child link, links on
    /// fixed joints after it, side branches), in the joint frame.
    pub inertia: Inertia,
}

/// A named frame rigidly attached to a body of the chain (every URDF link of the chain's tree).
#[derive(Clone, Debug, PartialEq)]
pub struct ChainFrame {
    /// URDF link name of the frame.
    pub name: String,
    /// Index of the moving joint whose body carries the frame; `None` for the base.
    pub joint: Option<usize>,
    /// Placement of the frame in that body's (joint) frame.
    pub placement: Transform,
}

/// A serial kinematic chain from a base link to a tip frame.
#[derive(Clone, Debug)]
pub struct Chain {
    /// URDF `<robot name>`.
    pub robot_name: String,
    /// The base link the chain starts at: its frame is the robot base frame.
    pub base_link: String,
    /// The link whose frame is the tip (for the LWR4+: the tool tip).
    pub tip_frame: String,
    /// The moving joints, base to tip (joint i moves with `q[i]`).
    pub joints: Vec<ChainJoint>,
    /// Every link of the tree below the base, as a frame on its body.
    pub frames: Vec<ChainFrame>,
    /// Mass fixed to the base (does not move; reported, not used by dynamics).
    pub base_mass: f64,
}

impl Chain {
    /// Number of moving joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// Total mass of the moving bodies.
    pub fn moving_mass(&self) -> f64 {
        self.joints.iter().map(|j| j.inertia.m).sum()
    }

    /// The frame of the URDF link `name`, if it is in the tree below the base.
    pub fn frame(&self, name: &str) -> Option<&ChainFrame> {
        self.frames.iter().find(|f| f.name == name)
    }

    /// The tip frame (always present: the loader checks it).
    pub fn tip(&self) -> &ChainFrame {
        self.frame(&self.tip_frame)
            .expect("the loader guarantees the tip frame exists")
    }
}
