//! Edge-based refinement of T_cam_board after PnP: the decoded markers' black/white cell edges,
//! known exactly from the board, are aligned to the image over the 6-DoF pose.
//!
//! Method (RAPiD, Harris 1992; Drummond & Cipolla, "Real-time visual tracking of complex
//! structures", IEEE TPAMI 24(7) 2002): sample points along the model edges, search along each
//! edge's image normal for the edge, and minimise the normal distances over the pose by
//! iteratively re-weighted Gauss–Newton. Per sample *i* (board point pᵢ on a cell edge, in-plane
//! normal nᵢ from the dark to the bright cell):
//!
//! 1. project pᵢ through the full distortion model, u = π(R pᵢ + t)
//!    ([`Intrinsics::project_with_jacobian`]); the image normal n̂ is perpendicular to the image
//!    of the edge tangent, ∂π/∂p · R (ẑ × nᵢ), and points to the bright side;
//! 2. sample the grey profile I(s) along u + s n̂ (bilinear, 0.5 px steps) over
//!    |s| ≤ R = min(0.45 cell, `max_search_px`): the neighbouring parallel edges are a whole
//!    cell away and of opposite polarity, so the window holds one step of known polarity;
//! 3. the edge is at s₀ = R − ∫₋ᴿᴿ (I − I_dark)/(I_bright − I_dark) ds (trapezoid rule), the
//!    levels taken at the profile's two ends (windows with R ≥ 3 px; shorter ones, cells
//!    < 6.7 px, use the mid-level crossing, see [`AREA_MIN_HALF_STEPS`]): for a step blurred by
//!    any symmetric kernel
//!    (optics, pixel area) this first-moment estimate is the step itself, independent of blur
//!    width, gain and offset — no photometric model is needed, which keeps glare and lighting
//!    gradients out — and, unlike the mid-level crossing interpolated between two samples,
//!    nearly independent of the sampling phase (on a board aligned with the pixel grid every
//!    sample has the same phase, and the crossing's ~0.03 px phase bias doubled the error of a
//!    4-marker pose). A sample is dropped when its contrast I_bright − I_dark is below
//!    `min_contrast` (occluded, saturated) or the profile crosses the mid-level more than once
//!    or the wrong way (no clean step of the expected polarity);
//! 4. residual rᵢ = n̂ᵀ(π(R pᵢ + t) − eᵢ) with eᵢ the found edge point; Jacobian
//!    Jᵢ = n̂ᵀ ∂π/∂p [∂R/∂r₁ pᵢ, ∂R/∂r₂ pᵢ, ∂R/∂r₃ pᵢ, I] over θ = (rvec, tvec);
//! 5. Tukey weights wᵢ = (1 − (rᵢ/c)²)² with c = `tukey_c` · 1.4826 · median|r| (an occluder's
//!    edge near a model edge gives a residual far outside and weight 0), then a Gauss–Newton
//!    step on the edges *fused with the corner pose as a prior* (θ_c, Σ_c from PnP):
//!    Λ = Σ w JᵀJ / σ² + Σ_c⁻¹, Δθ = −Λ⁻¹ (Σ w Jᵀr / σ² + Σ_c⁻¹ (θ − θ_c)), σ² = κ σ̂²,
//!    σ̂² = Σ w r² / (Σ w − 6); `gauss_newton_steps` steps per search, `searches` searches.
//!    The prior matters where the edges say little: on a board tilted ~60° at 0.8 m the cells
//!    along the tilt are < `min_cell_px` and are not sampled, so only one family of parallel
//!    edges is left and the translation along them is unobservable from edges alone (without
//!    the prior such views came out millimetres off).
//!
//! Why edges rather than direct photometric alignment (Lucas–Kanade / inverse compositional,
//! Baker & Matthews 2004): the photometric residual needs the image formation — blur, gain and
//! bias per marker, glare — modelled to be unbiased, while the edge location of step 3 is
//! invariant to all of them; and it reads ≤ 13 interpolated samples per edge point instead of
//! every marker pixel, so it fits the frame budget (docs/performance.md, `## Vision`).
//!
//! Covariance: Σ_θ = Λ⁻¹ at the solution (the posterior of edges + corner prior), with
//! κ = `covariance_inflation` measured by the NEES sweep like the corner κ (docs/vision.md,
//! "Uncertainty"): edge samples of one marker share its blur and sampling phase, so they are
//! not independent.
//!
//! Fallback (the caller keeps the corner pose and says why, [`RefineFallback`]): fewer than
//! `min_samples` usable edge samples, singular normal equations, a last step above
//! [`CONVERGED_STEP_PX`], a refined pose that moves a used marker corner more than
//! `max_shift_px` from where the corner pose puts it, or one farther than
//! `max_prior_mahalanobis2` from the corner pose under Σ_c.

use nalgebra::{Matrix3, Matrix6, Point3, Rotation3, SMatrix, Vector2, Vector3, Vector6};
use opencv::core::Mat;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};
use trocar_shared::field_error::fail;
use trocar_shared::FieldError;

use crate::board::{Board, BoardError};
use crate::intrinsics::Intrinsics;

