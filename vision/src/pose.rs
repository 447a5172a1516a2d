//! Board pose from a detection: T_cam_board by solvePnP, its reprojection error and covariance.
//!
//! Method: the board is planar, so `SOLVEPNP_IPPE` (Collins & Bartoli 2014: analytic, returns
//! the better of the two planar solutions) gives the initial pose; `solvePnPRefineLM` then
//! minimises the reprojection error through the full distortion model. (`estimatePoseBoard`
//! in 4.6 uses the iterative solver from a DLT/homography start, which is slower and flips more
//! easily near fronto-parallel views.) ChArUco boards use their interpolated chessboard
//! corners when at least `min_charuco_corners` are found, else the marker corners.
//!
//! Covariance: Σ_θ = σ̂² (JᵀJ)⁻¹ with J = ∂(projected points)/∂(rvec, tvec) from
//! `projectPoints` and σ̂² = Σr²/(2N − 6) (floored at `min_pixel_std_px`² — a perfect render
//! would otherwise claim zero uncertainty).
//!
//! Rejections (typed, see [`PoseError`]): fewer than `min_markers` markers, RMS reprojection
//! error above `max_reprojection_error_px`, a board point behind the camera.

use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Rotation3, SMatrix, Translation3, UnitQuaternion, Vector3};
use opencv::core::{Mat, Point2d, Point3d, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};
use trocar_shared::field_error::fail;
use trocar_shared::FieldError;

use crate::board::Board;
use crate::detect::Detection;
use crate::intrinsics::Intrinsics;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseConfig {
    pub min_markers: u32,
    pub max_reprojection_error_px: f64,
    pub min_charuco_corners: u32,
    pub min_pixel_std_px: f64,
}

impl Default for PoseConfig {
    fn default() -> Self {
        PoseConfig {
            min_markers: 3,
            max_reprojection_error_px: 2.0,
            min_charuco_corners: 6,
            min_pixel_std_px: 0.05,
        }
    }
}

impl PoseConfig {
    /// Checks ranges; the error names the field (`pose.<key>`).
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.min_markers == 0 {
            return fail("pose.min_markers", "must be >= 1");
        }
        if !(self.max_reprojection_error_px.is_finite() && self.max_reprojection_error_px > 0.0) {
            return fail("pose.max_reprojection_error_px", "must be > 0");
        }
        if !(self.min_pixel_std_px.is_finite() && self.min_pixel_std_px >= 0.0) {
            return fail("pose.min_pixel_std_px", "must be >= 0");
        }
        if self.min_charuco_corners < 4 {
            return fail("pose.min_charuco_corners", "must be >= 4");
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    #[error("board not found: {found} board markers detected, {needed} needed")]
    TooFewMarkers { found: u32, needed: u32 },
    #[error("pose rejected: RMS reprojection error {rms_px:.2} px > {limit_px:.2} px")]
    HighReprojectionError { rms_px: f64, limit_px: f64 },
    #[error("pose rejected: the board would be behind the camera")]
    BehindCamera,
    #[error("solvePnP failed: {0}")]
    Solver(String),
}

impl From<opencv::Error> for PoseError {
    fn from(e: opencv::Error) -> Self {
        PoseError::Solver(e.message)
    }
}

/// T_cam_board with quality figures.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardPose {
    /// Maps board-frame points into the camera frame.
    pub t_cam_board: Isometry3<f64>,
    pub rvec: Vector3<f64>,
    pub tvec: Vector3<f64>,
    pub markers_used: u32,
    pub points_used: u32,
    pub reprojection_rms_px: f64,
    /// Covariance of (rvec, tvec), rad² / m².
    pub covariance: Matrix6<f64>,
}

impl BoardPose {
    /// Covariance (camera frame, m²) of a board point transformed by this pose:
    /// J Σ Jᵀ with J = [∂p/∂rvec  I], ∂p/∂rvec by central differences of Rodrigues.
    pub fn point_covariance(&self, p_board: &Point3<f64>) -> Matrix3<f64> {
        let mut j = SMatrix::<f64, 3, 6>::zeros();
        let h = 1e-7;
        for k in 0..3 {
            let mut dr = Vector3::zeros();
            dr[k] = h;
            let a = Rotation3::from_scaled_axis(self.rvec + dr) * p_board.coords;
            let b = Rotation3::from_scaled_axis(self.rvec - dr) * p_board.coords;
            j.set_column(k, &((a - b) / (2.0 * h)));
        }
        j.fixed_view_mut::<3, 3>(0, 3).copy_from(&Matrix3::identity());
        j * self.covariance * j.transpose()
    }
}

/// Pose from rvec/tvec (OpenCV's Rodrigues vector = nalgebra's scaled axis).
pub fn isometry_from_rvec_tvec(rvec: &Vector3<f64>, tvec: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(*tvec), UnitQuaternion::from_scaled_axis(*rvec))
}

