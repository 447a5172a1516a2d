//! Rendered image sets with exact ground truth (what `trocar-vision render` writes and the
//! accuracy tests, the sweep and the Python cross-check read).
//!
//! Folder layout: `frame_NNNNN.png`, `ground_truth.json` ([`GroundTruth`]), `intrinsics.yaml`
//! (ROS camera_info), `board.toml` ([`BoardSpec`]).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix4, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::board::{Board, BoardSpec};
use crate::intrinsics::Intrinsics;
use crate::phantom::Breathing;
use crate::render::{Effects, Renderer};

/// The 1280 × 720 camera of the accuracy goal: f = 900 px (≈ 70° horizontal field of view,
/// a typical HD webcam) with moderate barrel distortion.
pub fn camera_720p() -> Intrinsics {
    Intrinsics {
        dist: [-0.08, 0.03, 0.0005, -0.0003, 0.0, 0.0, 0.0, 0.0],
        ..Intrinsics::pinhole(1280, 720, 900.0)
    }
}

/// 1920 × 1080 with the same field of view.
pub fn camera_1080p() -> Intrinsics {
    Intrinsics {
        dist: camera_720p().dist,
        ..Intrinsics::pinhole(1920, 1080, 1350.0)
    }
}

/// Default trocar offset: 4 cm below the board's lower edge, centred (board frame, +y down).
pub fn default_trocar_in_board(board: &Board) -> Point3<f64> {
    let (w, h) = board.extent_m();
    Point3::new(w / 2.0, h + 0.04, 0.0)
}

/// A view of the board: its centre `distance_m` in front of the camera (on the optical axis,
/// shifted by `offset_m`), tilted by `tilt_rad` about an in-plane axis at azimuth
/// `tilt_axis_rad`, rolled by `roll_rad` about the board normal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct View {
    pub distance_m: f64,
    pub tilt_rad: f64,
    pub tilt_axis_rad: f64,
    pub roll_rad: f64,
    pub offset_m: [f64; 2],
}

impl View {
    pub fn new(distance_m: f64, tilt_deg: f64, tilt_axis_deg: f64) -> Self {
        View {
            distance_m,
            tilt_rad: tilt_deg.to_radians(),
            tilt_axis_rad: tilt_axis_deg.to_radians(),
            roll_rad: 0.0,
            offset_m: [0.0, 0.0],
        }
    }

    /// T_cam_board for `board`.
    pub fn pose(&self, board: &Board) -> Isometry3<f64> {
        let c = board.centre_m();
        let axis = Unit::new_normalize(Vector3::new(self.tilt_axis_rad.cos(), self.tilt_axis_rad.sin(), 0.0));
        let rot = UnitQuaternion::from_axis_angle(&axis, self.tilt_rad)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.roll_rad);
        Isometry3::from_parts(
            Translation3::new(self.offset_m[0], self.offset_m[1], self.distance_m),
            rot,
        ) * Translation3::new(-c.x, -c.y, 0.0)
    }
}

/// One rendered frame's truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthFrame {
    pub file: String,
    pub time_s: f64,
    /// Row-major 4 × 4 T_cam_board.
    pub t_cam_board: [[f64; 4]; 4],
    pub trocar_cam_m: [f64; 3],
    pub trocar_velocity_cam_mps: [f64; 3],
    pub view: Option<View>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    pub trocar_in_board_m: [f64; 3],
    pub frames: Vec<GroundTruthFrame>,
}

pub fn matrix_rows(t: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = t.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// Row-major 4 × 4 → isometry (the rotation is re-orthonormalised).
pub fn isometry_from_rows(m: &[[f64; 4]; 4]) -> Isometry3<f64> {
    let h = Matrix4::from_fn(|r, c| m[r][c]);
    let rot = nalgebra::Rotation3::from_matrix(&h.fixed_view::<3, 3>(0, 0).into_owned());
    Isometry3::from_parts(
        Translation3::new(h[(0, 3)], h[(1, 3)], h[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// What to render.
pub enum Sequence<'a> {
    /// One image per view.
    Views(&'a [View]),
    /// A breathing phantom around `rest`, `frames` images at `fps`.
    Breathing {
        rest: View,
        breathing: Breathing,
        fps: f64,
        frames: usize,
    },
}

/// Renders `seq` into `dir` (created); `effects(i)` gives each frame's degradations.
pub fn write_dataset(
    dir: &Path,
    intr: &Intrinsics,
    spec: &BoardSpec,
    trocar_in_board: Option<Point3<f64>>,
    seq: Sequence<'_>,
    supersample: usize,
    effects: &dyn Fn(usize) -> Effects,
) -> anyhow::Result<GroundTruth> {
    std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    let board = Board::new(spec)?;
    let trocar = trocar_in_board.unwrap_or_else(|| default_trocar_in_board(&board));
    let renderer = Renderer::new(intr.clone(), board.texture(None)?, supersample);
    type Posed = (f64, Isometry3<f64>, Vector3<f64>, Option<View>);
    let poses: Vec<Posed> = match seq {
        Sequence::Views(v) => v
            .iter()
            .map(|v| (0.0, v.pose(&board), Vector3::zeros(), Some(*v)))
            .collect(),
        Sequence::Breathing {
            rest,
            breathing,
            fps,
            frames,
        } => {
            let r = rest.pose(&board);
            (0..frames)
                .map(|i| {
                    let t = i as f64 / fps;
                    (t, breathing.pose_at(&r, t), breathing.velocity_cam(&r, t), Some(rest))
                })
                .collect()
        }
    };
    let mut frames = Vec::with_capacity(poses.len());
    for (i, (t, pose, vel, view)) in poses.into_iter().enumerate() {
        let img = renderer.render(&pose, &effects(i))?;
        let file = format!("frame_{i:05}.png");
        let path: PathBuf = dir.join(&file);
        if !opencv::imgcodecs::imwrite_def(&path, &img)? {
            anyhow::bail!("cannot write {}", path.display());
        }
        frames.push(GroundTruthFrame {
            file,
            time_s: t,
            t_cam_board: matrix_rows(&pose),
            trocar_cam_m: (pose * trocar).coords.into(),
            trocar_velocity_cam_mps: vel.into(),
            view,
        });
    }
    let gt = GroundTruth {
        trocar_in_board_m: trocar.coords.into(),
        frames,
    };
    std::fs::write(dir.join("ground_truth.json"), serde_json::to_string_pretty(&gt)?)?;
    std::fs::write(dir.join("intrinsics.yaml"), intr.to_ros_yaml("synthetic"))?;
    std::fs::write(dir.join("board.toml"), spec.to_toml())?;
    Ok(gt)
}

/// The accuracy-sweep grid: distances × tilts × tilt axes.
pub fn sweep_views(distances_m: &[f64], tilts_deg: &[f64], axes_deg: &[f64]) -> Vec<View> {
    let mut v = Vec::new();
    for &d in distances_m {
        for &t in tilts_deg {
            for &a in axes_deg {
                let mut view = View::new(d, t, a);
                // A small roll so no marker edge is exactly pixel-aligned.
                view.roll_rad = 3f64.to_radians();
                v.push(view);
                if t == 0.0 {
                    break;
                }
            }
        }
    }
    v
}

/// Percentile (nearest-rank on the sorted copy) of `v`, p in 0..=100.
pub fn percentile(v: &[f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let k = ((p / 100.0) * (s.len() - 1) as f64).round() as usize;
    s[k.min(s.len() - 1)]
}
