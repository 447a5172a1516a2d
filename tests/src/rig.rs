//! The simulated operating room of the pipeline demo: where the ArUco board lies on the patient,
//! where the camera hangs, and where the AR task path is drawn, all derived from the scenario so
//! that the vision service's frame chain is exactly the simulated world's (a lab gets T_base_cam
//! from the hand-eye calibration instead, docs/calibration.md).
//!
//! - The board (5 × 7 markers of 30 mm, DICT_5X5_100) lies face-up on the abdominal wall:
//!   R_base_board = diag(1, −1, −1) (OpenCV 4.6 board frame: +z points into the board), with the
//!   trocar 40 mm beyond its far edge, in its plane, so the board translates with the breathing
//!   trocar.
//! - The camera looks down at the midpoint between the board's centre and the trocar from
//!   `camera_distance_m`, tilted by `camera_tilt_deg` about the board's x axis.
//! - The task path (002's half ellipse) lies in a horizontal plane at the depth of the tool tip,
//!   starting at the tip of the arm's initial pose: the operator starts on the path.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// The board's layout (what vision's `[board]` says).
#[derive(Clone, Copy, Debug)]
pub struct BoardLayout {
    pub markers_x: u32,
    pub markers_y: u32,
    pub marker_length_m: f64,
    pub separation_m: f64,
}

impl BoardLayout {
    pub const DEMO: BoardLayout = BoardLayout {
        markers_x: 5,
        markers_y: 7,
        marker_length_m: 0.03,
        separation_m: 0.006,
    };

    /// Width and height of the marker grid, m.
    pub fn extent_m(&self) -> (f64, f64) {
        let side = |n: u32| f64::from(n) * self.marker_length_m + f64::from(n - 1) * self.separation_m;
        (side(self.markers_x), side(self.markers_y))
    }
}

#[derive(Clone, Debug)]
pub struct Rig {
    pub board: BoardLayout,
    pub r_base_board: UnitQuaternion<f64>,
    /// The trocar in the board frame.
    pub trocar_in_board: Point3<f64>,
    pub t_base_cam: Isometry3<f64>,
    /// Path plane origin and axes in the board frame.
    pub path_origin_board: Point3<f64>,
    pub path_u_board: Vector3<f64>,
    pub path_v_board: Vector3<f64>,
}

impl Rig {
    /// The rig for a trocar at `trocar_base` and a tool tip starting at `tip_base`.
    pub fn new(
        trocar_base: Vector3<f64>,
        tip_base: Vector3<f64>,
        camera_distance_m: f64,
        camera_tilt_deg: f64,
    ) -> Self {
        let board = BoardLayout::DEMO;
        let (w, h) = board.extent_m();
        let r_base_board = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
            Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)),
        ));
        let trocar_in_board = Point3::new(w / 2.0, h + 0.04, 0.0);
        let t_base_board = Isometry3::from_parts(
            Translation3::from(trocar_base - r_base_board * trocar_in_board.coords),
            r_base_board,
        );
        // T_cam_board: the aim point on the optical axis at `distance`, the camera tilted about x.
        let aim = Point3::new(w / 2.0, (h / 2.0 + trocar_in_board.y) / 2.0, 0.0);
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), camera_tilt_deg.to_radians());
        let t_cam_board = Isometry3::from_parts(Translation3::new(0.0, 0.0, camera_distance_m), tilt)
            * Translation3::from(-aim.coords);
        let t_base_cam = t_base_board * t_cam_board.inverse();
        let path_origin_board = t_base_board.inverse() * Point3::from(tip_base);
        Rig {
            board,
            r_base_board,
            trocar_in_board,
            t_base_cam,
            path_origin_board,
            // Base x and base y, expressed in the board frame (x and −y).
            path_u_board: Vector3::x(),
            path_v_board: -Vector3::y(),
        }
    }

    /// The `trocar-vision run` config for this rig (paths relative to the config's folder).
    #[allow(clippy::too_many_arguments)]
    pub fn vision_toml(
        &self,
        transport_file: &str,
        world_prefix: &str,
        fps: f64,
        path: &PathSpec,
        strip_every_s: f64,
    ) -> String {
        let m = self.t_base_cam.to_homogeneous();
        let row = |i: usize| {
            format!(
                "[{:.12}, {:.12}, {:.12}, {:.12}]",
                m[(i, 0)],
                m[(i, 1)],
                m[(i, 2)],
                m[(i, 3)]
            )
        };
        let q = self.r_base_board;
        let v = |p: &Vector3<f64>| format!("[{:.9}, {:.9}, {:.9}]", p.x, p.y, p.z);
        let b = &self.board;
        format!(
            r#"# Written by `trocar-demo`: the simulated camera of the pipeline (tests/src/rig.rs).
intrinsics = "camera.yaml"
transport = "{transport_file}"
path_republish_mm = 0.1

[source]
kind = "synthetic"
fps = {fps}
supersample = 2

[source.world]
iox_prefix = "{world_prefix}"
board_rotation_xyzw = [{qx:.12}, {qy:.12}, {qz:.12}, {qw:.12}]
wait_s = 20.0

[board]
kind = "grid"
dictionary = "DICT_5X5_100"
markers_x = {mx}
markers_y = {my}
marker_length_m = {ml}
separation_m = {sep}

[trocar]
offset_board_m = {trocar}

[camera_pose]
matrix = [{r0}, {r1}, {r2}, {r3}]

[[paths]]
name = "{name}"
{shape}
origin_m = {origin}
u_axis = {u}
v_axis = {vv}

[overlay]
window = "off"
video = "overlay.avi"
strip = "frame_strip.png"
strip_frames = 6
strip_every_s = {strip_every_s}
"#,
            qx = q.i,
            qy = q.j,
            qz = q.k,
            qw = q.w,
            mx = b.markers_x,
            my = b.markers_y,
            ml = b.marker_length_m,
            sep = b.separation_m,
            trocar = v(&self.trocar_in_board.coords),
            r0 = row(0),
            r1 = row(1),
            r2 = row(2),
            r3 = row(3),
            name = path.name(),
            shape = path.toml(),
            origin = v(&self.path_origin_board.coords),
            u = v(&self.path_u_board),
            vv = v(&self.path_v_board),
        )
    }
}

