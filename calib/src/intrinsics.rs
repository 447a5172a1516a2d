//! Camera intrinsics from ChArUco or chessboard views.
//!
//! Per image: detect the target, turn it into object/image point pairs (`extract_view`), or
//! reject the view with the reason (unreadable, wrong size, board not found, too few corners,
//! corners on one line). Then `calibrateCameraCharuco` (ChArUco, OpenCV 4.6 contrib) or
//! `calibrateCamera` (chessboard), both with per-view errors; views whose RMS reprojection error
//! exceeds `max(outlier_factor · median, max_view_rms_px)` are rejected with their error and
//! the calibration is run once more without them (one bad view — motion blur, a wrong corner
//! order — otherwise bends the whole distortion model).
//!
//! Coverage: distortion is estimated from where the corners are; a model fitted to the image
//! centre extrapolates badly to the corners. The image is divided into a 6 × 4 grid and the
//! fraction of cells that hold at least one accepted corner is reported; below `min_coverage`
//! it warns.

use nalgebra::{Point2, Point3, SymmetricEigen};
use opencv::calib3d;
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;
use serde::Serialize;
use trocar_vision::{Board, Detector, DetectorConfig, Intrinsics};

use crate::target::{Chessboard, Target};

/// Which distortion coefficients are estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DistortionModel {
    /// k1, k2, p1, p2 (k3 fixed at 0): the safe choice for few views or a narrow lens.
    K4,
    /// k1, k2, p1, p2, k3 (OpenCV's default plumb_bob).
    K5,
    /// k1…k6, p1, p2 (rational_polynomial) for wide-angle lenses.
    Rational,
}

impl DistortionModel {
    fn flags(self) -> i32 {
        match self {
            DistortionModel::K4 => calib3d::CALIB_FIX_K3,
            DistortionModel::K5 => 0,
            DistortionModel::Rational => calib3d::CALIB_RATIONAL_MODEL,
        }
    }
}

/// Acceptance rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntrinsicsConfig {
    pub min_views: usize,
    /// Fewest ChArUco corners in a view (chessboards are all-or-nothing).
    pub min_corners: usize,
    pub outlier_factor: f64,
    /// A view is never rejected for an RMS below this, px.
    pub max_view_rms_px: f64,
    pub min_coverage: f64,
    pub model: DistortionModel,
}

impl Default for IntrinsicsConfig {
    fn default() -> Self {
        IntrinsicsConfig {
            min_views: 8,
            min_corners: 8,
            outlier_factor: 3.0,
            max_view_rms_px: 1.0,
            min_coverage: 0.7,
            model: DistortionModel::K5,
        }
    }
}

/// The usable points of one view.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewPoints {
    pub name: String,
    pub object: Vec<Point3<f64>>,
    pub image: Vec<Point2<f32>>,
    /// ChArUco corner ids (empty for a chessboard).
    pub ids: Vec<i32>,
}

/// A view left out, and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rejection {
    pub view: String,
    pub reason: String,
}

/// Per-view quality.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ViewReport {
    pub view: String,
    pub corners: usize,
    pub rms_px: f64,
}

/// A finished calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub intrinsics: Intrinsics,
    /// Overall RMS reprojection error (OpenCV's return value), px.
    pub rms_px: f64,
    pub views: Vec<ViewReport>,
    pub rejected: Vec<Rejection>,
    /// Fraction of the 6 × 4 image cells holding a corner.
    pub coverage: f64,
    /// Standard deviations of fx, fy, cx, cy, k1, k2, p1, p2, k3 (OpenCV's estimate).
    pub std_dev: [f64; 9],
    pub warnings: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum IntrinsicsError {
    #[error(
        "{usable} usable views, at least {required} needed ({rejected} rejected); \
         record more views of the whole board at different tilts and positions"
    )]
    TooFewViews {
        usable: usize,
        required: usize,
        rejected: usize,
    },
    #[error("calibration failed in OpenCV: {0}")]
    OpenCv(String),
}

impl From<opencv::Error> for IntrinsicsError {
    fn from(e: opencv::Error) -> Self {
        IntrinsicsError::OpenCv(e.message)
    }
}

/// Finds the calibration points of a target in images.
pub enum ViewExtractor {
    Charuco(Box<Detector>),
    Chessboard(Chessboard),
}

