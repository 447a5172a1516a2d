//! Evaluation helpers shared by the accuracy / robustness benches and their tests: OpenCV's own
//! corner + PnP pipeline (the baseline of the side-by-side), instrument- and hand-shaped
//! occluders, and how much of the board's markers they cover.

use nalgebra::{Isometry3, Point3, Vector3};
use opencv::aruco::{self, DetectorParametersTrait};
use opencv::core::{Mat, Point2f, Ptr, Vector};
use opencv::prelude::*;

use crate::board::Board;
use crate::intrinsics::Intrinsics;
use crate::pose::isometry_from_rvec_tvec;
use crate::render::Occluder;

/// OpenCV 4.6's own pipeline, as its tutorial writes it: `detectMarkers` with
/// `CORNER_REFINE_SUBPIX` (default parameters otherwise) → `refineDetectedMarkers` →
/// `estimatePoseBoard` (iterative solvePnP). None when OpenCV reports no pose.
pub struct OpencvPipeline {
    params: Ptr<aruco::DetectorParameters>,
}

impl OpencvPipeline {
    pub fn new() -> opencv::Result<Self> {
        let mut params = aruco::DetectorParameters::create()?;
        params.set_corner_refinement_method(aruco::CORNER_REFINE_SUBPIX);
        Ok(OpencvPipeline { params })
    }

    pub fn pose(&self, grey: &Mat, board: &Board, intr: &Intrinsics) -> opencv::Result<Option<Isometry3<f64>>> {
        let mut corners = Vector::<Vector<Point2f>>::new();
        let mut ids = Vector::<i32>::new();
        let mut rejected = Vector::<Vector<Point2f>>::new();
        aruco::detect_markers(
            grey,
            board.dictionary(),
            &mut corners,
            &mut ids,
            &self.params,
            &mut rejected,
        )?;
        if ids.is_empty() {
            return Ok(None);
        }
        let (k, d) = (intr.camera_matrix()?, intr.dist_coeffs()?);
        let mut rec = Vector::<i32>::new();
        aruco::refine_detected_markers(
            grey,
            board.cv_board(),
            &mut corners,
            &mut ids,
            &mut rejected,
            &k,
            &d,
            10.0,
            3.0,
            true,
            &mut rec,
            &self.params,
        )?;
        let mut rvec = Mat::default();
        let mut tvec = Mat::default();
        let n = aruco::estimate_pose_board(&corners, &ids, board.cv_board(), &k, &d, &mut rvec, &mut tvec, false)?;
        if n == 0 {
            return Ok(None);
        }
        let v = |m: &Mat| -> opencv::Result<Vector3<f64>> {
            let mut m64 = Mat::default();
            m.convert_to(&mut m64, opencv::core::CV_64F, 1.0, 0.0)?;
            let s = m64.data_typed::<f64>()?;
            Ok(Vector3::new(s[0], s[1], s[2]))
        };
        Ok(Some(isometry_from_rvec_tvec(&v(&rvec)?, &v(&tvec)?)))
    }
}

/// A laparoscopic instrument: a straight shaft `width_px` wide from `tip_px` back along
/// `angle_rad` for `length_px`, with a narrower jaw at the tip.
pub fn instrument(tip_px: [f64; 2], angle_rad: f64, width_px: f64, length_px: f64, value: u8) -> Occluder {
    let (c, s) = (angle_rad.cos(), angle_rad.sin());
    let (nx, ny) = (-s, c);
    let jaw = 0.15 * length_px.min(8.0 * width_px);
    let at = |along: f64, across: f64| [tip_px[0] + c * along + nx * across, tip_px[1] + s * along + ny * across];
    let hw = 0.5 * width_px;
    Occluder {
        polygon_px: vec![
            at(0.0, -0.25 * hw),
            at(jaw, -0.6 * hw),
            at(jaw, -hw),
            at(length_px, -hw),
            at(length_px, hw),
            at(jaw, hw),
            at(jaw, 0.6 * hw),
            at(0.0, 0.25 * hw),
        ],
        value,
    }
}

/// A gloved hand seen from above: a palm (rounded octagon) of size `scale_px` with four fingers
/// and a thumb, pointing along `angle_rad`, centred at `centre_px`.
pub fn hand(centre_px: [f64; 2], angle_rad: f64, scale_px: f64, value: u8) -> Vec<Occluder> {
    let (c, s) = (angle_rad.cos(), angle_rad.sin());
    let at = |x: f64, y: f64| {
        [
            centre_px[0] + scale_px * (c * x - s * y),
            centre_px[1] + scale_px * (s * x + c * y),
        ]
    };
    let mut out = vec![Occluder {
        polygon_px: (0..8)
            .map(|k| {
                let a = std::f64::consts::TAU * (k as f64 + 0.5) / 8.0;
                at(0.5 * a.cos(), 0.45 * a.sin())
            })
            .collect(),
        value,
    }];
    for (k, len) in [0.75, 0.85, 0.8, 0.6].iter().enumerate() {
        let y = -0.3 + 0.2 * k as f64;
        out.push(Occluder {
            polygon_px: vec![
                at(0.35, y - 0.08),
                at(0.35 + len, y - 0.07),
                at(0.35 + len, y + 0.07),
                at(0.35, y + 0.08),
            ],
            value,
        });
    }
    out.push(Occluder {
        polygon_px: vec![at(0.0, 0.35), at(0.45, 0.8), at(0.35, 0.9), at(-0.1, 0.45)],
        value,
    });
    out
}

fn inside(poly: &[[f64; 2]], x: f64, y: f64) -> bool {
    let mut c = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + n - 1) % n]);
        if (a[1] > y) != (b[1] > y) && x < (b[0] - a[0]) * (y - a[1]) / (b[1] - a[1]) + a[0] {
            c = !c;
        }
    }
    c
}

/// Fraction of the board's marker area hidden by `occluders` at `pose` (10 × 10 points per marker).
pub fn covered_fraction(board: &Board, pose: &Isometry3<f64>, intr: &Intrinsics, occluders: &[Occluder]) -> f64 {
    let (mut hit, mut all) = (0usize, 0usize);
    for m in board.markers() {
        let (p0, p1, p3) = (m.corners[0], m.corners[1], m.corners[3]);
        for j in 0..10 {
            for i in 0..10 {
                let (a, b) = ((i as f64 + 0.5) / 10.0, (j as f64 + 0.5) / 10.0);
                let p = p0 + (p1 - p0) * a + (p3 - p0) * b;
                all += 1;
                if let Some(u) = intr.project(&(pose * Point3::from(p.coords)).coords) {
                    if occluders.iter().any(|o| inside(&o.polygon_px, u.x, u.y)) {
                        hit += 1;
                    }
                }
            }
        }
    }
    hit as f64 / all.max(1) as f64
}