/// The AR task path of the demo: one of 002's three teleoperation tasks (Sec. IV, Fig. 8), at
/// 60 × 30 mm so the tool stays well inside the abdomen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PathSpec {
    HalfEllipse,
    Sine,
    Triangle,
}

impl PathSpec {
    pub fn name(&self) -> &'static str {
        match self {
            PathSpec::HalfEllipse => "half_ellipse",
            PathSpec::Sine => "sine",
            PathSpec::Triangle => "triangle",
        }
    }

    /// The shape's keys in vision's `[[paths]]` (vision/src/paths.rs).
    fn toml(&self) -> &'static str {
        match self {
            PathSpec::HalfEllipse => "shape = \"half_ellipse\"\nwidth_m = 0.06\nheight_m = 0.03",
            PathSpec::Sine => "shape = \"sine\"\nlength_m = 0.06\namplitude_m = 0.015\nperiods = 1.5",
            PathSpec::Triangle => "shape = \"triangle\"\nbase_m = 0.06\nheight_m = 0.03",
        }
    }
}

/// A 640 × 480 pinhole camera (ROS camera_info YAML), no distortion.
pub const CAMERA_YAML: &str = "image_width: 640\nimage_height: 480\ncamera_name: trocar_demo\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [600, 0, 320, 0, 600, 240, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\nrectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\nprojection_matrix:\n  rows: 3\n  cols: 4\n  data: [600, 0, 320, 0, 0, 600, 240, 0, 0, 0, 1, 0]\n";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chain_maps_the_board_trocar_onto_the_world_trocar() {
        let trocar = Vector3::new(-0.23, 0.49, 0.31);
        let tip = Vector3::new(-0.24, 0.47, 0.21);
        let rig = Rig::new(trocar, tip, 0.5, 15.0);
        let t_base_board = Isometry3::from_parts(
            Translation3::from(trocar - rig.r_base_board * rig.trocar_in_board.coords),
            rig.r_base_board,
        );
        assert!((t_base_board * rig.trocar_in_board - Point3::from(trocar)).norm() < 1e-12);
        // The path starts at the tip.
        assert!((t_base_board * rig.path_origin_board - Point3::from(tip)).norm() < 1e-12);
        // The camera is above the board looking down (optical axis ≈ −z of the base), 0.5 m away.
        let axis = rig.t_base_cam.rotation * Vector3::z();
        assert!(axis.z < -0.9, "optical axis {axis}");
        let aim = t_base_board * Point3::new(0.087, 0.2, 0.0);
        assert!(((rig.t_base_cam.translation.vector - aim.coords).norm() - 0.5).abs() < 0.02);
        // The path axes are horizontal in the base frame.
        assert!((rig.r_base_board * rig.path_u_board - Vector3::x()).norm() < 1e-12);
        assert!((rig.r_base_board * rig.path_v_board - Vector3::y()).norm() < 1e-12);
    }
}
