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
    CubePrimitive, FrameTransform, FrameTransforms, LinePrimitive, Point3, Pose, PoseInFrame, Quaternion, SceneEntity,
    SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3 as FxVector3,
};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
#[cfg(test)]
use trocar_model::spatial::Transform;
use trocar_model::{Data, FrameId, Model, SwivelFrames};
use trocar_recording::convert::{self, identity, point, rgba, vector};

/// Radius drawn for the trocar port (m): a 12 mm laparoscopic port.
const TROCAR_RADIUS_M: f64 = 0.006;
/// Side of the square drawn for the abdominal wall around the trocar (m).
const WALL_SIDE_M: f64 = 0.20;
/// The trocar's uncertainty ellipsoid spans ± this many standard deviations.
pub const ELLIPSOID_SIGMAS: f64 = 3.0;
/// Points on the drawn arc of the swivel band.
const BAND_POINTS: usize = 25;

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
    swivel: SwivelFrames,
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
    /// The force on the shaft at the RCM point that explains the robot's external joint
    /// torques (least squares, N), None where the Jacobian there is singular.
    pub wall_force_n: Option<Vector3<f64>>,
}

impl RobotScene {
    /// The scene of `model` (with its arm frames named) loaded from `urdf` below `base`. Fails,
    /// naming the link, when the URDF does not parse or a link below the base is not a frame of
    /// the model.
    pub fn new(model: &Model<7>, urdf: &str, base: &str) -> anyhow::Result<Self> {
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| anyhow::anyhow!("robot URDF: {e}"))?;
        let frames = model.arm_frames()?;
        let flange = frames.flange;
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
            swivel: frames.swivel,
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
        // Jᵀ F = τ_ext at the RCM point, F = (J Jᵀ)⁻¹ J τ_ext.
        let j = self
            .model
            .point_position_jacobian(&self.data, self.model.frame_body(self.flange), &rcm);
        let tau_ext = nalgebra::SVector::<f64, 7>::from(r.tau_ext_nm);
        let wall_force_n = (j * j.transpose()).try_inverse().map(|m| m * (j * tau_ext));
        CycleScene {
            transforms,
            tip: pose(&tip, quaternion(&tip_pose.rot)),
            tip_desired: pose(&desired, desired_axis),
            trocar: pose(&trocar, along_shaft),
            rcm: pose(&rcm, along_shaft),
            scene,
            wall_force_n,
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
        let mut entities = vec![shaft, port, wall, self.swivel_band(r, &entity)];
        if r.trocar_std_m.iter().any(|s| *s > 0.0) {
            // The wire carries the diagonal of vision's covariance: an axis-aligned ellipsoid
            // in the base frame (vision's own recording draws the full covariance).
            entities.push(SceneEntity {
                spheres: vec![SpherePrimitive {
                    pose: Some(at(trocar, identity())),
                    size: Some(vector(&(Vector3::from(r.trocar_std_m) * 2.0 * ELLIPSOID_SIGMAS))),
                    color: Some(rgba(0.2, 0.6, 1.0, 0.3)),
                }],
                ..entity("trocar_uncertainty")
            });
        }
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }

    /// The swivel band as the elbow's arc: the elbow circles the shoulder → wrist axis as ψ
    /// changes (002 Fig. 2), so ψ' ∈ [min, max] puts it at C + R(û, ψ' − ψ)(E − C), C the
    /// axis point nearest the elbow. Green while ψ is inside the band, red outside; a spoke
    /// from C to the elbow shows where ψ is. (After `forward_kinematics` for this cycle.)
    fn swivel_band(&self, r: &CycleRecord, entity: &dyn Fn(&str) -> SceneEntity) -> SceneEntity {
        let position = |f: FrameId| self.model.frame_position(&self.data, f);
        let (s, e, w) = (
            position(self.swivel.shoulder),
            position(self.swivel.elbow),
            position(self.swivel.wrist),
        );
        let Some(u) = (w - s).try_normalize(1e-9) else {
            return entity("swivel_band");
        };
        let c = s + u * (e - s).dot(&u);
        let spoke = e - c;
        let [min, max] = r.swivel_band_rad;
        let arc: Vec<Point3> = (0..BAND_POINTS)
            .map(|k| {
                let psi = min + (max - min) * k as f64 / (BAND_POINTS - 1) as f64;
                let turn = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_unchecked(u), psi - r.swivel_rad);
                point(&(c + turn * spoke))
            })
            .collect();
        let inside = (min..=max).contains(&r.swivel_rad);
        let colour = if inside {
            rgba(0.2, 0.9, 0.3, 0.9)
        } else {
            rgba(1.0, 0.2, 0.2, 0.9)
        };
        let origin = Pose {
            position: Some(vector(&Vector3::zeros())),
            orientation: Some(identity()),
        };
        SceneEntity {
            lines: vec![
                LinePrimitive {
                    r#type: 0,
                    thickness: 0.004,
                    points: arc,
                    color: Some(colour),
                    pose: Some(origin),
                    ..Default::default()
                },
                LinePrimitive {
                    r#type: 2,
                    thickness: 0.002,
                    points: vec![point(&s), point(&w), point(&c), point(&e)],
                    color: Some(rgba(0.9, 0.9, 0.9, 0.6)),
                    pose: Some(origin),
                    ..Default::default()
                },
            ],
            ..entity("swivel_band")
        }
    }
}