impl ViewExtractor {
    pub fn new(target: &Target) -> Result<Self, String> {
        match target {
            Target::Chessboard(c) => Ok(ViewExtractor::Chessboard(*c)),
            Target::Aruco(spec @ trocar_vision::BoardSpec::Charuco { .. }) => {
                let board = Board::new(spec).map_err(|e| e.to_string())?;
                let det = Detector::new(board, DetectorConfig::default()).map_err(|e| e.to_string())?;
                Ok(ViewExtractor::Charuco(Box::new(det)))
            }
            Target::Aruco(_) => Err(
                "intrinsics need a ChArUco board or a chessboard (a GridBoard's marker corners are too few and refine \
                 poorly); print one with `trocar-calib board --kind charuco`"
                    .into(),
            ),
        }
    }

    /// Object/image points of `image`, or why the view is unusable.
    pub fn extract(&mut self, image: &Mat, name: &str, min_corners: usize) -> Result<ViewPoints, String> {
        match self {
            ViewExtractor::Charuco(det) => {
                let d = det.detect(image, None).map_err(|e| e.to_string())?;
                if d.ids.is_empty() {
                    return Err("no board markers found".into());
                }
                if d.charuco_ids.len() < min_corners {
                    return Err(format!(
                        "{} ChArUco corners ({} markers), at least {min_corners} needed",
                        d.charuco_ids.len(),
                        d.ids.len()
                    ));
                }
                let cc = det.board().chessboard_corners();
                let object: Vec<Point3<f64>> = d.charuco_ids.iter().map(|&i| cc[i as usize]).collect();
                check_not_collinear(&object)?;
                Ok(ViewPoints {
                    name: name.into(),
                    object,
                    image: d.charuco_corners.clone(),
                    ids: d.charuco_ids.clone(),
                })
            }
            ViewExtractor::Chessboard(c) => {
                let size = Size::new(c.inner_corners_x as i32, c.inner_corners_y as i32);
                let mut grey = Mat::default();
                let img = if image.channels() == 3 {
                    opencv::imgproc::cvt_color_def(image, &mut grey, opencv::imgproc::COLOR_BGR2GRAY)
                        .map_err(|e| e.message)?;
                    &grey
                } else {
                    image
                };
                let mut corners = Vector::<Point2f>::new();
                let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE;
                let found = calib3d::find_chessboard_corners(img, size, &mut corners, flags).map_err(|e| e.message)?;
                if !found {
                    return Err(format!(
                        "chessboard with {}×{} inner corners not found (whole board visible?)",
                        c.inner_corners_x, c.inner_corners_y
                    ));
                }
                let criteria = TermCriteria::new(
                    TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
                    30,
                    1e-3,
                )
                .map_err(|e| e.message)?;
                opencv::imgproc::corner_sub_pix(img, &mut corners, Size::new(5, 5), Size::new(-1, -1), criteria)
                    .map_err(|e| e.message)?;
                Ok(ViewPoints {
                    name: name.into(),
                    object: c.corners(),
                    image: corners.iter().map(|p| Point2::new(p.x, p.y)).collect(),
                    ids: Vec::new(),
                })
            }
        }
    }
}

/// A view whose board points lie on one line gives no homography (calibrateCamera throws).
fn check_not_collinear(object: &[Point3<f64>]) -> Result<(), String> {
    let n = object.len() as f64;
    let mean = object.iter().fold(nalgebra::Vector2::zeros(), |a, p| a + p.coords.xy()) / n;
    let cov = object.iter().fold(nalgebra::Matrix2::zeros(), |a, p| {
        let d = p.coords.xy() - mean;
        a + d * d.transpose()
    }) / n;
    let ev = SymmetricEigen::new(cov).eigenvalues;
    if ev.min() <= 1e-4 * ev.max() {
        return Err("the detected corners lie on one line".into());
    }
    Ok(())
}

/// Fraction of the 6 × 4 grid cells of the image that hold at least one corner.
pub fn coverage(views: &[ViewPoints], width: u32, height: u32) -> f64 {
    const NX: usize = 6;
    const NY: usize = 4;
    let mut hit = [[false; NX]; NY];
    for p in views.iter().flat_map(|v| &v.image) {
        let i = ((p.x as f64 / width as f64) * NX as f64)
            .floor()
            .clamp(0.0, NX as f64 - 1.0) as usize;
        let j = ((p.y as f64 / height as f64) * NY as f64)
            .floor()
            .clamp(0.0, NY as f64 - 1.0) as usize;
        hit[j][i] = true;
    }
    hit.iter().flatten().filter(|h| **h).count() as f64 / (NX * NY) as f64
}

struct Solved {
    k: Mat,
    d: Mat,
    rms: f64,
    per_view: Vec<f64>,
    std_dev: Vec<f64>,
}

/// Every view's detected image points, as OpenCV wants them.
fn image_points(views: &[ViewPoints]) -> Vector<Vector<Point2f>> {
    views
        .iter()
        .map(|v| v.image.iter().map(|p| Point2f::new(p.x, p.y)).collect())
        .collect()
}