/// Tuning of the edge refinement (`[pose.refine]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineConfig {
    /// Refine the corner pose on the image. On by default: on renders the board-centre error at
    /// 0.4 m drops from 0.138 to 0.002 mm (p50) for ≈ 1.3 ms per frame (docs/vision.md).
    pub enabled: bool,
    /// Edge searches (each followed by `gauss_newton_steps` steps).
    pub searches: u32,
    pub gauss_newton_steps: u32,
    /// Upper bound of the half-length of the search along the edge normal, px.
    pub max_search_px: f64,
    /// Cells smaller than this in the image are not sampled, px.
    pub min_cell_px: f64,
    /// Minimum grey-level step across a sampled edge.
    pub min_contrast: f64,
    /// Tukey constant in robust standard deviations.
    pub tukey_c: f64,
    /// Fewer usable edge samples than this fall back to the corner pose.
    pub min_samples: u32,
    /// A refined pose that moves a used marker corner farther than this from the corner pose's
    /// projection falls back, px.
    pub max_shift_px: f64,
    /// The corner prior assumes at least this corner noise, px per coordinate
    /// ([`PosePrior::from_corner_fit`]).
    pub prior_min_px: f64,
    /// A refined pose farther than this squared Mahalanobis distance from the corner pose
    /// (under the corner pose's covariance) is implausible and falls back (χ²₆ 99.9 % = 22.46).
    pub max_prior_mahalanobis2: f64,
    /// Measured inflation κ of the edge residual variance σ̂² (docs/vision.md, "Uncertainty").
    pub covariance_inflation: f64,
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig {
            enabled: true,
            searches: 2,
            gauss_newton_steps: 2,
            max_search_px: 3.0,
            min_cell_px: 3.0,
            min_contrast: 25.0,
            tukey_c: 4.685,
            min_samples: 24,
            max_shift_px: 1.5,
            prior_min_px: 1.0,
            max_prior_mahalanobis2: 22.46,
            covariance_inflation: 1.5,
        }
    }
}

/// Profile samples per side at 0.5 px steps for the largest allowed `max_search_px` (8 px).
const MAX_HALF_STEPS: usize = 16;

/// Windows shorter than this many 0.5 px steps per side (R < 3 px: cells < 6.7 px along the
/// normal, the board beyond ~0.55 m) use the mid-level crossing instead of the area estimate:
/// with the levels read only ~1.5 px from the edge the area estimate is biased (measured: trocar
/// RMS at 0.8 m 0.089 mm with the area estimate down to R = 1 px, 0.051 mm down to 2 px, 0.044
/// mm with the crossing).
pub const AREA_MIN_HALF_STEPS: usize = 6;

/// Floor of the edge residual σ̂ in the covariance, px: a perfect render would otherwise claim
/// (almost) zero uncertainty.
pub const MIN_EDGE_STD_PX: f64 = 0.01;

/// The refined pose is accepted only if its last Gauss–Newton step moved no used marker corner
/// more than this, px.
pub const CONVERGED_STEP_PX: f64 = 0.02;

impl RefineConfig {
    /// Checks ranges; the error names the field (`pose.refine.<key>`).
    pub fn validate(&self) -> Result<(), FieldError> {
        if !(1..=10).contains(&self.searches) {
            return fail("pose.refine.searches", "must be in 1..=10");
        }
        if !(1..=20).contains(&self.gauss_newton_steps) {
            return fail("pose.refine.gauss_newton_steps", "must be in 1..=20");
        }
        if !(self.max_search_px >= 1.0 && self.max_search_px <= 8.0) {
            return fail("pose.refine.max_search_px", "must be in [1, 8]");
        }
        if !(self.min_cell_px.is_finite() && self.min_cell_px >= 2.0) {
            return fail("pose.refine.min_cell_px", "must be >= 2");
        }
        if !(self.min_contrast.is_finite() && self.min_contrast > 0.0) {
            return fail("pose.refine.min_contrast", "must be > 0");
        }
        if !(self.tukey_c.is_finite() && self.tukey_c > 1.0) {
            return fail("pose.refine.tukey_c", "must be > 1");
        }
        if self.min_samples < 6 {
            return fail("pose.refine.min_samples", "must be >= 6");
        }
        if !(self.max_shift_px.is_finite() && self.max_shift_px > 0.0) {
            return fail("pose.refine.max_shift_px", "must be > 0");
        }
        if !(self.prior_min_px.is_finite() && self.prior_min_px >= 0.0) {
            return fail("pose.refine.prior_min_px", "must be >= 0");
        }
        if !(self.max_prior_mahalanobis2.is_finite() && self.max_prior_mahalanobis2 > 0.0) {
            return fail("pose.refine.max_prior_mahalanobis2", "must be > 0");
        }
        if !(self.covariance_inflation.is_finite() && self.covariance_inflation >= 1.0) {
            return fail("pose.refine.covariance_inflation", "must be >= 1");
        }
        Ok(())
    }
}