/// Object/image point pairs used for the pose, and how many markers they came from.
#[allow(clippy::needless_range_loop)]
pub fn correspondences(det: &Detection, board: &Board, cfg: &PoseConfig) -> (Vec<Point3<f64>>, Vec<[f64; 2]>, u32) {
    let mut obj = Vec::new();
    let mut img = Vec::new();
    let mut markers = 0;
    for (id, c) in det.ids.iter().zip(&det.corners) {
        if let Some(m) = board.marker(*id) {
            markers += 1;
            for k in 0..4 {
                obj.push(m.corners[k]);
                img.push([c[k].x as f64, c[k].y as f64]);
            }
        }
    }
    if det.charuco_ids.len() >= cfg.min_charuco_corners as usize {
        let cc = board.chessboard_corners();
        let (o, i): (Vec<_>, Vec<_>) = det
            .charuco_ids
            .iter()
            .zip(&det.charuco_corners)
            .filter_map(|(id, p)| cc.get(*id as usize).map(|q| (*q, [p.x as f64, p.y as f64])))
            .unzip();
        return (o, i, markers);
    }
    (obj, img, markers)
}

/// Estimates T_cam_board; see the module doc for method and rejections.
pub fn estimate_pose(
    det: &Detection,
    board: &Board,
    intr: &Intrinsics,
    cfg: &PoseConfig,
) -> Result<BoardPose, PoseError> {
    let (obj, img, markers) = correspondences(det, board, cfg);
    if markers < cfg.min_markers || obj.len() < 4 {
        return Err(PoseError::TooFewMarkers {
            found: markers,
            needed: cfg.min_markers,
        });
    }
    let obj_cv: Vector<Point3d> = obj.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
    let img_cv: Vector<Point2d> = img.iter().map(|p| Point2d::new(p[0], p[1])).collect();
    let k = intr.camera_matrix()?;
    let d = intr.dist_coeffs()?;
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let ok = opencv::calib3d::solve_pnp(
        &obj_cv,
        &img_cv,
        &k,
        &d,
        &mut rvec,
        &mut tvec,
        false,
        opencv::calib3d::SOLVEPNP_IPPE,
    )?;
    if !ok {
        return Err(PoseError::Solver("IPPE found no solution".into()));
    }
    let criteria = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        30,
        1e-10,
    )?;
    opencv::calib3d::solve_pnp_refine_lm(&obj_cv, &img_cv, &k, &d, &mut rvec, &mut tvec, criteria)?;
    let rv = mat3(&rvec)?;
    let tv = mat3(&tvec)?;
    let t_cam_board = isometry_from_rvec_tvec(&rv, &tv);
    if obj.iter().any(|p| (t_cam_board * p).z <= 0.0) {
        return Err(PoseError::BehindCamera);
    }
    let mut projected = Vector::<Point2d>::new();
    let mut jac = Mat::default();
    opencv::calib3d::project_points(&obj_cv, &rvec, &tvec, &k, &d, &mut projected, &mut jac, 0.0)?;
    let mut sq = 0.0;
    for (p, q) in projected.iter().zip(&img) {
        sq += (p.x - q[0]).powi(2) + (p.y - q[1]).powi(2);
    }
    let n = img.len();
    let rms = (sq / n as f64).sqrt();
    if rms.is_nan() || rms > cfg.max_reprojection_error_px {
        return Err(PoseError::HighReprojectionError {
            rms_px: rms,
            limit_px: cfg.max_reprojection_error_px,
        });
    }
    // JᵀJ over the first 6 Jacobian columns (rvec, tvec).
    let mut jtj = Matrix6::<f64>::zeros();
    for r in 0..jac.rows() {
        let row = SMatrix::<f64, 1, 6>::from_fn(|_, c| *jac.at_2d::<f64>(r, c as i32).unwrap_or(&0.0));
        jtj += row.transpose() * row;
    }
    let dof = (2 * n).saturating_sub(6).max(1) as f64;
    let sigma2 = (sq / dof).max(cfg.min_pixel_std_px.powi(2));
    let covariance = jtj.try_inverse().map(|i| i * sigma2).unwrap_or_else(Matrix6::identity);
    Ok(BoardPose {
        t_cam_board,
        rvec: rv,
        tvec: tv,
        markers_used: markers,
        points_used: n as u32,
        reprojection_rms_px: rms,
        covariance,
    })
}

fn mat3(m: &Mat) -> Result<Vector3<f64>, PoseError> {
    let mut m64 = Mat::default();
    m.convert_to(&mut m64, opencv::core::CV_64F, 1.0, 0.0)?;
    let v = m64.data_typed::<f64>()?;
    if v.len() != 3 {
        return Err(PoseError::Solver(format!(
            "expected a 3-vector, got {} values",
            v.len()
        )));
    }
    Ok(Vector3::new(v[0], v[1], v[2]))
}

/// Rotation angle between two poses, rad, and translation distance, m.
pub fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.rotation.angle(), (a.translation.vector - b.translation.vector).norm())
}
