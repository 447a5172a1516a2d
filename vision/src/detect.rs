//! Marker detection with the OpenCV 4.6 contrib `aruco` API.
//!
//! FrameProcessor: `detectMarkers` (optionally the ArUco3 fast path) with OpenCV's own corner
//! refinement *off* → `refineDetectedMarkers` (recovers board markers among the rejected
//! candidates by reprojection) → sub-pixel refinement of every corner with `cornerSubPix` and a
//! **per-marker window** `min(corner_win_size_px, 0.3 · module size in px)`.
//!
//! Why not `CORNER_REFINE_SUBPIX` directly: in 4.6 it uses one fixed window for all markers; a
//! window larger than a bit cell locks onto the neighbouring cell's edge and gives corners that
//! are off by pixels (opencv #24113, fixed in 4.9 by exactly this per-marker window, PR #24355).
//! We back-port the fix instead of living with the limit. `CONTOUR`/`APRILTAG` refinement are
//! passed to OpenCV unchanged when selected.
//!
//! ChArUco: `interpolateCornersCharuco` (with camera intrinsics when known) turns the markers
//! into chessboard corners, which are saddle points and refine better than marker corners.

use nalgebra::Point2;
use opencv::aruco::{self, DetectorParametersTrait};
use opencv::core::{Mat, Point2f, Ptr, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};
use trocar_shared::field_error::fail;
use trocar_shared::FieldError;

use crate::board::Board;
use crate::intrinsics::Intrinsics;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CornerRefinement {
    None,
    /// cornerSubPix with the per-marker window (see module doc).
    Subpix,
    Contour,
    Apriltag,
}

/// Detector tuning; defaults are OpenCV's except where the doc says otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    pub corner_refinement: CornerRefinement,
    /// Upper bound of the cornerSubPix half-window, px.
    pub corner_win_size_px: i32,
    /// Fraction of the bit-cell size the half-window may reach (0.3 as in OpenCV 4.9).
    pub relative_win_size: f64,
    /// ArUco3 fast path (Romero-Ramirez et al. 2018): detect on a downscaled image.
    pub aruco3: bool,
    /// τ_c, px.
    pub min_side_length_canonical_img: i32,
    /// τ_i, fraction of the larger image side.
    pub min_marker_length_ratio_original_img: f32,
    /// Run `refineDetectedMarkers`.
    pub refine_missing: bool,
    pub adaptive_thresh_win_size_min: i32,
    pub adaptive_thresh_win_size_max: i32,
    pub adaptive_thresh_win_size_step: i32,
    pub min_marker_perimeter_rate: f64,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig {
            corner_refinement: CornerRefinement::Subpix,
            corner_win_size_px: 5,
            relative_win_size: 0.3,
            aruco3: false,
            min_side_length_canonical_img: 32,
            min_marker_length_ratio_original_img: 0.02,
            refine_missing: true,
            adaptive_thresh_win_size_min: 3,
            adaptive_thresh_win_size_max: 23,
            adaptive_thresh_win_size_step: 10,
            min_marker_perimeter_rate: 0.03,
        }
    }
}