fn solve(views: &[ViewPoints], target: &Target, size: Size, model: DistortionModel) -> Result<Solved, IntrinsicsError> {
    let mut k = Mat::default();
    let mut d = Mat::default();
    let (mut rvecs, mut tvecs) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let (mut sd_in, mut sd_ex, mut per_view) = (Mat::default(), Mat::default(), Mat::default());
    let criteria = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        100,
        1e-12,
    )?;
    let charuco = match target {
        Target::Aruco(spec) => Some(Board::new(spec).map_err(|e| IntrinsicsError::OpenCv(e.to_string()))?),
        Target::Chessboard(_) => None,
    };
    let rms = if let Some(cv) = charuco.as_ref().and_then(|b| b.cv_charuco()) {
        let corners = image_points(views);
        let ids: Vector<Vector<i32>> = views.iter().map(|v| Vector::from_slice(&v.ids)).collect();
        opencv::aruco::calibrate_camera_charuco_extended(
            &corners,
            &ids,
            cv,
            size,
            &mut k,
            &mut d,
            &mut rvecs,
            &mut tvecs,
            &mut sd_in,
            &mut sd_ex,
            &mut per_view,
            model.flags(),
            criteria,
        )?
    } else {
        let obj: Vector<Vector<Point3f>> = views
            .iter()
            .map(|v| {
                v.object
                    .iter()
                    .map(|p| Point3f::new(p.x as f32, p.y as f32, p.z as f32))
                    .collect()
            })
            .collect();
        let img = image_points(views);
        calib3d::calibrate_camera_extended(
            &obj,
            &img,
            size,
            &mut k,
            &mut d,
            &mut rvecs,
            &mut tvecs,
            &mut sd_in,
            &mut sd_ex,
            &mut per_view,
            model.flags(),
            criteria,
        )?
    };
    Ok(Solved {
        k,
        d,
        rms,
        per_view: f64s(&per_view)?,
        std_dev: f64s(&sd_in)?,
    })
}

fn f64s(m: &Mat) -> opencv::Result<Vec<f64>> {
    if m.empty() {
        return Ok(Vec::new());
    }
    let mut m64 = Mat::default();
    m.convert_to(&mut m64, opencv::core::CV_64F, 1.0, 0.0)?;
    let m64 = if m64.is_continuous() { m64 } else { m64.try_clone()? };
    Ok(m64.data_typed::<f64>()?.to_vec())
}

/// Calibrates from extracted views; `rejected` are the views that already failed extraction.
pub fn calibrate(
    mut views: Vec<ViewPoints>,
    mut rejected: Vec<Rejection>,
    target: &Target,
    width: u32,
    height: u32,
    cfg: &IntrinsicsConfig,
) -> Result<Calibration, IntrinsicsError> {
    let size = Size::new(width as i32, height as i32);
    let too_few = |usable: usize, rejected: usize| IntrinsicsError::TooFewViews {
        usable,
        required: cfg.min_views.max(3),
        rejected,
    };
    if views.len() < cfg.min_views.max(3) {
        return Err(too_few(views.len(), rejected.len()));
    }
    let mut solved = solve(&views, target, size, cfg.model)?;
    let mut sorted = solved.per_view.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
    let limit = (cfg.outlier_factor * median).max(cfg.max_view_rms_px);
    if solved.per_view.iter().any(|&e| e > limit) {
        let mut kept = Vec::new();
        for (v, &e) in views.into_iter().zip(&solved.per_view) {
            if e > limit {
                rejected.push(Rejection {
                    view: v.name,
                    reason: format!(
                        "reprojection error {e:.2} px > {limit:.2} px ({}× the median)",
                        cfg.outlier_factor
                    ),
                });
            } else {
                kept.push(v);
            }
        }
        views = kept;
        if views.len() < cfg.min_views.max(3) {
            return Err(too_few(views.len(), rejected.len()));
        }
        solved = solve(&views, target, size, cfg.model)?;
    }
    let kv = f64s(&solved.k)?;
    let dv = f64s(&solved.d)?;
    let mut dist = [0.0; 8];
    for (slot, v) in dist.iter_mut().zip(&dv) {
        *slot = *v;
    }
    let intrinsics = Intrinsics {
        width,
        height,
        fx: kv[0],
        fy: kv[4],
        cx: kv[2],
        cy: kv[5],
        dist,
    };
    let cov = coverage(&views, width, height);
    let mut warnings = Vec::new();
    if cov < cfg.min_coverage {
        warnings.push(format!(
            "the corners cover only {:.0} % of the image (6 × 4 cells; want ≥ {:.0} %): distortion near the \
             uncovered edges is extrapolated; add views with the board near the image corners and edges",
            cov * 100.0,
            cfg.min_coverage * 100.0
        ));
    }
    if views.len() < 15 {
        warnings.push(format!("{} views used; 15–30 are recommended", views.len()));
    }
    if solved.rms > 1.0 {
        warnings.push(format!("overall RMS {:.2} px is high (good: < 0.5 px)", solved.rms));
    }
    let mut std_dev = [0.0; 9];
    for (slot, v) in std_dev.iter_mut().zip(&solved.std_dev) {
        *slot = *v;
    }
    Ok(Calibration {
        intrinsics,
        rms_px: solved.rms,
        views: views
            .iter()
            .zip(&solved.per_view)
            .map(|(v, &e)| ViewReport {
                view: v.name.clone(),
                corners: v.image.len(),
                rms_px: e,
            })
            .collect(),
        rejected,
        coverage: cov,
        std_dev,
        warnings,
    })
}

