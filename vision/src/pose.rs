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
//! `projectPoints` and σ̂² = κ · Σr²/(2N − 6) (the residual term floored at
//! `min_pixel_std_px`² — a perfect render would otherwise claim zero uncertainty). κ =
//! `covariance_inflation` = 3 is measured, not assumed: over 231 rendered views (0.2–0.8 m,
//! tilt to 58°) the trocar's NEES had mean 9.1 with κ = 1, i.e. the errors were 3× the
//! residual-based variance — the corner errors are not independent: the four corners of a
//! marker share its blur, threshold and cornerSubPix bias (the residuals see only their
//! differences), so the board carries fewer independent measurements than 2N. With κ = 3 the
//! mean NEES is ≈ 3 at every distance (docs/vision.md, "Uncertainty").
//!
//! Consistency: a marker seen in part (an instrument across it, a glare on a corner) can be
//! decoded with a corner on the occluder's edge; one such marker among few pulls the whole
//! pose (the trocar, 4 cm beyond the board, by millimetres) while the board's RMS stays under
//! its limit. So after each fit the marker with the largest RMS reprojection error is dropped
//! and the pose refitted while it exceeds max(`max_marker_reprojection_error_px`,
//! [`MARKER_OUTLIER_RATIO`] × the median marker's) — and the pose is rejected when that would
//! leave fewer than `min_markers`.
//!
//! Refinement ([`crate::refine`], on by default, `[pose.refine]`): the corner pose is the
//! start of an edge-based alignment of the kept markers' cell edges to the image
//! ([`estimate_refined_pose`]); its covariance replaces the corner one, and a refinement that
//! fails keeps the corner pose and says why ([`BoardPose::refinement`]).
//!
//! Rejections (typed, see [`PoseError`]): fewer than `min_markers` markers, markers that do not
//! agree on one pose, RMS reprojection error above `max_reprojection_error_px`, a board point
//! behind the camera; and, for the point of interest, √trace Σ above `max_point_std_m`
//! ([`BoardPose::checked_point_covariance`]).

use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, Rotation3, SMatrix, Translation3, UnitQuaternion, Vector3};
use opencv::core::{Mat, Point2d, Point3d, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};
use trocar_shared::field_error::fail;
use trocar_shared::FieldError;

use crate::board::Board;
use crate::detect::Detection;
use crate::intrinsics::Intrinsics;
use crate::refine::{PosePrior, RefineConfig, Refinement, Refiner};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseConfig {
    pub min_markers: u32,
    pub max_reprojection_error_px: f64,
    pub min_charuco_corners: u32,
    pub min_pixel_std_px: f64,
    /// A marker (or ChArUco corner) whose RMS reprojection error exceeds this (and
    /// [`MARKER_OUTLIER_RATIO`] × the median's) is dropped and the pose refitted, px.
    pub max_marker_reprojection_error_px: f64,
    /// Measured inflation κ of σ̂²(JᵀJ)⁻¹ (see the module doc and docs/vision.md, NEES).
    pub covariance_inflation: f64,
    /// A pose whose point of interest (the trocar) has √trace Σ above this is rejected
    /// ([`PoseError::TooUncertain`]), m.
    pub max_point_std_m: f64,
    /// Edge refinement after PnP (`[pose.refine]`).
    pub refine: RefineConfig,
}