impl DetectorConfig {
    /// Checks ranges; the error names the field (`detector.<key>`).
    pub fn validate(&self) -> Result<(), FieldError> {
        if !(1..=30).contains(&self.corner_win_size_px) {
            return fail("detector.corner_win_size_px", "must be in 1..=30");
        }
        if !(self.relative_win_size > 0.0 && self.relative_win_size <= 1.0) {
            return fail("detector.relative_win_size", "must be in (0, 1]");
        }
        if self.min_side_length_canonical_img < 4 {
            return fail("detector.min_side_length_canonical_img", "must be >= 4");
        }
        if !(self.min_marker_length_ratio_original_img >= 0.0 && self.min_marker_length_ratio_original_img < 1.0) {
            return fail("detector.min_marker_length_ratio_original_img", "must be in [0, 1)");
        }
        if self.adaptive_thresh_win_size_min < 3 {
            return fail("detector.adaptive_thresh_win_size_min", "need 3 <= min <= max");
        }
        if self.adaptive_thresh_win_size_max < self.adaptive_thresh_win_size_min {
            return fail("detector.adaptive_thresh_win_size_max", "need 3 <= min <= max");
        }
        if self.adaptive_thresh_win_size_step < 1 {
            return fail("detector.adaptive_thresh_win_size_step", "must be >= 1");
        }
        if !(self.min_marker_perimeter_rate > 0.0 && self.min_marker_perimeter_rate < 4.0) {
            return fail("detector.min_marker_perimeter_rate", "must be in (0, 4)");
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    #[error("image is empty (0 × 0)")]
    EmptyImage,
    #[error("image has unsupported type {0} (need 8-bit grey or BGR)")]
    UnsupportedImage(i32),
    #[error("detector: OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// Markers (and ChArUco corners) found in one image.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Detection {
    pub ids: Vec<i32>,
    /// Corners per marker, OpenCV order (clockwise from the marker's top-left), px.
    pub corners: Vec<[Point2<f32>; 4]>,
    pub charuco_ids: Vec<i32>,
    pub charuco_corners: Vec<Point2<f32>>,
    /// Markers recovered by `refineDetectedMarkers`.
    pub recovered: usize,
}

impl Detection {
    pub fn sorted_ids(&self) -> Vec<i32> {
        let mut v = self.ids.clone();
        v.sort_unstable();
        v
    }
}

/// A detector bound to one board.
pub struct Detector {
    board: Board,
    config: DetectorConfig,
    params: Ptr<aruco::DetectorParameters>,
    grey: Mat,
}

impl Detector {
    pub fn new(board: Board, config: DetectorConfig) -> Result<Self, DetectError> {
        let mut params = aruco::DetectorParameters::create()?;
        params.set_corner_refinement_method(match config.corner_refinement {
            CornerRefinement::None | CornerRefinement::Subpix => aruco::CORNER_REFINE_NONE,
            CornerRefinement::Contour => aruco::CORNER_REFINE_CONTOUR,
            CornerRefinement::Apriltag => aruco::CORNER_REFINE_APRILTAG,
        });
        params.set_use_aruco3_detection(config.aruco3);
        params.set_min_side_length_canonical_img(config.min_side_length_canonical_img);
        params.set_min_marker_length_ratio_original_img(config.min_marker_length_ratio_original_img);
        params.set_adaptive_thresh_win_size_min(config.adaptive_thresh_win_size_min);
        params.set_adaptive_thresh_win_size_max(config.adaptive_thresh_win_size_max);
        params.set_adaptive_thresh_win_size_step(config.adaptive_thresh_win_size_step);
        params.set_min_marker_perimeter_rate(config.min_marker_perimeter_rate);
        Ok(Detector {
            board,
            config,
            params,
            grey: Mat::default(),
        })
    }

    pub fn board(&self) -> &Board {
        &self.board
    }

    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// The grey image the last [`Self::detect`] of `image` worked on (`image` itself when it
    /// is already grey).
    pub fn grey<'a>(&'a self, image: &'a Mat) -> &'a Mat {
        if image.typ() == opencv::core::CV_8UC1 {
            image
        } else {
            &self.grey
        }
    }

    /// Detects the board's markers in an 8-bit grey or BGR image. `intrinsics` make
    /// `refineDetectedMarkers` and the ChArUco interpolation use the distorted projection.
    pub fn detect(&mut self, image: &Mat, intrinsics: Option<&Intrinsics>) -> Result<Detection, DetectError> {
        if image.empty() || image.rows() == 0 || image.cols() == 0 {
            return Err(DetectError::EmptyImage);
        }
        let grey = match image.typ() {
            t if t == opencv::core::CV_8UC1 => image,
            t if t == opencv::core::CV_8UC3 => {
                opencv::imgproc::cvt_color_def(image, &mut self.grey, opencv::imgproc::COLOR_BGR2GRAY)?;
                &self.grey
            }
            t if t == opencv::core::CV_8UC4 => {
                opencv::imgproc::cvt_color_def(image, &mut self.grey, opencv::imgproc::COLOR_BGRA2GRAY)?;
                &self.grey
            }
            t => return Err(DetectError::UnsupportedImage(t)),
        };
        let mut corners = Vector::<Vector<Point2f>>::new();
        let mut ids = Vector::<i32>::new();
        let mut rejected = Vector::<Vector<Point2f>>::new();
        aruco::detect_markers(
            grey,
            self.board.dictionary(),
            &mut corners,
            &mut ids,
            &self.params,
            &mut rejected,
        )?;
        let mut recovered = 0;
        if self.config.refine_missing && !ids.is_empty() {
            let (k, d) = match intrinsics {
                Some(i) => (i.camera_matrix()?, i.dist_coeffs()?),
                None => (Mat::default(), Mat::default()),
            };
            let mut recovered_idx = Vector::<i32>::new();
            aruco::refine_detected_markers(
                grey,
                self.board.cv_board(),
                &mut corners,
                &mut ids,
                &mut rejected,
                &k,
                &d,
                10.0,
                3.0,
                true,
                &mut recovered_idx,
                &self.params,
            )?;
            recovered = recovered_idx.len();
        }
        if self.config.corner_refinement == CornerRefinement::Subpix {
            self.refine_corners(grey, &mut corners)?;
        }
        let mut det = Detection {
            ids: ids.to_vec(),
            corners: corners
                .iter()
                .map(|c| {
                    [0, 1, 2, 3].map(|k| {
                        let p = c.get(k).unwrap_or_default();
                        Point2::new(p.x, p.y)
                    })
                })
                .collect(),
            recovered,
            ..Detection::default()
        };
        if let (Some(charuco), false) = (self.board.cv_charuco(), ids.is_empty()) {
            let (k, d) = match intrinsics {
                Some(i) => (i.camera_matrix()?, i.dist_coeffs()?),
                None => (Mat::default(), Mat::default()),
            };
            let mut cc = Vector::<Point2f>::new();
            let mut cids = Vector::<i32>::new();
            aruco::interpolate_corners_charuco(&corners, &ids, grey, charuco, &mut cc, &mut cids, &k, &d, 2)?;
            det.charuco_ids = cids.to_vec();
            det.charuco_corners = cc.iter().map(|p| Point2::new(p.x, p.y)).collect();
        }
        Ok(det)
    }

    /// cornerSubPix per marker with half-window min(cfg, relative · bit cell in px), ≥ 2.
    fn refine_corners(&self, grey: &Mat, corners: &mut Vector<Vector<Point2f>>) -> Result<(), DetectError> {
        let cells = (self.board.bits_per_side() + 2) as f64;
        let criteria = TermCriteria::new(
            TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
            30,
            0.01,
        )?;
        for i in 0..corners.len() {
            let mut c = corners.get(i)?;
            let mut min_side = f64::MAX;
            for k in 0..4 {
                let (a, b) = (c.get(k)?, c.get((k + 1) % 4)?);
                min_side = min_side.min(((a.x - b.x) as f64).hypot((a.y - b.y) as f64));
            }
            let win = ((min_side / cells * self.config.relative_win_size).floor() as i32)
                .min(self.config.corner_win_size_px)
                .max(2);
            opencv::imgproc::corner_sub_pix(grey, &mut c, Size::new(win, win), Size::new(-1, -1), criteria)?;
            corners.set(i, c)?;
        }
        Ok(())
    }
}
