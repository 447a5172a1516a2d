//! URDF → [`Chain`]: the serial chain between a named base link and tip frame.
//!
//! Rules (each violation is a [`ModelError`] naming the element):
//! - Only the subtree below `base` is considered; links above it are the world/fixture.
//! - Joints on the base→tip path: revolute, continuous and prismatic become moving joints,
//!   fixed joints are folded into the next joint's origin.
//! - Every other link in the subtree (side branches: grippers, sensors, collision links) is
//!   merged, with its mass, into the body it hangs on. A moving joint off the path is an error
//!   unless [`LoadOptions::lock_joint`] locks it at a position.
//! - Every inertial is checked: finite, mass ≥ 0, inertia positive semi-definite and its
//!   principal moments satisfy the triangle inequality. Each moving body must have mass.
//! - Meshes, `<dynamics>`, `<safety_controller>`, `<transmission>`, `<gazebo>` are accepted;
//!   `<dynamics>` damping/friction are kept for the simulator.

use super::chain::{Chain, ChainFrame, ChainJoint, JointKind, JointLimits};
use super::error::ModelError;
use super::spatial::{axis_rotation, Inertia, Transform};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use std::collections::HashMap;
use std::path::Path;

/// Options of the URDF loader.
#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// Moving joints off the chain (gripper fingers, …) to treat as fixed at the given position.
    pub locked_joints: Vec<(String, f64)>,
}

impl LoadOptions {
    /// Treat the side joint `name` as fixed at position `at` (rad or m).
    pub fn lock_joint(mut self, name: &str, at: f64) -> Self {
        self.locked_joints.push((name.to_string(), at));
        self
    }
}

impl Chain {
    /// Load the chain `base → tip` from a URDF file.
    pub fn from_urdf_file(
        path: impl AsRef<Path>,
        base: &str,
        tip: &str,
        options: &LoadOptions,
    ) -> Result<Chain, ModelError> {
        let path = path.as_ref();
        let xml = std::fs::read_to_string(path).map_err(|e| ModelError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_urdf_str(&xml, base, tip, options)
    }

    /// Load the chain `base → tip` from URDF text.
    pub fn from_urdf_str(xml: &str, base: &str, tip: &str, options: &LoadOptions) -> Result<Chain, ModelError> {
        let robot = urdf_rs::read_from_string(xml).map_err(|e| ModelError::Parse(e.to_string()))?;
        build_chain(&robot, base, tip, options)
    }
}

fn kind_name(t: &urdf_rs::JointType) -> &'static str {
    use urdf_rs::JointType::*;
    match t {
        Revolute => "revolute",
        Continuous => "continuous",
        Prismatic => "prismatic",
        Fixed => "fixed",
        Floating => "floating",
        Planar => "planar",
        Spherical => "spherical",
    }
}

fn finite3(element: String, v: &[f64; 3]) -> Result<(), ModelError> {
    for &x in v {
        if !x.is_finite() {
            return Err(ModelError::NonFinite { element, value: x });
        }
    }
    Ok(())
}

fn pose_transform(element: &str, pose: &urdf_rs::Pose) -> Result<Transform, ModelError> {
    finite3(format!("{element} <origin xyz>"), &pose.xyz.0)?;
    finite3(format!("{element} <origin rpy>"), &pose.rpy.0)?;
    Ok(Transform::from_xyz_rpy(pose.xyz.0, pose.rpy.0))
}

/// Motion of a joint at position `q` (rotation about or translation along the unit axis).
pub(crate) fn joint_motion(kind: JointKind, axis: &Vector3<f64>, q: f64) -> Transform {
    match kind {
        JointKind::Revolute => Transform::new(axis_rotation(axis, q.sin(), q.cos()), Vector3::zeros()),
        JointKind::Prismatic => Transform::new(Matrix3::identity(), axis * q),
    }
}

/// Check a URDF `<inertial>` and return it as an [`Inertia`] in the link frame.
fn link_inertia(link: &urdf_rs::Link) -> Result<Inertia, ModelError> {
    let inertial = &link.inertial;
    let name = &link.name;
    let m = inertial.mass.value;
    let i = &inertial.inertia;
    let values = [m, i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz];
    for v in values {
        if !v.is_finite() {
            return Err(ModelError::NonFinite {
                element: format!("link '{name}' <inertial>"),
                value: v,
            });
        }
    }
    let invalid = |rule: String| ModelError::InvalidInertia {
        link: name.clone(),
        rule,
    };
    if m < 0.0 {
        return Err(invalid(format!("mass {m} kg is negative")));
    }
    let tensor = Matrix3::new(i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz);
    let scale = tensor.abs().max();
    if m == 0.0 {
        if scale > 0.0 {
            return Err(invalid("rotational inertia without mass".into()));
        }
        return Ok(Inertia::ZERO);
    }
    if scale > 0.0 {
        let mut p = SymmetricEigen::new(tensor).eigenvalues;
        p.as_mut_slice().sort_by(|a, b| a.total_cmp(b));
        let tol = 1e-9 * scale;
        if p[0] < -tol {
            return Err(invalid(format!(
                "inertia tensor is not positive semi-definite (principal moments {:.6e}, {:.6e}, {:.6e} kg·m²)",
                p[0], p[1], p[2]
            )));
        }
        if p[0] + p[1] < p[2] - tol {
            return Err(invalid(format!(
                "principal moments violate the triangle inequality: {:.6e} + {:.6e} < {:.6e} kg·m²",
                p[0], p[1], p[2]
            )));
        }
    }
    let origin = pose_transform(&format!("link '{name}' <inertial>"), &inertial.origin)?;
    let i_c = origin.rot * tensor * origin.rot.transpose();
    Ok(Inertia::from_com(m, &origin.trans, &i_c))
}