impl Default for PoseConfig {
    fn default() -> Self {
        PoseConfig {
            min_markers: 3,
            max_reprojection_error_px: 2.0,
            min_charuco_corners: 6,
            min_pixel_std_px: 0.05,
            max_marker_reprojection_error_px: 1.0,
            covariance_inflation: 3.0,
            max_point_std_m: 1.5e-3,
            refine: RefineConfig::default(),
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
        if !(self.max_marker_reprojection_error_px.is_finite() && self.max_marker_reprojection_error_px > 0.0) {
            return fail("pose.max_marker_reprojection_error_px", "must be > 0");
        }
        if !(self.covariance_inflation.is_finite() && self.covariance_inflation >= 1.0) {
            return fail("pose.covariance_inflation", "must be >= 1");
        }
        if self.max_point_std_m.is_nan() || self.max_point_std_m <= 0.0 {
            return fail("pose.max_point_std_m", "must be > 0");
        }
        if self.min_charuco_corners < 4 {
            return fail("pose.min_charuco_corners", "must be >= 4");
        }
        self.refine.validate()
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    #[error("board not found: {found} board markers detected, {needed} needed")]
    TooFewMarkers { found: u32, needed: u32 },
    #[error("pose rejected: RMS reprojection error {rms_px:.2} px > {limit_px:.2} px")]
    HighReprojectionError { rms_px: f64, limit_px: f64 },
    #[error(
        "pose rejected: markers disagree: the worst has {worst_px:.2} px RMS reprojection error > {limit_px:.2} px with only {left} left"
    )]
    InconsistentMarkers { worst_px: f64, limit_px: f64, left: u32 },
    #[error("pose rejected: trocar uncertainty {std_mm:.2} mm (√trace Σ) > {limit_mm:.2} mm")]
    TooUncertain { std_mm: f64, limit_mm: f64 },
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
    /// Markers dropped as inconsistent with the others' pose (see [`PoseError::InconsistentMarkers`]).
    pub markers_rejected: u32,
    pub points_used: u32,
    pub reprojection_rms_px: f64,
    /// Covariance of (rvec, tvec), rad² / m² (the refinement's when it refined).
    pub covariance: Matrix6<f64>,
    /// Whether the edge refinement ran and what it did; `reprojection_rms_px` stays the
    /// corner fit's.
    pub refinement: Refinement,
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

impl BoardPose {
    /// [`BoardPose::point_covariance`] of `p_board` (the trocar), or
    /// [`PoseError::TooUncertain`] when √trace Σ exceeds `cfg.max_point_std_m`: few markers
    /// bunched in one corner of the board (the rest lost to blur or occlusion) leave a pose
    /// whose small bias becomes millimetres at the trocar.
    pub fn checked_point_covariance(&self, p_board: &Point3<f64>, cfg: &PoseConfig) -> Result<Matrix3<f64>, PoseError> {
        let cov = self.point_covariance(p_board);
        let std = cov.trace().max(0.0).sqrt();
        if std.is_nan() || std > cfg.max_point_std_m {
            return Err(PoseError::TooUncertain {
                std_mm: std * 1e3,
                limit_mm: cfg.max_point_std_m * 1e3,
            });
        }
        Ok(cov)
    }
}

/// The pose the service acts on: the corner pose, its covariance of `p_board` (the trocar)
/// checked by [`BoardPose::checked_point_covariance`], then the edge refinement on `image`
/// (when enabled), whose covariance of `p_board` is returned. The σ limit is applied to the
/// *corner* pose on purpose: few markers bunched in one corner under heavy blur give a corner
/// pose millimetres off whose refinement stays near it with a small, edge-based covariance
/// (the robustness test's 8 px motion-blur scene: 7 mm off, accepted when the check used the
/// refined covariance). The robustness sweep measures this same acceptance.
pub fn estimate_checked_pose(
    image: &Mat,
    det: &Detection,
    board: &Board,
    intr: &Intrinsics,
    cfg: &PoseConfig,
    refiner: &mut Refiner,
    p_board: &Point3<f64>,
) -> Result<(BoardPose, Matrix3<f64>), PoseError> {
    let (pose, kept) = corner_pose(det, board, intr, cfg)?;
    let corner_cov = pose.checked_point_covariance(p_board, cfg)?;
    let pose = refine_pose(image, pose, &kept, intr, cfg, refiner);
    let cov = match pose.refinement {
        Refinement::Refined { .. } => pose.point_covariance(p_board),
        _ => corner_cov,
    };
    Ok((pose, cov))
}

/// Pose from rvec/tvec (OpenCV's Rodrigues vector = nalgebra's scaled axis).
pub fn isometry_from_rvec_tvec(rvec: &Vector3<f64>, tvec: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(*tvec), UnitQuaternion::from_scaled_axis(*rvec))
}

/// Object/image point pairs used for the pose, each with the index of the group it came from
/// (a marker's four corners, or one ChArUco corner), and how many markers were matched.
pub struct Correspondences {
    pub obj: Vec<Point3<f64>>,
    pub img: Vec<[f64; 2]>,
    pub group: Vec<usize>,
    pub groups: usize,
    pub markers: u32,
    /// Ids of the matched markers, in group order for a GridBoard.
    pub marker_ids: Vec<i32>,
}