/// Why the refinement kept the corner pose.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RefineFallback {
    #[error("{found} usable edge samples, {needed} needed")]
    TooFewSamples { found: u32, needed: u32 },
    #[error("normal equations singular")]
    Singular,
    #[error("not converged: the last step moved a corner {step_px:.3} px")]
    NotConverged { step_px: f64 },
    #[error("moved a corner {shift_px:.2} px from the corner pose (> {limit_px:.2} px)")]
    MovedTooFar { shift_px: f64, limit_px: f64 },
    #[error("implausible: {mahalanobis2:.1} squared Mahalanobis distance from the corner pose (> {limit:.1})")]
    Implausible { mahalanobis2: f64, limit: f64 },
    #[error("image is not 8-bit grey or BGR")]
    Image,
}

/// What the refinement did to a pose ([`crate::pose::BoardPose::refinement`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Refinement {
    /// Not run (disabled, or the pose came from [`crate::pose::estimate_pose`]).
    Off,
    Refined {
        /// Edge samples with non-zero weight at the end.
        samples: u32,
        /// Weighted RMS of the edge residuals, px.
        edge_rms_px: f64,
        /// Largest move of a used marker corner from the corner pose, px.
        shift_px: f64,
    },
    /// Refinement failed; the pose is the corner pose.
    FellBack(RefineFallback),
}

/// The start of the refinement and its prior: the corner pose's (rvec, tvec) and covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosePrior {
    pub rvec: Vector3<f64>,
    pub tvec: Vector3<f64>,
    /// Covariance of (rvec, tvec), rad² / m².
    pub covariance: Matrix6<f64>,
}

impl PosePrior {
    /// The prior from a corner fit whose covariance assumed `corner_sigma2_px` (px², per image
    /// coordinate, inflation included): scaled up so that it assumes at least
    /// `cfg.prior_min_px`. ChArUco chessboard corners agree to 0.07–0.14 px RMS and yet put
    /// the board 0.2–0.4 mm off (their covariance is not calibrated by the GridBoard NEES sweep),
    /// and a prior that tight kept the edges from moving the pose (4 of 4 views fell back).
    pub fn from_corner_fit(
        rvec: Vector3<f64>,
        tvec: Vector3<f64>,
        covariance: Matrix6<f64>,
        corner_sigma2_px: f64,
        cfg: &RefineConfig,
    ) -> Self {
        let scale = (cfg.prior_min_px.powi(2) / corner_sigma2_px.max(1e-12)).max(1.0);
        PosePrior {
            rvec,
            tvec,
            covariance: covariance * scale,
        }
    }
}

/// A refined pose: (rvec, tvec) and its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefinedPose {
    pub rvec: Vector3<f64>,
    pub tvec: Vector3<f64>,
    /// Covariance of (rvec, tvec), rad² / m².
    pub covariance: Matrix6<f64>,
    pub refinement: Refinement,
}

/// One model edge point: board-frame position, in-plane unit normal from dark to bright, and
/// the cell size of its marker (m).
#[derive(Debug, Clone, Copy, PartialEq)]
struct EdgePoint {
    p: Vector3<f64>,
    n: Vector3<f64>,
    cell_m: f64,
}

/// One found edge: the model point and the image edge point with its unit normal.
#[derive(Debug, Clone, Copy)]
struct Found {
    p: Vector3<f64>,
    edge: Vector2<f64>,
    normal: Vector2<f64>,
}

/// The edge model of a board (built once) and the per-frame buffers (reused, no growth after
/// the first frames).
pub struct Refiner {
    points: Vec<EdgePoint>,
    /// Range in `points` and the four corners of each board marker, by position in
    /// `Board::markers`.
    markers: Vec<(std::ops::Range<usize>, [Point3<f64>; 4])>,
    ids: Vec<i32>,
    found: Vec<Found>,
    /// (residual, ∂residual/∂θ) per found edge at the current step.
    linearised: Vec<(f64, SMatrix<f64, 1, 6>)>,
    abs_residual: Vec<f64>,
    grey: Mat,
}

impl Refiner {
    /// Edge model of `board`: every cell boundary of every marker (black border included) whose
    /// two sides differ in the printed texture, sampled at its midpoint.
    pub fn new(board: &Board) -> Result<Self, BoardError> {
        let tex = board.texture(None)?;
        let n = (board.bits_per_side() + 2) as usize;
        let mut points = Vec::new();
        let mut markers = Vec::new();
        let mut ids = Vec::new();
        for mk in board.markers() {
            let start = points.len();
            let (x0, y0) = (mk.corners[0].x, mk.corners[0].y);
            let cell = (mk.corners[2].x - x0) / n as f64;
            let mut push = |p: Vector3<f64>, axis: Vector3<f64>| {
                let before = p - axis * (0.5 * cell);
                let after = p + axis * (0.5 * cell);
                let (a, b) = (tex.value(before.x, before.y), tex.value(after.x, after.y));
                if a != b {
                    points.push(EdgePoint {
                        p,
                        n: if b > a { axis } else { -axis },
                        cell_m: cell,
                    });
                }
            };
            for line in 0..=n {
                for k in 0..n {
                    let along = (k as f64 + 0.5) * cell;
                    let across = line as f64 * cell;
                    push(Vector3::new(x0 + across, y0 + along, 0.0), Vector3::x());
                    push(Vector3::new(x0 + along, y0 + across, 0.0), Vector3::y());
                }
            }
            markers.push((start..points.len(), mk.corners));
            ids.push(mk.id);
        }
        Ok(Refiner {
            points,
            markers,
            ids,
            found: Vec::new(),
            linearised: Vec::new(),
            abs_residual: Vec::new(),
            grey: Mat::default(),
        })
    }

