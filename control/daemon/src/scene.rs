//! What the recording and the live view show, as Foxglove's standard messages: the arm's link
//! frames from the daemon's own kinematics (so Foxglove's 3D panel draws the URDF), the tip, the
//! desired tip, the trocar and the RCM point with real orientations, and a scene of the tool
//! shaft, the trocar, the abdominal wall and the swivel angle. Built on the writer thread from the
//! logged cycle records — never in the tick.
//!
//! Frames: every URDF link below the scenario's base, each published relative to its URDF parent
//! (a `FrameTransform` per joint, fixed joints included), so the transforms form one tree rooted
//! at the base link whatever URDF the scenario names (docs/observability.md).

use super::blackbox::CycleRecord;
use foxglove::messages::{
    Color, CubePrimitive, FrameTransform, FrameTransforms, LinePrimitive, Point3, Pose, PoseInFrame, Quaternion,
    SceneEntity, SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3 as FxVector3,
};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
#[cfg(test)]
use trocar_model::spatial::Transform;
use trocar_model::{Data, FrameId, Model};

/// Radius drawn for the trocar port (m): a 12 mm laparoscopic port.
const TROCAR_RADIUS_M: f64 = 0.006;
/// Side of the square drawn for the abdominal wall around the trocar (m).
const WALL_SIDE_M: f64 = 0.20;

/// One URDF joint between two links of the model, as a transform to publish.
#[derive(Clone, Debug)]
struct LinkEdge {
    parent: String,
    child: String,
    parent_frame: FrameId,
    child_frame: FrameId,
}

/// The robot as the recording draws it: the model, its URDF text and its link tree.
#[derive(Clone, Debug)]
pub struct RobotScene {
    model: Model<7>,
    data: Data<7>,
    /// The URDF the model was loaded from (published so Foxglove can draw the arm).
    pub urdf: String,
    /// The scenario's base link: the root of every transform and the frame of every pose.
    pub base: String,
    edges: Vec<LinkEdge>,
    flange: FrameId,
    /// The abdominal wall's normal: the shaft's direction at the first cycle drawn (pointing
    /// out of the patient, from the tip to the flange).
    wall_normal: Option<Vector3<f64>>,
}

/// Every message one logged cycle becomes.
#[derive(Clone, Debug)]
pub struct CycleScene {
    pub transforms: FrameTransforms,
    pub tip: PoseInFrame,
    pub tip_desired: PoseInFrame,
    pub trocar: PoseInFrame,
    pub rcm: PoseInFrame,
    pub scene: SceneUpdate,
}