fn moving_kind(joint: &urdf_rs::Joint) -> Result<Option<JointKind>, ModelError> {
    use urdf_rs::JointType::*;
    match joint.joint_type {
        Revolute | Continuous => Ok(Some(JointKind::Revolute)),
        Prismatic => Ok(Some(JointKind::Prismatic)),
        Fixed => Ok(None),
        Floating | Planar | Spherical => Err(ModelError::UnsupportedJoint {
            joint: joint.name.clone(),
            kind: kind_name(&joint.joint_type).into(),
        }),
    }
}

fn unit_axis(joint: &urdf_rs::Joint) -> Result<Vector3<f64>, ModelError> {
    let a = joint.axis.xyz.0;
    finite3(format!("joint '{}' <axis>", joint.name), &a)?;
    let v = Vector3::from(a);
    let n = v.norm();
    if n < 1e-12 {
        return Err(ModelError::ZeroAxis {
            joint: joint.name.clone(),
            axis: a,
        });
    }
    Ok(v / n)
}

fn joint_limits(joint: &urdf_rs::Joint) -> Result<JointLimits, ModelError> {
    let l = &joint.limit;
    let bad = |rule: String| ModelError::InvalidLimits {
        joint: joint.name.clone(),
        rule,
    };
    let continuous = joint.joint_type == urdf_rs::JointType::Continuous;
    let (lower, upper) = if continuous {
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        (l.lower, l.upper)
    };
    if lower.is_nan() || upper.is_nan() {
        return Err(bad("limit lower/upper is NaN".into()));
    }
    if !continuous && lower > upper {
        return Err(bad(format!("limit lower {lower} > upper {upper}")));
    }
    // An infinite limit would silently switch off the daemon's velocity or torque supervision.
    if !l.velocity.is_finite() || l.velocity <= 0.0 {
        return Err(bad(format!("limit velocity {} must be finite and > 0", l.velocity)));
    }
    if !l.effort.is_finite() || l.effort <= 0.0 {
        return Err(bad(format!("limit effort {} must be finite and > 0", l.effort)));
    }
    Ok(JointLimits {
        lower,
        upper,
        velocity: l.velocity,
        effort: l.effort,
    })
}