    /// Model edge points of marker `id` (0 if not on the board).
    pub fn edge_points(&self, id: i32) -> usize {
        self.marker_index(id).map_or(0, |m| self.markers[m].0.len())
    }

    fn marker_index(&self, id: i32) -> Option<usize> {
        self.ids.iter().position(|&i| i == id)
    }

    /// Refines the corner pose `start` on `image` using the edges of the markers `ids`; see
    /// the module doc.
    pub fn refine(
        &mut self,
        image: &Mat,
        ids: &[i32],
        intr: &Intrinsics,
        start: &PosePrior,
        cfg: &RefineConfig,
    ) -> Result<RefinedPose, RefineFallback> {
        // The conversion buffer is taken out of `self` while the image borrows it.
        let mut buf = std::mem::take(&mut self.grey);
        let typ = image.typ();
        let out = if typ == opencv::core::CV_8UC1 && image.is_continuous() {
            self.refine_grey(image, ids, intr, start, cfg)
        } else {
            let converted = match typ {
                t if t == opencv::core::CV_8UC1 => image.copy_to(&mut buf),
                t if t == opencv::core::CV_8UC3 => {
                    opencv::imgproc::cvt_color_def(image, &mut buf, opencv::imgproc::COLOR_BGR2GRAY)
                }
                _ => Err(opencv::Error::new(0, "unsupported")),
            };
            match converted {
                Ok(()) => self.refine_grey(&buf, ids, intr, start, cfg),
                Err(_) => Err(RefineFallback::Image),
            }
        };
        self.grey = buf;
        out
    }

    fn refine_grey(
        &mut self,
        img: &Mat,
        ids: &[i32],
        intr: &Intrinsics,
        start: &PosePrior,
        cfg: &RefineConfig,
    ) -> Result<RefinedPose, RefineFallback> {
        let (rvec, tvec) = (&start.rvec, &start.tvec);
        let prior_info = start.covariance.cholesky().ok_or(RefineFallback::Singular)?.inverse();
        let grey = GreyView {
            data: img.data_bytes().map_err(|_| RefineFallback::Image)?,
            w: img.cols() as usize,
            h: img.rows() as usize,
        };
        let (mut rv, mut tv) = (*rvec, *tvec);
        let mut information = Matrix6::zeros();
        let mut last_step_px = f64::INFINITY;
        let (mut used, mut wr2, mut wsum) = (0u32, 0.0, 0.0);
        for _ in 0..cfg.searches {
            let rot = Rotation3::from_scaled_axis(rv).into_inner();
            self.found.clear();
            for id in ids {
                let Some(m) = self.marker_index(*id) else { continue };
                for e in &self.points[self.markers[m].0.clone()] {
                    if let Some(f) = search_edge(&grey, intr, &rot, &tv, e, cfg) {
                        self.found.push(f);
                    }
                }
            }
            if self.found.len() < cfg.min_samples as usize {
                return Err(RefineFallback::TooFewSamples {
                    found: self.found.len() as u32,
                    needed: cfg.min_samples,
                });
            }
            for _ in 0..cfg.gauss_newton_steps {
                let prior = (&prior_info, rv - rvec, tv - tvec);
                let step = self.gauss_newton_step(intr, &rv, &tv, prior, cfg)?;
                (information, used, wr2, wsum) = (step.information, step.used, step.wr2, step.wsum);
                let (nr, nt) = (rv + step.delta.fixed_rows::<3>(0), tv + step.delta.fixed_rows::<3>(3));
                last_step_px = self.max_corner_move(ids, intr, (&rv, &tv), (&nr, &nt));
                (rv, tv) = (nr, nt);
                if last_step_px < 0.25 * CONVERGED_STEP_PX {
                    break;
                }
            }
        }
        if last_step_px.is_nan() || last_step_px > CONVERGED_STEP_PX {
            return Err(RefineFallback::NotConverged { step_px: last_step_px });
        }
        let shift_px = self.max_corner_move(ids, intr, (rvec, tvec), (&rv, &tv));
        if shift_px.is_nan() || shift_px > cfg.max_shift_px {
            return Err(RefineFallback::MovedTooFar {
                shift_px,
                limit_px: cfg.max_shift_px,
            });
        }
        let mut moved = Vector6::zeros();
        moved.fixed_rows_mut::<3>(0).copy_from(&(rv - rvec));
        moved.fixed_rows_mut::<3>(3).copy_from(&(tv - tvec));
        let mahalanobis2 = (moved.transpose() * prior_info * moved)[0];
        if mahalanobis2.is_nan() || mahalanobis2 > cfg.max_prior_mahalanobis2 {
            return Err(RefineFallback::Implausible {
                mahalanobis2,
                limit: cfg.max_prior_mahalanobis2,
            });
        }
        Ok(RefinedPose {
            rvec: rv,
            tvec: tv,
            covariance: information.cholesky().ok_or(RefineFallback::Singular)?.inverse(),
            refinement: Refinement::Refined {
                samples: used,
                edge_rms_px: (wr2 / wsum.max(1e-12)).sqrt(),
                shift_px,
            },
        })
    }