impl RobotScene {
    /// The scene of `model` (with its arm frames named) loaded from `urdf` below `base`. Fails,
    /// naming the link, when the URDF does not parse or a link below the base is not a frame of
    /// the model.
    pub fn new(model: &Model<7>, urdf: &str, base: &str) -> anyhow::Result<Self> {
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| anyhow::anyhow!("robot URDF: {e}"))?;
        let flange = model.arm_frames()?.flange;
        // Joints whose parent is in the model's subtree (the base or below it).
        let mut edges = Vec::new();
        for joint in &robot.joints {
            let (parent, child) = (&joint.parent.link, &joint.child.link);
            let (Ok(parent_frame), Ok(child_frame)) = (model.frame_id(parent), model.frame_id(child)) else {
                continue;
            };
            edges.push(LinkEdge {
                parent: parent.clone(),
                child: child.clone(),
                parent_frame,
                child_frame,
            });
        }
        anyhow::ensure!(
            !edges.is_empty(),
            "robot URDF: no joint below the base link '{base}' is a frame of the model"
        );
        Ok(Self {
            model: model.clone(),
            data: Data::new(),
            urdf: urdf.to_string(),
            base: base.to_string(),
            edges,
            flange,
            wall_normal: None,
        })
    }

    /// The joint names, base to tip (the URDF's).
    pub fn joint_names(&self) -> Vec<String> {
        self.model.joint_names.clone()
    }

    /// The link frames' names, base first (what a `FrameTransforms` message of this scene names).
    pub fn frame_names(&self) -> Vec<String> {
        let mut names = vec![self.base.clone()];
        names.extend(self.edges.iter().map(|e| e.child.clone()));
        names
    }

    /// The messages of one logged cycle, stamped `stamp`.
    pub fn cycle(&mut self, r: &CycleRecord, stamp: Timestamp) -> CycleScene {
        self.model.forward_kinematics(&mut self.data, &r.q.into());
        let placement = |f: FrameId| self.model.frame_placement(&self.data, f);
        let transforms = FrameTransforms {
            transforms: self
                .edges
                .iter()
                .map(|e| {
                    let t = placement(e.parent_frame).inverse().compose(&placement(e.child_frame));
                    FrameTransform {
                        timestamp: Some(stamp),
                        parent_frame_id: e.parent.clone(),
                        child_frame_id: e.child.clone(),
                        translation: Some(vector(&t.trans)),
                        rotation: Some(quaternion(&t.rot)),
                    }
                })
                .collect(),
        };
        let tip_pose = self.model.tip_placement(&self.data);
        let flange = placement(self.flange).trans;
        let tip = Vector3::from(r.tip_m);
        let trocar = Vector3::from(r.trocar_m);
        // The shaft runs from the flange to the tip; its unit direction points into the patient.
        let shaft = (tip - flange).try_normalize(1e-9).unwrap_or(Vector3::z());
        let normal = *self.wall_normal.get_or_insert(-shaft);
        // The RCM point: the shaft's point closest to the trocar.
        let rcm = flange + shaft * (trocar - flange).dot(&shaft);
        let along_shaft = z_towards(&shaft);
        let desired = Vector3::from(r.tip_desired_m);
        // Where the tool would point if its tip were at the desired tip, through the trocar.
        let desired_axis = z_towards(&(desired - trocar).try_normalize(1e-9).unwrap_or(shaft));
        let pose = |p: &Vector3<f64>, q: Quaternion| PoseInFrame {
            timestamp: Some(stamp),
            frame_id: self.base.clone(),
            pose: Some(Pose {
                position: Some(vector(p)),
                orientation: Some(q),
            }),
        };
        let scene = self.scene_update(stamp, &flange, &tip, &trocar, &rcm, &normal, r);
        CycleScene {
            transforms,
            tip: pose(&tip, quaternion(&tip_pose.rot)),
            tip_desired: pose(&desired, desired_axis),
            trocar: pose(&trocar, along_shaft),
            rcm: pose(&rcm, along_shaft),
            scene,
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn scene_update(
        &self,
        stamp: Timestamp,
        flange: &Vector3<f64>,
        tip: &Vector3<f64>,
        trocar: &Vector3<f64>,
        rcm: &Vector3<f64>,
        normal: &Vector3<f64>,
        r: &CycleRecord,
    ) -> SceneUpdate {
        let entity = |id: &str| SceneEntity {
            timestamp: Some(stamp),
            frame_id: self.base.clone(),
            id: id.into(),
            frame_locked: false,
            ..Default::default()
        };
        let at = |p: &Vector3<f64>, q: Quaternion| Pose {
            position: Some(vector(p)),
            orientation: Some(q),
        };
        // The RCM error colours the trocar: green within 1 mm, red from 5 mm.
        let rcm_mm = r.rcm_error_m * 1e3;
        let badness = ((rcm_mm - 1.0) / 4.0).clamp(0.0, 1.0);
        let shaft = SceneEntity {
            lines: vec![LinePrimitive {
                r#type: 0,
                thickness: 0.008,
                points: vec![point(flange), point(tip)],
                color: Some(rgba(0.75, 0.75, 0.8, 1.0)),
                pose: Some(at(&Vector3::zeros(), identity())),
                ..Default::default()
            }],
            ..entity("tool_shaft")
        };
        let port = SceneEntity {
            spheres: vec![
                SpherePrimitive {
                    pose: Some(at(trocar, identity())),
                    size: Some(vector(&Vector3::repeat(2.0 * TROCAR_RADIUS_M))),
                    color: Some(rgba(badness, 1.0 - badness, 0.2, 0.5)),
                },
                SpherePrimitive {
                    pose: Some(at(rcm, identity())),
                    size: Some(vector(&Vector3::repeat(0.004))),
                    color: Some(rgba(1.0, 0.9, 0.1, 1.0)),
                },
            ],
            texts: vec![TextPrimitive {
                pose: Some(at(&(trocar + normal * 0.03), identity())),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: Some(rgba(1.0, 1.0, 1.0, 1.0)),
                text: format!(
                    "RCM {:.2} mm  tip {:.2} mm  swivel {:+.3} rad",
                    rcm_mm,
                    r.tip_error_m * 1e3,
                    r.swivel_rad
                ),
            }],
            ..entity("trocar")
        };
        let wall = SceneEntity {
            cubes: vec![CubePrimitive {
                pose: Some(at(trocar, z_towards(normal))),
                size: Some(FxVector3 {
                    x: WALL_SIDE_M,
                    y: WALL_SIDE_M,
                    z: 0.002,
                }),
                color: Some(rgba(0.9, 0.55, 0.5, 0.35)),
            }],
            ..entity("abdominal_wall")
        };
        SceneUpdate {
            deletions: Vec::new(),
            entities: vec![shaft, port, wall],
        }
    }
}

/// A rotation whose z axis is `axis` (unit).
fn z_towards(axis: &Vector3<f64>) -> Quaternion {
    let q = UnitQuaternion::rotation_between(&Vector3::z(), axis)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    to_quaternion(&q)
}

fn quaternion(rot: &Matrix3<f64>) -> Quaternion {
    to_quaternion(&UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(*rot),
    ))
}

