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
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    pub effort: f64,
}

impl JointLimits {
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
    pub name: String,
    /// URDF name of the child link (the body frame of this joint).
    pub child_link: String,
    pub kind: JointKind,
    pub continuous: bool,
    /// Joint frame at q = 0, in the frame of the previous moving body (or the base): all fixed
    /// joints between the two are folded in.
    pub origin: Transform,
    /// Unit axis in the joint's own frame.
    pub axis: Vector3<f64>,
    pub limits: JointLimits,
    /// URDF `<dynamics damping friction>` (viscous Nm·s/rad, Coulomb Nm); 0 when absent.
    pub damping: f64,
    pub friction: f64,
    /// Inertia of everything rigidly attached to this joint's body (the child link, links on
    /// fixed joints after it, side branches), in the joint frame.
    pub inertia: Inertia,
}

/// A named frame rigidly attached to a body of the chain (every URDF link of the chain's tree).
#[derive(Clone, Debug, PartialEq)]
pub struct ChainFrame {
    pub name: String,
    /// Index of the moving joint whose body carries the frame; `None` for the base.
    pub joint: Option<usize>,
    /// Placement of the frame in that body's (joint) frame.
    pub placement: Transform,
}

/// A serial kinematic chain from a base link to a tip frame.
#[derive(Clone, Debug)]
pub struct Chain {
    pub robot_name: String,
    pub base_link: String,
    pub tip_frame: String,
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

    pub fn frame(&self, name: &str) -> Option<&ChainFrame> {
        self.frames.iter().find(|f| f.name == name)
    }

    /// The tip frame (always present: the loader checks it).
    pub fn tip(&self) -> &ChainFrame {
        self.frame(&self.tip_frame)
            .expect("the loader guarantees the tip frame exists")
    }
}