#[allow(clippy::needless_range_loop)]
pub fn correspondences(det: &Detection, board: &Board, cfg: &PoseConfig) -> Correspondences {
    let mut c = Correspondences {
        obj: Vec::new(),
        img: Vec::new(),
        group: Vec::new(),
        groups: 0,
        markers: 0,
        marker_ids: Vec::new(),
    };
    for (id, q) in det.ids.iter().zip(&det.corners) {
        if let Some(m) = board.marker(*id) {
            for k in 0..4 {
                c.obj.push(m.corners[k]);
                c.img.push([q[k].x as f64, q[k].y as f64]);
                c.group.push(c.groups);
            }
            c.groups += 1;
            c.marker_ids.push(*id);
        }
    }
    c.markers = c.groups as u32;
    if det.charuco_ids.len() >= cfg.min_charuco_corners as usize {
        let cc = board.chessboard_corners();
        let (o, i): (Vec<_>, Vec<_>) = det
            .charuco_ids
            .iter()
            .zip(&det.charuco_corners)
            .filter_map(|(id, p)| cc.get(*id as usize).map(|q| (*q, [p.x as f64, p.y as f64])))
            .unzip();
        c.groups = o.len();
        c.group = (0..o.len()).collect();
        (c.obj, c.img) = (o, i);
    }
    c
}

/// One PnP solution on a set of correspondences: the pose, the squared residual per point and
/// the projection Jacobian.
struct Fit {
    rvec: Mat,
    tvec: Mat,
    residual2: Vec<f64>,
    jac: Mat,
}