    /// One re-weighted Gauss–Newton step on the found edges at (rv, tv), with the corner pose
    /// as a prior: `prior` = (Σ_c⁻¹, rv − rvec_c, tv − tvec_c).
    fn gauss_newton_step(
        &mut self,
        intr: &Intrinsics,
        rv: &Vector3<f64>,
        tv: &Vector3<f64>,
        prior: (&Matrix6<f64>, Vector3<f64>, Vector3<f64>),
        cfg: &RefineConfig,
    ) -> Result<Step, RefineFallback> {
        let rot = Rotation3::from_scaled_axis(*rv).into_inner();
        // ∂R/∂rvec_k by central differences of Rodrigues (3 matrices per step, not per point).
        let h = 1e-7;
        let d_rot: [Matrix3<f64>; 3] = std::array::from_fn(|k| {
            let mut d = Vector3::zeros();
            d[k] = h;
            (Rotation3::from_scaled_axis(rv + d).into_inner() - Rotation3::from_scaled_axis(rv - d).into_inner())
                / (2.0 * h)
        });
        let residual_and_jacobian = |f: &Found| -> Option<(f64, SMatrix<f64, 1, 6>)> {
            let pc = rot * f.p + tv;
            let (uv, jp) = intr.project_with_jacobian(&pc)?;
            let nj = f.normal.transpose() * jp;
            let mut j = SMatrix::<f64, 1, 6>::zeros();
            for k in 0..3 {
                j[k] = (nj * (d_rot[k] * f.p))[0];
                j[3 + k] = nj[k];
            }
            Some((f.normal.dot(&(uv.coords - f.edge)), j))
        };
        self.linearised.clear();
        self.abs_residual.clear();
        for f in &self.found {
            let lin = residual_and_jacobian(f).unwrap_or((f64::INFINITY, SMatrix::zeros()));
            self.abs_residual.push(lin.0.abs());
            self.linearised.push(lin);
        }
        let mid = self.abs_residual.len() / 2;
        let (_, median, _) = self.abs_residual.select_nth_unstable_by(mid, f64::total_cmp);
        let c = cfg.tukey_c * (1.4826 * *median).max(0.02);
        let (mut hessian, mut g) = (Matrix6::zeros(), Vector6::zeros());
        let (mut used, mut wr2, mut wsum) = (0u32, 0.0, 0.0);
        for (r, j) in &self.linearised {
            let (r, jt) = (*r, j.transpose());
            let u = r / c;
            if u.is_nan() || u.abs() >= 1.0 {
                continue;
            }
            let w = (1.0 - u * u).powi(2);
            hessian.syger(w, &jt, &jt, 1.0);
            g.axpy(w * r, &jt, 1.0);
            used += 1;
            wr2 += w * r * r;
            wsum += w;
        }
        if (used as usize) < cfg.min_samples as usize {
            return Err(RefineFallback::TooFewSamples {
                found: used,
                needed: cfg.min_samples,
            });
        }
        // Edge information with σ² = κ σ̂², fused with the corner pose's information.
        let sigma2 = cfg.covariance_inflation * (wr2 / (wsum - 6.0).max(1.0)).max(MIN_EDGE_STD_PX.powi(2));
        let (prior_info, dr, dt) = prior;
        let mut offset = Vector6::zeros();
        offset.fixed_rows_mut::<3>(0).copy_from(&dr);
        offset.fixed_rows_mut::<3>(3).copy_from(&dt);
        hessian.fill_upper_triangle_with_lower_triangle();
        let information = hessian / sigma2 + prior_info;
        let gradient = g / sigma2 + prior_info * offset;
        let delta = -information.cholesky().ok_or(RefineFallback::Singular)?.solve(&gradient);
        Ok(Step {
            delta,
            information,
            used,
            wr2,
            wsum,
        })
    }

    /// Largest image motion of a corner of the markers `ids` between poses a and b, px.
    fn max_corner_move(
        &self,
        ids: &[i32],
        intr: &Intrinsics,
        a: (&Vector3<f64>, &Vector3<f64>),
        b: (&Vector3<f64>, &Vector3<f64>),
    ) -> f64 {
        let (ra, rb) = (Rotation3::from_scaled_axis(*a.0), Rotation3::from_scaled_axis(*b.0));
        let mut worst: f64 = 0.0;
        for id in ids {
            let Some(m) = self.marker_index(*id) else { continue };
            for c in &self.markers[m].1 {
                let pa = intr.project(&(ra * c.coords + a.1));
                let pb = intr.project(&(rb * c.coords + b.1));
                worst = match (pa, pb) {
                    (Some(pa), Some(pb)) => worst.max((pa - pb).norm()),
                    _ => f64::INFINITY,
                };
            }
        }
        worst
    }
}

struct Step {
    delta: Vector6<f64>,
    information: Matrix6<f64>,
    used: u32,
    wr2: f64,
    wsum: f64,
}

/// A borrowed 8-bit grey image.
struct GreyView<'a> {
    data: &'a [u8],
    w: usize,
    h: usize,
}