fn to_quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn identity() -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    }
}

fn vector(v: &Vector3<f64>) -> FxVector3 {
    FxVector3 { x: v.x, y: v.y, z: v.z }
}

fn point(v: &Vector3<f64>) -> Point3 {
    Point3 { x: v.x, y: v.y, z: v.z }
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// A transform's inverse composed with another (used by the tests to chain the tree).
#[cfg(test)]
fn chain(transforms: &[&Transform]) -> Transform {
    transforms.iter().fold(Transform::identity(), |acc, t| acc.compose(t))
}

#[cfg(test)]
mod tests {
    use super::*;
    use trocar_model::{lwr4plus, LWR4PLUS_URDF};

    fn to_transform(t: &FrameTransform) -> Transform {
        let tr = t.translation.as_ref().unwrap();
        let q = t.rotation.as_ref().unwrap();
        let uq = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
        Transform::new(*uq.to_rotation_matrix().matrix(), Vector3::new(tr.x, tr.y, tr.z))
    }

    #[test]
    fn the_link_transforms_form_one_tree_whose_chain_reproduces_the_tip_placement() {
        let model = lwr4plus();
        let base = trocar_model::LWR4PLUS_BASE;
        let mut scene = RobotScene::new(&model, LWR4PLUS_URDF, base).unwrap();
        let q = [0.3, 0.5, -0.2, -1.2, 0.4, 0.7, -0.1];
        let r = CycleRecord {
            q,
            ..Default::default()
        };
        let out = scene.cycle(&r, Timestamp::new(1, 0));
        // One parent per child, every parent reachable from the base.
        let parents: std::collections::HashMap<_, _> = out
            .transforms
            .transforms
            .iter()
            .map(|t| (t.child_frame_id.clone(), t))
            .collect();
        assert_eq!(
            parents.len(),
            out.transforms.transforms.len(),
            "a link with two parents"
        );
        let tip = model.frame_name(model.tip_frame()).to_string();
        let mut path = Vec::new();
        let mut link = tip.clone();
        while link != base {
            let t = parents
                .get(&link)
                .unwrap_or_else(|| panic!("{link} is not connected to the base"));
            path.push(to_transform(t));
            link = t.parent_frame_id.clone();
        }
        path.reverse();
        let composed = chain(&path.iter().collect::<Vec<_>>());
        let mut data = Data::new();
        model.forward_kinematics(&mut data, &q.into());
        let expected = model.tip_placement(&data);
        assert!(
            (composed.trans - expected.trans).norm() < 1e-9,
            "{composed:?} vs {expected:?}"
        );
        assert!((composed.rot - expected.rot).norm() < 1e-9);
    }

    #[test]
    fn the_rcm_point_lies_on_the_shaft_and_the_trocar_pose_points_along_it() {
        let model = lwr4plus();
        let mut scene = RobotScene::new(&model, LWR4PLUS_URDF, trocar_model::LWR4PLUS_BASE).unwrap();
        let q = [0.1, 0.6, 0.0, -1.1, 0.0, 0.8, 0.0];
        let mut data = Data::new();
        model.forward_kinematics(&mut data, &q.into());
        let tip = model.tip_placement(&data).trans;
        let flange = model.frame_placement(&data, model.arm_frames().unwrap().flange).trans;
        let axis = (tip - flange).normalize();
        // A trocar 5 mm off the shaft, 8 cm up from the tip.
        let off = axis.cross(&Vector3::x()).normalize() * 0.005;
        let trocar = tip - axis * 0.08 + off;
        let r = CycleRecord {
            q,
            tip_m: tip.into(),
            tip_desired_m: tip.into(),
            trocar_m: trocar.into(),
            ..Default::default()
        };
        let out = scene.cycle(&r, Timestamp::new(0, 0));
        let p = out.rcm.pose.unwrap().position.unwrap();
        let rcm = Vector3::new(p.x, p.y, p.z);
        assert!(
            ((rcm - tip).cross(&axis)).norm() < 1e-9,
            "the RCM point is off the shaft"
        );
        assert!(((rcm - trocar).norm() - 0.005).abs() < 1e-9);
        let q = out.trocar.pose.unwrap().orientation.unwrap();
        let uq = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
        assert!(
            (uq * Vector3::z() - axis).norm() < 1e-9,
            "the trocar's z is not the shaft"
        );
    }
}