/// A rotation whose z axis is `axis` (unit).
fn z_towards(axis: &Vector3<f64>) -> Quaternion {
    let q = UnitQuaternion::rotation_between(&Vector3::z(), axis)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
    convert::quaternion(&q)
}

fn quaternion(rot: &Matrix3<f64>) -> Quaternion {
    convert::quaternion(&UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(*rot),
    ))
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

    /// The arm at `q`: its model, a scene, the kinematics, the tip and the flange position.
    struct Posed {
        model: trocar_model::Model<7>,
        scene: RobotScene,
        data: Data<7>,
        tip: Vector3<f64>,
        flange: Vector3<f64>,
    }

    fn posed(q: [f64; 7]) -> Posed {
        let model = lwr4plus();
        let scene = RobotScene::new(&model, LWR4PLUS_URDF, trocar_model::LWR4PLUS_BASE).unwrap();
        let mut data = Data::new();
        model.forward_kinematics(&mut data, &q.into());
        let tip = model.tip_placement(&data).trans;
        let flange = model.frame_placement(&data, model.arm_frames().unwrap().flange).trans;
        Posed {
            model,
            scene,
            data,
            tip,
            flange,
        }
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
        let q = [0.1, 0.6, 0.0, -1.1, 0.0, 0.8, 0.0];
        let Posed {
            mut scene, tip, flange, ..
        } = posed(q);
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

    #[test]
    fn the_swivel_band_arc_passes_through_the_elbow_at_psi_and_the_ellipsoid_spans_three_sigma() {
        let q = [0.2, 0.7, 0.3, -1.3, 0.1, 0.6, 0.0];
        let Posed {
            model, mut scene, data, ..
        } = posed(q);
        let frames = model.arm_frames().unwrap().swivel;
        let psi = model.swivel(&data, &frames).angle;
        let elbow = model.frame_position(&data, frames.elbow);
        let r = CycleRecord {
            q,
            swivel_rad: psi,
            swivel_band_rad: [psi - 0.35, psi + 0.35],
            trocar_std_m: [0.001, 0.002, 0.0005],
            ..Default::default()
        };
        let out = scene.cycle(&r, Timestamp::new(0, 0));
        let band = out.scene.entities.iter().find(|e| e.id == "swivel_band").unwrap();
        let arc = &band.lines[0].points;
        assert_eq!(arc.len(), BAND_POINTS);
        let middle = &arc[BAND_POINTS / 2];
        let d = (Vector3::new(middle.x, middle.y, middle.z) - elbow).norm();
        assert!(d < 1e-9, "the arc's middle is {d} m from the elbow");
        // Inside the band: green.
        assert!(band.lines[0].color.as_ref().unwrap().g > 0.5);
        let ellipsoid = out
            .scene
            .entities
            .iter()
            .find(|e| e.id == "trocar_uncertainty")
            .unwrap();
        let size = ellipsoid.spheres[0].size.as_ref().unwrap();
        assert!((size.y - 0.002 * 2.0 * ELLIPSOID_SIGMAS).abs() < 1e-12);
        // Outside the band: red.
        let out = scene.cycle(
            &CycleRecord {
                swivel_band_rad: [psi + 0.1, psi + 0.4],
                ..r
            },
            Timestamp::new(0, 0),
        );
        let band = out.scene.entities.iter().find(|e| e.id == "swivel_band").unwrap();
        assert!(band.lines[0].color.as_ref().unwrap().r > 0.5);
    }

    #[test]
    fn the_wall_force_estimate_recovers_a_force_applied_at_the_rcm_point() {
        let q = [0.1, 0.6, 0.0, -1.1, 0.0, 0.8, 0.0];
        let Posed {
            model,
            mut scene,
            data,
            tip,
            flange,
        } = posed(q);
        let flange_frame = model.arm_frames().unwrap().flange;
        // The trocar on the shaft, 8 cm up from the tip: the RCM point is the trocar itself.
        let trocar = tip - (tip - flange).normalize() * 0.08;
        // 4 N sideways from the wall, across the shaft.
        let force = (tip - flange).normalize().cross(&Vector3::z()).normalize() * 4.0;
        let j = model.point_position_jacobian(&data, model.frame_body(flange_frame), &trocar);
        let tau_ext = j.transpose() * force;
        let r = CycleRecord {
            q,
            tip_m: tip.into(),
            tip_desired_m: tip.into(),
            trocar_m: trocar.into(),
            tau_ext_nm: tau_ext.into(),
            ..Default::default()
        };
        let f = scene.cycle(&r, Timestamp::new(0, 0)).wall_force_n.unwrap();
        assert!((f - force).norm() < 1e-6, "{f} vs {force}");
    }
}
