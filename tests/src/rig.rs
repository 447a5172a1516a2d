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
use trocar_vision::config::{CameraPoseConfig, OverlayConfig, SourceConfig, VisionConfig};
use trocar_vision::dataset::View;
use trocar_vision::paths::{PathShape, TaskPathSpec};
use trocar_vision::world::WorldConfig;
use trocar_vision::BoardSpec;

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

    /// The `trocar-vision run` config for this rig, in vision's own types (paths relative to
    /// the config's folder): `toml::to_string` of it is what `trocar-vision run` loads.
    pub fn vision_config(
        &self,
        transport_file: &str,
        world_prefix: &str,
        fps: f64,
        path: &PathSpec,
        strip_every_s: f64,
    ) -> VisionConfig {
        let m = self.t_base_cam.to_homogeneous();
        let q = self.r_base_board;
        let b = &self.board;
        let array = |p: &Vector3<f64>| [p.x, p.y, p.z];
        VisionConfig {
            intrinsics: "camera.yaml".into(),
            path_republish_mm: 0.1,
            transport: Some(transport_file.into()),
            source: SourceConfig::Synthetic {
                fps,
                frames: 0,
                rest: View::new(0.4, 20.0, 30.0),
                breathing: Default::default(),
                effects: Default::default(),
                // Exact pixel area: 2 × 2 point samples put the board's edges on a ½ px grid,
                // 0.18 mm RMS of depth at the trocar where exact coverage gives 0.09.
                supersample: trocar_vision::render::EXACT_AREA,
                realtime: true,
                world: Some(WorldConfig {
                    iox_prefix: world_prefix.into(),
                    board_rotation_xyzw: [q.i, q.j, q.k, q.w],
                    wait_s: 20.0,
                }),
            },
            board: BoardSpec::Grid {
                dictionary: "DICT_5X5_100".into(),
                markers_x: b.markers_x,
                markers_y: b.markers_y,
                marker_length_m: b.marker_length_m,
                separation_m: b.separation_m,
                first_id: 0,
                margin_m: BoardSpec::DEFAULT_MARGIN_M,
            },
            trocar: trocar_vision::config::TrocarConfig {
                offset_board_m: Some(array(&self.trocar_in_board.coords)),
            },
            camera_pose: CameraPoseConfig {
                matrix: Some(std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))),
                ..Default::default()
            },
            detector: Default::default(),
            pose: Default::default(),
            filter: Default::default(),
            paths: vec![TaskPathSpec {
                origin_m: array(&self.path_origin_board.coords),
                u_axis: array(&self.path_u_board),
                v_axis: array(&self.path_v_board),
                ..TaskPathSpec::new(path.name(), path.shape())
            }],
            overlay: OverlayConfig {
                window: "off".into(),
                video: Some("overlay.avi".into()),
                strip: Some("frame_strip.png".into()),
                strip_frames: 6,
                strip_every_s,
                ..Default::default()
            },
            recording: Default::default(),
        }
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

    /// The shape in vision's `[[paths]]` (vision/src/paths.rs).
    fn shape(&self) -> PathShape {
        match self {
            PathSpec::HalfEllipse => PathShape::HalfEllipse {
                width_m: 0.06,
                height_m: 0.03,
            },
            PathSpec::Sine => PathShape::Sine {
                length_m: 0.06,
                amplitude_m: 0.015,
                periods: 1.5,
            },
            PathSpec::Triangle => PathShape::Triangle {
                base_m: 0.06,
                height_m: 0.03,
            },
        }
    }
}

/// A 640 × 480 pinhole camera (ROS camera_info YAML), no distortion.
pub const CAMERA_YAML: &str = "image_width: 640\nimage_height: 480\ncamera_name: trocar_demo\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [600, 0, 320, 0, 600, 240, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\nrectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\nprojection_matrix:\n  rows: 3\n  cols: 4\n  data: [600, 0, 320, 0, 0, 600, 240, 0, 0, 0, 1, 0]\n";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_vision_config_round_trips_through_toml_and_validates() {
        let rig = Rig::new(
            Vector3::new(-0.23, 0.49, 0.31),
            Vector3::new(-0.24, 0.47, 0.21),
            0.5,
            15.0,
        );
        for path in [PathSpec::HalfEllipse, PathSpec::Sine, PathSpec::Triangle] {
            let config = rig.vision_config("transport.toml", "p-world", 30.0, &path, 2.5);
            let text = toml::to_string(&config).unwrap();
            let back = VisionConfig::from_toml(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
            assert_eq!(back, config, "{text}");
        }
    }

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