fn fit(obj: &[Point3<f64>], img: &[[f64; 2]], k: &Mat, d: &Mat) -> Result<Fit, PoseError> {
    let obj_cv: Vector<Point3d> = obj.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
    let img_cv: Vector<Point2d> = img.iter().map(|p| Point2d::new(p[0], p[1])).collect();
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let ok = opencv::calib3d::solve_pnp(
        &obj_cv,
        &img_cv,
        k,
        d,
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
    opencv::calib3d::solve_pnp_refine_lm(&obj_cv, &img_cv, k, d, &mut rvec, &mut tvec, criteria)?;
    let mut projected = Vector::<Point2d>::new();
    let mut jac = Mat::default();
    opencv::calib3d::project_points(&obj_cv, &rvec, &tvec, k, d, &mut projected, &mut jac, 0.0)?;
    let residual2 = projected
        .iter()
        .zip(img)
        .map(|(p, q)| (p.x - q[0]).powi(2) + (p.y - q[1]).powi(2))
        .collect();
    Ok(Fit {
        rvec,
        tvec,
        residual2,
        jac,
    })
}

/// RMS reprojection error per group (NaN for a group with no point).
fn group_rms(group: &[usize], groups: usize, residual2: &[f64]) -> Vec<f64> {
    let mut sum = vec![0.0; groups];
    let mut n = vec![0usize; groups];
    for (&g, r) in group.iter().zip(residual2) {
        sum[g] += r;
        n[g] += 1;
    }
    sum.iter().zip(&n).map(|(s, &n)| (s / n as f64).sqrt()).collect()
}

/// Estimates T_cam_board from the corners alone (IPPE + LM, no image: the calibration tools
/// and the comparisons use it); see the module doc for method and rejections.
pub fn estimate_pose(
    det: &Detection,
    board: &Board,
    intr: &Intrinsics,
    cfg: &PoseConfig,
) -> Result<BoardPose, PoseError> {
    corner_pose(det, board, intr, cfg).map(|(p, _)| p)
}

/// [`estimate_pose`], then — when `cfg.refine.enabled` — the edge refinement on `image` over
/// the markers the corner fit kept ([`Refiner::refine`]). A refinement that fails leaves the
/// corner pose with [`Refinement::FellBack`].
pub fn estimate_refined_pose(
    image: &Mat,
    det: &Detection,
    board: &Board,
    intr: &Intrinsics,
    cfg: &PoseConfig,
    refiner: &mut Refiner,
) -> Result<BoardPose, PoseError> {
    let (pose, kept) = corner_pose(det, board, intr, cfg)?;
    Ok(refine_pose(image, pose, &kept, intr, cfg, refiner))
}

/// The edge refinement of a corner pose over the markers `kept` (when `cfg.refine.enabled`).
fn refine_pose(
    image: &Mat,
    mut pose: BoardPose,
    kept: &[i32],
    intr: &Intrinsics,
    cfg: &PoseConfig,
    refiner: &mut Refiner,
) -> BoardPose {
    if !cfg.refine.enabled {
        return pose;
    }
    // The per-coordinate pixel variance the corner covariance assumed (see `corner_pose`).
    let n = pose.points_used as f64;
    let corner_sigma2 = cfg.covariance_inflation
        * (pose.reprojection_rms_px.powi(2) * n / (2.0 * n - 6.0).max(1.0)).max(cfg.min_pixel_std_px.powi(2));
    let start = PosePrior::from_corner_fit(pose.rvec, pose.tvec, pose.covariance, corner_sigma2, &cfg.refine);
    match refiner.refine(image, kept, intr, &start, &cfg.refine) {
        Ok(r) => {
            pose.rvec = r.rvec;
            pose.tvec = r.tvec;
            pose.t_cam_board = isometry_from_rvec_tvec(&r.rvec, &r.tvec);
            pose.covariance = r.covariance;
            pose.refinement = r.refinement;
        }
        Err(why) => pose.refinement = Refinement::FellBack(why),
    }
    pose
}

/// The corner pose and the ids of the markers it kept.
fn corner_pose(
    det: &Detection,
    board: &Board,
    intr: &Intrinsics,
    cfg: &PoseConfig,
) -> Result<(BoardPose, Vec<i32>), PoseError> {
    let c = correspondences(det, board, cfg);
    if c.markers < cfg.min_markers || c.obj.len() < 4 {
        return Err(PoseError::TooFewMarkers {
            found: c.markers,
            needed: cfg.min_markers,
        });
    }
    let charuco = c.groups != c.markers as usize || c.group.len() != 4 * c.groups;
    let min_groups = if charuco {
        cfg.min_charuco_corners as usize
    } else {
        cfg.min_markers as usize
    };
    let k = intr.camera_matrix()?;
    let d = intr.dist_coeffs()?;
    let mut kept = vec![true; c.groups];
    let (obj, img, f) = loop {
        let sel: Vec<usize> = (0..c.obj.len()).filter(|&i| kept[c.group[i]]).collect();
        let obj: Vec<Point3<f64>> = sel.iter().map(|&i| c.obj[i]).collect();
        let img: Vec<[f64; 2]> = sel.iter().map(|&i| c.img[i]).collect();
        let f = fit(&obj, &img, &k, &d)?;
        let mut per_point = vec![0.0; c.obj.len()];
        for (&i, r) in sel.iter().zip(&f.residual2) {
            per_point[i] = *r;
        }
        let rms = group_rms(&c.group, c.groups, &per_point);
        let live: Vec<f64> = (0..c.groups).filter(|&g| kept[g]).map(|g| rms[g]).collect();
        let limit = cfg
            .max_marker_reprojection_error_px
            .max(MARKER_OUTLIER_RATIO * crate::dataset::percentile(&live, 50.0));
        let worst = (0..c.groups)
            .filter(|&g| kept[g])
            .max_by(|&a, &b| rms[a].total_cmp(&rms[b]))
            .filter(|&g| rms[g] > limit || rms[g].is_nan());
        match worst {
            None => break (obj, img, f),
            Some(g) if live.len() > min_groups => kept[g] = false,
            Some(g) => {
                return Err(PoseError::InconsistentMarkers {
                    worst_px: rms[g],
                    limit_px: limit,
                    left: live.len() as u32,
                })
            }
        }
    };
    let rv = mat3(&f.rvec)?;
    let tv = mat3(&f.tvec)?;
    let t_cam_board = isometry_from_rvec_tvec(&rv, &tv);
    if obj.iter().any(|p| (t_cam_board * p).z <= 0.0) {
        return Err(PoseError::BehindCamera);
    }
    let sq: f64 = f.residual2.iter().sum();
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
    for r in 0..f.jac.rows() {
        let row = SMatrix::<f64, 1, 6>::from_fn(|_, c| *f.jac.at_2d::<f64>(r, c as i32).unwrap_or(&0.0));
        jtj += row.transpose() * row;
    }
    let dof = (2 * n).saturating_sub(6).max(1) as f64;
    let sigma2 = cfg.covariance_inflation * (sq / dof).max(cfg.min_pixel_std_px.powi(2));
    let covariance = jtj.try_inverse().map(|i| i * sigma2).unwrap_or_else(Matrix6::identity);
    let rejected = kept.iter().filter(|k| !**k).count() as u32;
    let kept_ids = if charuco {
        c.marker_ids
    } else {
        c.marker_ids
            .iter()
            .zip(&kept)
            .filter(|(_, k)| **k)
            .map(|(id, _)| *id)
            .collect()
    };
    let pose = BoardPose {
        t_cam_board,
        rvec: rv,
        tvec: tv,
        markers_used: if charuco { c.markers } else { c.markers - rejected },
        markers_rejected: if charuco { 0 } else { rejected },
        points_used: n as u32,
        reprojection_rms_px: rms,
        covariance,
        refinement: Refinement::Off,
    };
    Ok((pose, kept_ids))
}

/// A marker whose RMS reprojection error exceeds this multiple of the median marker's (and
/// `max_marker_reprojection_error_px`) does not belong to the same rigid board pose.
pub const MARKER_OUTLIER_RATIO: f64 = 3.0;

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