impl GreyView<'_> {
    /// Bilinear grey level at (u, v) (pixel centres at integers), None outside.
    #[inline]
    fn at(&self, u: f64, v: f64) -> Option<f64> {
        if !(u >= 0.0 && v >= 0.0 && u < (self.w - 1) as f64 && v < (self.h - 1) as f64) {
            return None;
        }
        let (i, j) = (u as usize, v as usize);
        let (a, b) = (u - i as f64, v - j as f64);
        let k = j * self.w + i;
        let d = self.data;
        let top = d[k] as f64 * (1.0 - a) + d[k + 1] as f64 * a;
        let bottom = d[k + self.w] as f64 * (1.0 - a) + d[k + self.w + 1] as f64 * a;
        Some(top * (1.0 - b) + bottom * b)
    }
}

/// Steps 1–3 of the module doc for one model edge point at pose (rot, t).
fn search_edge(
    grey: &GreyView<'_>,
    intr: &Intrinsics,
    rot: &Matrix3<f64>,
    t: &Vector3<f64>,
    e: &EdgePoint,
    cfg: &RefineConfig,
) -> Option<Found> {
    let (uv, jp) = intr.project_with_jacobian(&(rot * e.p + t))?;
    // The image normal is perpendicular to the image of the edge's tangent — not the image of
    // the board normal, which perspective shears off the perpendicular (a residual along it
    // would count sliding along the edge as error).
    let tangent = jp * (rot * Vector3::new(-e.n.y, e.n.x, 0.0));
    let across = jp * (rot * e.n);
    let mut normal = Vector2::new(-tangent.y, tangent.x).try_normalize(1e-12)?;
    if normal.dot(&across) < 0.0 {
        normal = -normal;
    }
    // Image distance to the parallel edges one cell away.
    let cell_px = e.cell_m * normal.dot(&across);
    if cell_px.is_nan() || cell_px < cfg.min_cell_px {
        return None;
    }
    let half = ((0.45 * cell_px).min(cfg.max_search_px) / 0.5).floor() as usize;
    let half = half.min(MAX_HALF_STEPS);
    if half < 2 {
        return None;
    }
    let mut profile = [0.0; 2 * MAX_HALF_STEPS + 1];
    for (k, v) in profile.iter_mut().enumerate().take(2 * half + 1) {
        let s = (k as f64 - half as f64) * 0.5;
        *v = grey.at(uv.x + s * normal.x, uv.y + s * normal.y)?;
    }
    let n = 2 * half;
    let dark = 0.5 * (profile[0] + profile[1]);
    let bright = 0.5 * (profile[n] + profile[n - 1]);
    if bright - dark < cfg.min_contrast {
        return None;
    }
    let mid = 0.5 * (dark + bright);
    let mut crossing = None;
    for k in 0..n {
        let (a, b) = (profile[k] - mid, profile[k + 1] - mid);
        if (a < 0.0) != (b < 0.0) {
            if crossing.is_some() || a >= 0.0 {
                // A second crossing, or one of the wrong polarity: no clean step here.
                return None;
            }
            crossing = Some((k as f64 + a / (a - b) - half as f64) * 0.5);
        }
    }
    let crossing = crossing?;
    if half < AREA_MIN_HALF_STEPS {
        // Too short a window for the area estimate's levels to be on the plateaus.
        return Some(Found {
            p: e.p,
            edge: uv.coords + normal * crossing,
            normal,
        });
    }
    // Area (first-moment) estimate: for a step at s₀ blurred by any symmetric kernel,
    // ∫₋ᴿᴿ (I − I_dark)/(I_bright − I_dark) ds = R − s₀. The trapezoid rule on the smooth,
    // flat-ended profile is nearly independent of the sampling phase, which the mid-level
    // crossing (linear between two samples) is not: on a board aligned with the pixel grid
    // every sample has the same phase and that bias (~0.03 px) does not average out.
    let area: f64 = (0..n).map(|k| 0.5 * (profile[k] + profile[k + 1]) - dark).sum::<f64>() * 0.5 / (bright - dark);
    let s = half as f64 * 0.5 - area;
    Some(Found {
        p: e.p,
        edge: uv.coords + normal * s,
        normal,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::board::BoardSpec;
    use crate::dataset::{camera_720p, View};
    use crate::detect::{Detector, DetectorConfig};
    use crate::pose::{estimate_pose, PoseConfig};
    use crate::render::{Effects, Renderer};
    use crate::robustness::base_effects;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    fn setup() -> (Board, Intrinsics, Renderer, Detector) {
        let board = Board::new(&BoardSpec::default_grid()).unwrap();
        let intr = camera_720p();
        let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), 4);
        let det = Detector::new(board.clone(), DetectorConfig::default()).unwrap();
        (board, intr, renderer, det)
    }

    /// A start with a weak prior (σ 5 mrad, 1 mm): the edges decide.
    fn loose(rvec: Vector3<f64>, tvec: Vector3<f64>) -> PosePrior {
        let d = Vector6::new(5e-3, 5e-3, 5e-3, 1e-3, 1e-3, 1e-3);
        PosePrior {
            rvec,
            tvec,
            covariance: Matrix6::from_diagonal(&d.component_mul(&d)),
        }
    }

    fn corner_prior(p: &crate::pose::BoardPose) -> PosePrior {
        PosePrior {
            rvec: p.rvec,
            tvec: p.tvec,
            covariance: p.covariance,
        }
    }

    /// median(refined) ≤ ratio × median(corner), both board-centre errors in mm.
    fn assert_median_at_most(ratio: f64, board: &str, corner: &[f64], refined: &[f64]) {
        let (c, r) = (
            crate::dataset::percentile(corner, 50.0),
            crate::dataset::percentile(refined, 50.0),
        );
        eprintln!("{board} median board-centre error: corner {c:.4} mm, refined {r:.4} mm");
        assert!(
            r <= ratio * c,
            "{board} median board-centre error: corner {c:.4} mm, refined {r:.4} mm > {ratio} ×"
        );
    }

    fn rvec_tvec(t: &Isometry3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        (t.rotation.scaled_axis(), t.translation.vector)
    }

    fn centre_error_mm(board: &Board, truth: &Isometry3<f64>, rv: &Vector3<f64>, tv: &Vector3<f64>) -> f64 {
        let c = board.centre_m();
        let est = crate::pose::isometry_from_rvec_tvec(rv, tv);
        ((truth * c) - (est * c)).norm() * 1e3
    }

    #[test]
    fn the_edge_model_holds_the_border_and_inner_edges_of_every_marker() {
        let (board, ..) = setup();
        let r = Refiner::new(&board).unwrap();
        // 5 × 5 bits + border: the outer border alone gives 4 × 7 edge points per marker.
        for m in board.markers() {
            assert!(
                r.edge_points(m.id) >= 28 + 10,
                "marker {}: {}",
                m.id,
                r.edge_points(m.id)
            );
        }
        assert_eq!(r.edge_points(999), 0);
        let total: usize = board.markers().iter().map(|m| r.edge_points(m.id)).sum();
        eprintln!("{total} edge points on {} markers", board.markers().len());
    }

    /// Start 0.3 mm / 0.2° away from the truth (≈ 1 px at the board's edge at 0.4 m): the
    /// refinement comes back to within 0.05 mm at the board centre, ≤ 1/5 of the start error.
    #[test]
    fn a_perturbed_start_pose_converges_back_to_the_truth() {
        let (board, intr, renderer, _) = setup();
        let truth = View::new(0.4, 30.0, 60.0).pose(&board);
        let img = renderer.render(&truth, &base_effects(7)).unwrap();
        let start = Isometry3::from_parts(
            Translation3::new(0.0002, -0.0002, 0.0001),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.002, -0.002, 0.001)),
        ) * truth;
        let (r0, t0) = rvec_tvec(&start);
        let ids: Vec<i32> = board.markers().iter().map(|m| m.id).collect();
        let mut refiner = Refiner::new(&board).unwrap();
        // The start is 2.8 px off at the worst corner: allow that much shift.
        let cfg = RefineConfig {
            max_shift_px: 4.0,
            ..RefineConfig::default()
        };
        let out = refiner.refine(&img, &ids, &intr, &loose(r0, t0), &cfg).unwrap();
        let before = centre_error_mm(&board, &truth, &r0, &t0);
        let after = centre_error_mm(&board, &truth, &out.rvec, &out.tvec);
        assert!(
            after < 0.05 && after < before / 5.0,
            "before {before:.3} mm, after {after:.3} mm"
        );
    }

    /// Over 10 rendered views (0.3–0.6 m, tilts to 50°, noise σ = 2, blur 0.6 px) the refined
    /// board-centre error is ≤ 0.6 × the corner-PnP error in median (measured ≈ 0.3×).
    #[test]
    fn refined_board_centre_error_is_below_0_6_of_corner_pnp_in_median() {
        let (board, intr, renderer, mut det) = setup();
        let mut refiner = Refiner::new(&board).unwrap();
        let views = [
            View::new(0.3, 0.0, 0.0),
            View::new(0.3, 40.0, 20.0),
            View::new(0.35, 25.0, 200.0),
            View::new(0.4, 50.0, 100.0),
            View::new(0.4, 15.0, 300.0),
            View::new(0.45, 35.0, 250.0),
            View::new(0.5, 20.0, 45.0),
            View::new(0.5, 45.0, 160.0),
            View::new(0.6, 30.0, 80.0),
            View::new(0.6, 10.0, 330.0),
        ];
        let (mut corner, mut refined) = (Vec::new(), Vec::new());
        for (i, v) in views.iter().enumerate() {
            let mut v = *v;
            v.roll_rad = 3f64.to_radians();
            let truth = v.pose(&board);
            let img = renderer.render(&truth, &base_effects(100 + i as u64)).unwrap();
            let d = det.detect(&img, Some(&intr)).unwrap();
            let p = estimate_pose(&d, &board, &intr, &PoseConfig::default()).unwrap();
            let out = refiner
                .refine(&img, &d.ids, &intr, &corner_prior(&p), &RefineConfig::default())
                .unwrap();
            corner.push(centre_error_mm(&board, &truth, &p.rvec, &p.tvec));
            refined.push(centre_error_mm(&board, &truth, &out.rvec, &out.tvec));
        }
        assert_median_at_most(0.6, "GridBoard", &corner, &refined);
    }

    /// A dark instrument across a decoded marker (detected on the clean image, so the marker is
    /// in the set), four markers used: the refined board centre is as close to the truth as on
    /// the clean image (≤ 1.25 × + 0.01 mm), while plain least squares without the Tukey
    /// weights and the contrast test is dragged ≥ 3× as far (measured 8×).
    #[test]
    fn an_occluded_marker_does_not_drag_the_refined_pose() {
        let (board, intr, renderer, _) = setup();
        let truth = View::new(0.35, 20.0, 30.0).pose(&board);
        let m = board.marker(12).unwrap();
        let q: Vec<[f64; 2]> = [0usize, 1, 2, 3]
            .iter()
            .map(|&k| {
                let p = intr.project(&(truth * m.corners[k]).coords).unwrap();
                [p.x, p.y]
            })
            .collect();
        // A shaft covering the marker's left 40 %, slightly oblique.
        let lerp = |a: [f64; 2], b: [f64; 2], s: f64| [a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])];
        let poly = vec![
            lerp(q[0], q[1], -0.5),
            lerp(q[0], q[1], 0.45),
            lerp(q[3], q[2], 0.35),
            lerp(q[3], q[2], -0.5),
        ];
        let effects = Effects {
            occluders: vec![crate::render::Occluder {
                polygon_px: poly,
                value: 40,
            }],
            ..base_effects(3)
        };
        let img = renderer.render(&truth, &effects).unwrap();
        let ids = [6, 8, 12, 16];
        let start = Isometry3::from_parts(
            Translation3::new(0.0001, 0.0001, -0.0001),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.001, 0.0, -0.001)),
        ) * truth;
        let (r0, t0) = rvec_tvec(&start);
        let mut refiner = Refiner::new(&board).unwrap();
        let out = refiner
            .refine(&img, &ids, &intr, &loose(r0, t0), &RefineConfig::default())
            .unwrap();
        let err = centre_error_mm(&board, &truth, &out.rvec, &out.tvec);
        let clean = renderer.render(&truth, &base_effects(3)).unwrap();
        let c = refiner
            .refine(&clean, &ids, &intr, &loose(r0, t0), &RefineConfig::default())
            .unwrap();
        let clean_err = centre_error_mm(&board, &truth, &c.rvec, &c.tvec);
        let plain = RefineConfig {
            tukey_c: 1e6,
            min_contrast: 1.0,
            ..RefineConfig::default()
        };
        let p = refiner.refine(&img, &ids, &intr, &loose(r0, t0), &plain).unwrap();
        let plain_err = centre_error_mm(&board, &truth, &p.rvec, &p.tvec);
        eprintln!("board-centre error: occluded {err:.4} mm, clean {clean_err:.4} mm, plain {plain_err:.4} mm");
        // Measured: clean 0.027 mm, occluded 0.024 mm, plain least squares 0.19 mm.
        assert!(
            err <= 1.25 * clean_err + 0.01 && plain_err >= 3.0 * err,
            "board-centre error: occluded {err:.3} mm, clean {clean_err:.3} mm, plain least squares {plain_err:.3} mm"
        );
    }

    /// A ChArUco board (its pose from the chessboard corners) refines on its marker edges: over
    /// 4 views the refined board-centre error is ≤ 0.6 × the corner pose's in median.
    #[test]
    fn a_charuco_board_is_refined_on_its_marker_edges() {
        let board = Board::new(&BoardSpec::charuco_5x7()).unwrap();
        let intr = camera_720p();
        let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), 4);
        let mut det = Detector::new(board.clone(), DetectorConfig::default()).unwrap();
        let mut refiner = Refiner::new(&board).unwrap();
        let (mut corner, mut refined) = (Vec::new(), Vec::new());
        for (i, v) in [
            View::new(0.3, 20.0, 30.0),
            View::new(0.4, 40.0, 200.0),
            View::new(0.45, 10.0, 100.0),
            View::new(0.5, 30.0, 300.0),
        ]
        .iter()
        .enumerate()
        {
            let truth = v.pose(&board);
            let img = renderer.render(&truth, &base_effects(50 + i as u64)).unwrap();
            let d = det.detect(&img, Some(&intr)).unwrap();
            let cfg = PoseConfig::default();
            let p = estimate_pose(&d, &board, &intr, &cfg).unwrap();
            let r = crate::pose::estimate_refined_pose(&img, &d, &board, &intr, &cfg, &mut refiner).unwrap();
            assert!(
                matches!(r.refinement, Refinement::Refined { .. }),
                "view {i}: {:?}",
                r.refinement
            );
            corner.push(centre_error_mm(&board, &truth, &p.rvec, &p.tvec));
            refined.push(centre_error_mm(&board, &truth, &r.rvec, &r.tvec));
        }
        assert_median_at_most(0.6, "ChArUco", &corner, &refined);
    }

    #[test]
    fn bad_refine_fields_are_named() {
        let bad = RefineConfig {
            max_search_px: 0.5,
            ..RefineConfig::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("pose.refine.max_search_px"));
        let bad = RefineConfig {
            min_samples: 2,
            ..RefineConfig::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("pose.refine.min_samples"));
        RefineConfig::default().validate().unwrap();
    }
}