fn build_chain(robot: &urdf_rs::Robot, base: &str, tip: &str, options: &LoadOptions) -> Result<Chain, ModelError> {
    let mut links: HashMap<&str, &urdf_rs::Link> = HashMap::new();
    for link in &robot.links {
        if links.insert(link.name.as_str(), link).is_some() {
            return Err(ModelError::DuplicateLink {
                link: link.name.clone(),
            });
        }
    }
    let mut parent_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    let mut children: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
    let mut joint_names: HashMap<&str, ()> = HashMap::new();
    for joint in &robot.joints {
        if joint_names.insert(joint.name.as_str(), ()).is_some() {
            return Err(ModelError::DuplicateJoint {
                joint: joint.name.clone(),
            });
        }
        for (what, link) in [("parent", &joint.parent.link), ("child", &joint.child.link)] {
            if !links.contains_key(link.as_str()) {
                return Err(ModelError::UnknownLink {
                    what: format!("joint '{}' {what} link", joint.name),
                    link: link.clone(),
                });
            }
        }
        if joint.parent.link == joint.child.link {
            return Err(ModelError::Loop {
                link: joint.child.link.clone(),
            });
        }
        if let Some(first) = parent_joint.insert(joint.child.link.as_str(), joint) {
            return Err(ModelError::LinkHasTwoParents {
                link: joint.child.link.clone(),
                first: first.name.clone(),
                second: joint.name.clone(),
            });
        }
        children.entry(joint.parent.link.as_str()).or_default().push(joint);
    }
    for (what, link) in [("base link", base), ("tip frame", tip)] {
        if !links.contains_key(link) {
            return Err(ModelError::UnknownLink {
                what: what.into(),
                link: link.into(),
            });
        }
    }
    for (name, _) in &options.locked_joints {
        if !joint_names.contains_key(name.as_str()) {
            return Err(ModelError::InvalidLock {
                joint: name.clone(),
                rule: "no such joint in the URDF".into(),
            });
        }
    }

    // Path tip → base through the unique parents.
    let mut path_joints: Vec<&urdf_rs::Joint> = Vec::new();
    let mut link = tip;
    let mut steps = 0usize;
    while link != base {
        let Some(j) = parent_joint.get(link) else {
            return Err(ModelError::TipNotBelowBase {
                base: base.into(),
                tip: tip.into(),
            });
        };
        path_joints.push(j);
        link = j.parent.link.as_str();
        steps += 1;
        if steps > robot.joints.len() {
            return Err(ModelError::Loop { link: link.into() });
        }
    }
    path_joints.reverse();
    let on_path: HashMap<&str, ()> = path_joints.iter().map(|j| (j.name.as_str(), ())).collect();
    for (name, _) in &options.locked_joints {
        if on_path.contains_key(name.as_str()) {
            return Err(ModelError::InvalidLock {
                joint: name.clone(),
                rule: "joint is on the base→tip chain".into(),
            });
        }
    }

    let mut chain = Chain {
        robot_name: robot.name.clone(),
        base_link: base.into(),
        tip_frame: tip.into(),
        joints: Vec::new(),
        frames: Vec::new(),
        base_mass: 0.0,
    };

    // Depth-first walk of the subtree below the base. Each entry: link, body (None = base),
    // placement of the link frame in the body frame.
    let mut stack: Vec<(&str, Option<usize>, Transform)> = vec![(base, None, Transform::identity())];
    // Moving joints are discovered in path order because a path link's moving child joint can
    // only be reached after its parent's; we still index by the path order to be safe.
    let path_index: HashMap<&str, usize> = path_joints
        .iter()
        .filter(|j| j.joint_type != urdf_rs::JointType::Fixed)
        .enumerate()
        .map(|(k, j)| (j.name.as_str(), k))
        .collect();
    let dof = path_index.len();
    let mut pending: Vec<Option<ChainJoint>> = vec![None; dof];
    let mut visited = 0usize;
    while let Some((name, body, placement)) = stack.pop() {
        visited += 1;
        if visited > robot.links.len() {
            return Err(ModelError::Loop { link: name.into() });
        }
        let inertia = link_inertia(links[name])?.transformed(&placement);
        match body {
            None => chain.base_mass += inertia.m,
            Some(k) => {
                let joint = pending[k].as_mut().expect("body exists before its links");
                joint.inertia = joint.inertia.add(&inertia);
            }
        }
        chain.frames.push(ChainFrame {
            name: name.into(),
            joint: body,
            placement,
        });
        for joint in children.get(name).map(|v| v.as_slice()).unwrap_or(&[]) {
            if joint.mimic.is_some() && on_path.contains_key(joint.name.as_str()) {
                return Err(ModelError::MimicJoint {
                    joint: joint.name.clone(),
                });
            }
            let origin = pose_transform(&format!("joint '{}'", joint.name), &joint.origin)?;
            let kind = moving_kind(joint)?;
            let child = joint.child.link.as_str();
            match (kind, path_index.get(joint.name.as_str())) {
                (None, _) => stack.push((child, body, placement.compose(&origin))),
                (Some(kind), Some(&k)) => {
                    let limits = joint_limits(joint)?;
                    let (damping, friction) = joint
                        .dynamics
                        .as_ref()
                        .map(|d| (d.damping, d.friction))
                        .unwrap_or((0.0, 0.0));
                    finite3(format!("joint '{}' <dynamics>", joint.name), &[damping, friction, 0.0])?;
                    pending[k] = Some(ChainJoint {
                        name: joint.name.clone(),
                        child_link: child.into(),
                        kind,
                        continuous: joint.joint_type == urdf_rs::JointType::Continuous,
                        origin: placement.compose(&origin),
                        axis: unit_axis(joint)?,
                        limits,
                        damping,
                        friction,
                        inertia: Inertia::ZERO,
                    });
                    stack.push((child, Some(k), Transform::identity()));
                }
                (Some(kind), None) => {
                    let Some(&(_, at)) = options.locked_joints.iter().find(|(n, _)| n == &joint.name) else {
                        return Err(ModelError::MovingSideJoint {
                            joint: joint.name.clone(),
                            kind: kind_name(&joint.joint_type).into(),
                            link: child.into(),
                            base: base.into(),
                            tip: tip.into(),
                        });
                    };
                    if !at.is_finite() {
                        return Err(ModelError::InvalidLock {
                            joint: joint.name.clone(),
                            rule: format!("position {at} is not finite"),
                        });
                    }
                    let motion = joint_motion(kind, &unit_axis(joint)?, at);
                    stack.push((child, body, placement.compose(&origin).compose(&motion)));
                }
            }
        }
    }
    chain.joints = pending
        .into_iter()
        .map(|j| j.expect("every path joint lies in the subtree"))
        .collect();
    for joint in &chain.joints {
        if joint.inertia.m <= 0.0 {
            return Err(ModelError::MasslessBody {
                joint: joint.name.clone(),
                link: joint.child_link.clone(),
            });
        }
    }
    Ok(chain)
}
