//! `Model<N>` (the immutable, fixed-size robot) and `Data<N>` (every workspace buffer and
//! result), split as in Pinocchio: algorithms take `&Model` and `&mut Data` and allocate nothing.

use super::chain::{Chain, JointKind, JointLimits};
use super::error::ModelError;
use super::spatial::{AxisKind, Force, Inertia, Motion, Transform};
use nalgebra::{SVector, Vector3};

/// Standard gravity along −z of the base frame.
pub const STANDARD_GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

/// Index of a named frame of the model (see [`Model::frame_id`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FrameId(pub(crate) usize);

/// One moving joint and its body, in the fixed-size model.
#[derive(Clone, Copy, Debug)]
pub(crate) struct JointModel {
    pub kind: JointKind,
    /// Joint frame at q = 0 in the previous body's frame.
    pub origin: Transform,
    /// Unit axis in the joint frame.
    pub axis: Vector3<f64>,
    pub axis_kind: AxisKind,
    /// The origin has no rotation (URDF rpy = 0): skip a 3×3 product in FK.
    pub origin_unrotated: bool,
    /// Mass, centre of mass and rotational inertia about the centre of mass, in the joint frame.
    pub mass: f64,
    pub com: Vector3<f64>,
    pub inertia_com: nalgebra::Matrix3<f64>,
}

#[derive(Clone, Debug)]
pub(crate) struct FrameModel {
    pub name: String,
    pub body: Option<usize>,
    pub placement: Transform,
}

/// The robot: a serial chain of `N` moving joints from the base to a tip frame.
#[derive(Clone, Debug)]
pub struct Model<const N: usize> {
    pub(crate) joints: [JointModel; N],
    pub(crate) frames: Vec<FrameModel>,
    pub(crate) tip: FrameId,
    /// Joint names, base to tip.
    pub joint_names: Vec<String>,
    /// Position, velocity and effort limits of each joint, base to tip (from the URDF `<limit>`).
    pub limits: [JointLimits; N],
    /// Viscous damping (Nm·s/rad or N·s/m) and Coulomb friction (Nm or N) from the URDF.
    pub damping: SVector<f64, N>,
    /// Coulomb friction of each joint (Nm or N), from the URDF `<dynamics friction>`.
    pub friction: SVector<f64, N>,
    /// Gravity acceleration in the base frame (default [`STANDARD_GRAVITY`]).
    pub gravity: Vector3<f64>,
    /// The arm's named frames beyond the chain ([`Model::with_arm_frames`]); `None` until set.
    pub(crate) arm: Option<crate::arm_frames::ArmFrameIds>,
}

/// Workspace and results of the algorithms for a `Model<N>`.
#[derive(Clone, Debug)]
pub struct Data<const N: usize> {
    /// Base-frame placement of each body (joint) frame; set by every algorithm that takes `q`.
    pub placements: [Transform; N],
    /// Motion subspace (unit joint twist) of each joint in the base frame, about the origin.
    pub(crate) subspaces: [Motion; N],
    /// Inertia of each body in the base frame.
    pub(crate) inertias: [Inertia; N],
    /// Spatial velocity and acceleration of each body (set by the velocity-dependent algorithms).
    pub(crate) velocities: [Motion; N],
    pub(crate) accelerations: [Motion; N],
    pub(crate) forces: [Force; N],
    pub(crate) composite: [Inertia; N],
}

impl<const N: usize> Default for Data<N> {
    fn default() -> Self {
        Self {
            placements: [Transform::identity(); N],
            subspaces: [Motion::ZERO; N],
            inertias: [Inertia::ZERO; N],
            velocities: [Motion::ZERO; N],
            accelerations: [Motion::ZERO; N],
            forces: [Force::ZERO; N],
            composite: [Inertia::ZERO; N],
        }
    }
}

impl<const N: usize> Data<N> {
    /// A zeroed workspace (fixed-size arrays, no heap); build one per control thread and reuse it.
    pub fn new() -> Self {
        Self::default()
    }
}