/// OpenCV FileStorage YAML, as `cv::FileStorage` writes it (and `vision` reads it).
pub fn to_opencv_yaml(i: &Intrinsics, rms_px: Option<f64>) -> String {
    let n = if i.dist[5..].iter().any(|&v| v != 0.0) { 8 } else { 5 };
    let list = |v: &[f64]| v.iter().map(|x| format!("{x:.17e}")).collect::<Vec<_>>().join(", ");
    let mut s = format!(
        "%YAML:1.0\n---\nimage_width: {}\nimage_height: {}\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   \
         dt: d\n   data: [ {} ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: {n}\n   dt: d\n   \
         data: [ {} ]\n",
        i.width,
        i.height,
        list(&[i.fx, 0.0, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0]),
        list(&i.dist[..n]),
    );
    if let Some(r) = rms_px {
        s += &format!("avg_reprojection_error: {r:.17e}\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

    /// Exact chessboard views projected through the 720p camera; `spread` scales how far from
    /// the image centre the board goes.
    fn views(spread: f64) -> (Target, Vec<ViewPoints>) {
        let board = Chessboard {
            inner_corners_x: 9,
            inner_corners_y: 6,
            square_length_m: 0.025,
            margin_m: 0.0,
        };
        let cam = trocar_vision::dataset::camera_720p();
        let views = (0..12)
            .map(|k| {
                let a = k as f64 * 0.7;
                let axis = Unit::new_normalize(Vector3::new(a.cos(), a.sin(), 0.0));
                let pose = Isometry3::from_parts(
                    Translation3::new(spread * 0.2 * a.sin(), spread * 0.1 * (1.3 * a).cos(), 0.5),
                    UnitQuaternion::from_axis_angle(&axis, 0.5),
                ) * Translation3::new(-0.1, -0.0625, 0.0);
                let object = board.corners();
                let image = object
                    .iter()
                    .map(|p| {
                        let q = cam.project(&(pose * p).coords).unwrap();
                        Point2::new(q.x as f32, q.y as f32)
                    })
                    .collect();
                ViewPoints {
                    name: format!("v{k}"),
                    object,
                    image,
                    ids: Vec::new(),
                }
            })
            .collect();
        (Target::Chessboard(board), views)
    }

    #[test]
    fn a_bad_view_is_rejected_with_its_error_and_the_rest_recalibrated() {
        let (target, mut v) = views(1.0);
        // One view with its first two rows of corners swapped (a mis-ordered detection).
        let (first, second) = v[4].image.split_at_mut(9);
        first.swap_with_slice(&mut second[..9]);
        let cal = calibrate(v, Vec::new(), &target, 1280, 720, &IntrinsicsConfig::default()).unwrap();
        assert_eq!(cal.rejected.len(), 1, "{:?}", cal.rejected);
        assert_eq!(cal.rejected[0].view, "v4");
        assert!(
            cal.rejected[0].reason.contains("reprojection error"),
            "{:?}",
            cal.rejected
        );
        assert!(
            (cal.intrinsics.fx - 900.0).abs() < 0.5 && cal.rms_px < 0.01,
            "{:?}",
            cal.intrinsics
        );
    }

    #[test]
    fn views_bunched_in_the_centre_warn_about_coverage() {
        let (target, v) = views(0.0);
        let cal = calibrate(v, Vec::new(), &target, 1280, 720, &IntrinsicsConfig::default()).unwrap();
        assert!(cal.coverage < 0.7, "{}", cal.coverage);
        assert!(
            cal.warnings.iter().any(|w| w.contains("cover only")),
            "{:?}",
            cal.warnings
        );
    }
}