impl Chain {
    /// The fixed-size model of this chain; fails unless the chain has exactly `N` moving joints.
    pub fn to_model<const N: usize>(&self) -> Result<Model<N>, ModelError> {
        if self.dof() != N {
            return Err(ModelError::DofMismatch {
                expected: N,
                found: self.dof(),
            });
        }
        let joints = std::array::from_fn(|i| {
            let j = &self.joints[i];
            JointModel {
                kind: j.kind,
                origin: j.origin,
                axis: j.axis,
                axis_kind: AxisKind::of(&j.axis),
                origin_unrotated: j.origin.rot == nalgebra::Matrix3::identity(),
                mass: j.inertia.m,
                com: j.inertia.com(),
                inertia_com: j.inertia.inertia_about_com(),
            }
        });
        let frames: Vec<FrameModel> = self
            .frames
            .iter()
            .map(|f| FrameModel {
                name: f.name.clone(),
                body: f.joint,
                placement: f.placement,
            })
            .collect();
        let tip = frames
            .iter()
            .position(|f| f.name == self.tip_frame)
            .map(FrameId)
            .expect("loader checked the tip");
        Ok(Model {
            joints,
            frames,
            tip,
            joint_names: self.joints.iter().map(|j| j.name.clone()).collect(),
            limits: std::array::from_fn(|i| self.joints[i].limits),
            damping: SVector::from_fn(|i, _| self.joints[i].damping),
            friction: SVector::from_fn(|i, _| self.joints[i].friction),
            gravity: STANDARD_GRAVITY,
            arm: None,
        })
    }
}

impl<const N: usize> Model<N> {
    /// The frame named after a URDF link of the chain's tree.
    pub fn frame_id(&self, name: &str) -> Result<FrameId, ModelError> {
        self.frames
            .iter()
            .position(|f| f.name == name)
            .map(FrameId)
            .ok_or_else(|| ModelError::UnknownFrame { frame: name.into() })
    }

    /// The tip frame (the loader's `tip`, e.g. the tool tip of the LWR4+).
    pub fn tip_frame(&self) -> FrameId {
        self.tip
    }

    /// URDF link name of `frame`.
    pub fn frame_name(&self, frame: FrameId) -> &str {
        &self.frames[frame.0].name
    }

    /// The moving joint whose body carries `frame` (`None`: the base).
    pub fn frame_body(&self, frame: FrameId) -> Option<usize> {
        self.frames[frame.0].body
    }

    /// Placement of `frame` in its body's frame.
    pub fn frame_placement_in_body(&self, frame: FrameId) -> Transform {
        self.frames[frame.0].placement
    }

    /// Mass of each moving body (kg).
    pub fn body_masses(&self) -> [f64; N] {
        std::array::from_fn(|i| self.joints[i].mass)
    }

    /// A copy with each body's mass and inertia scaled by `scale[i]` and an extra point
    /// `payload` mass (kg) at `payload_point` of the tip frame — for plant/model mismatch.
    pub fn with_inertial_error(&self, scale: &[f64; N], payload: f64, payload_point: &Vector3<f64>) -> Model<N> {
        let mut out = self.clone();
        for (j, s) in out.joints.iter_mut().zip(scale) {
            j.mass *= s;
            j.inertia_com *= *s;
        }
        if payload > 0.0 {
            if let Some(b) = self.frames[self.tip.0].body {
                let p = self.frames[self.tip.0].placement.apply(payload_point);
                let j = &mut out.joints[b];
                let body = Inertia::from_com(j.mass, &j.com, &j.inertia_com).add(&Inertia::from_com(
                    payload,
                    &p,
                    &nalgebra::Matrix3::zeros(),
                ));
                j.mass = body.m;
                j.com = body.com();
                j.inertia_com = body.inertia_about_com();
            }
        }
        out
    }
}
