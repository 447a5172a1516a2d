//! Dense refinement of T_cam_board after PnP: the board's known marker edges aligned to the image.
//!
//! Corner PnP uses 4 points per marker; the printed board has thousands of edge pixels (every
//! black/white transition of every marker's bits). Starting from the IPPE + LM pose, this module
//! minimises the image distance between the board's *predicted* edges and the edges *measured*
//! along their normals, over the 6-DoF pose, through the full distortion model — the
//! moving-edges / RAPiD family of model-based trackers (Harris & Stennett, "RAPiD — a video rate
//! object tracker", BMVC 1990; Drummond & Cipolla, "Real-time visual tracking of complex
//! structures", IEEE PAMI 24(7), 2002; Comport, Marchand, Pressigout & Chaumette, "Real-time
//! markerless tracking for augmented reality: the virtual visual servoing framework", IEEE TVCG
//! 12(4), 2006), with a sub-pixel edge locator and robust (Tukey) IRLS weights.
//!
//! Per outer iteration:
//! 1. **Edges of the model**: [`BoardEdges`] holds the maximal straight segments between texture
//!    cells of different grey value (bits, marker borders, ChArUco squares; not the paper's outer
//!    rim, which real prints do not place accurately). Only segments of markers the detector
//!    found (and chessboard edges) are used: the others may be occluded.
//! 2. **Samples** every `step_px` along each segment, at least `window_px` + 1 px from its ends;
//!    a sample is kept only if the texture is uniform over ±1.3·`window_px` (mapped to the board
//!    at this pose) on both sides, so the 1-D profile sees exactly one step edge.
//! 3. **Measurement**: the grey profile along the projected normal, bilinear, at ±`window_px` in
//!    0.5 px steps; the edge offset is the *area estimator* s₀ = W + h/2 − h·Σν_k with
//!    ν = (I − I₋)/(I₊ − I₋) normalised by the profile's two end levels — unbiased for any
//!    symmetric blur (defocus, pixel integration), linear in noise. A sample is dropped if its
//!    contrast has the wrong polarity or is below `min_contrast`.
//! 4. **Gauss–Newton** on `r = n̂ᵀ(û − π(T p))` with `J = −n̂ᵀ ∂π/∂X [I | −[X]×]` (left perturbation),
//!    Tukey weights on the MAD scale.
//!
//! Covariance: Σ = κ · σ̂² (JᵀWJ)⁻¹ with σ̂² the weighted residual variance; κ
//! (`covariance_scale`) accounts for samples that share pixels (blur, bilinear sampling) and for
//! what the edge model omits — calibrated on a rendered sweep and checked there (NEES, see
//! docs/vision.md).
//!
//! Verification: among the samples of the detected markers, at least `min_inlier_fraction` must
//! measure an edge within 1 px of the refined prediction ([`RefineError::EdgesDisagree`]), the
//! robust residual scale must be ≤ `max_residual_px` ([`RefineError::Residual`]) and the fit may
//! not move the board more than `max_shift_px` from the PnP pose ([`RefineError::Moved`]);
//! otherwise the pose is rejected — a pose from wrong corners (an occluder mistaken for a
//! marker border) does not line up with the board's bits.

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3, Rotation3, SMatrix, Translation3, UnitQuaternion, Vector3, Vector6,
};
use opencv::core::Mat;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::board::Board;
use crate::intrinsics::Intrinsics;
use crate::pose::BoardPose;
use crate::render::BoardTexture;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineConfig {
    /// Run the edge refinement after PnP.
    pub enabled: bool,
    /// Half-length of the edge search profile, px.
    pub window_px: f64,
    /// Spacing of the samples along an edge, px (raised when there would be more than
    /// `max_samples`).
    pub step_px: f64,
    pub max_samples: usize,
    /// Outer iterations (edge re-measurement + one Gauss–Newton step each).
    pub iterations: u32,
    /// Minimum edge contrast, grey levels.
    pub min_contrast: f64,
    /// Reject the pose when fewer of the detected markers' samples agree within 1 px.
    pub min_inlier_fraction: f64,
    /// κ: multiplies σ̂²(JᵀWJ)⁻¹ (see the module doc).
    pub covariance_scale: f64,
    /// Reject when the refinement moves the board (its marker corners) further than this in the
    /// image from the PnP pose, px: the edges then do not fit the model (smeared, occluded).
    pub max_shift_px: f64,
    /// Reject when the robust residual scale of the edge fit is above this, px.
    pub max_residual_px: f64,
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig {
            enabled: true,
            window_px: 3.0,
            step_px: 2.0,
            max_samples: 2500,
            iterations: 3,
            min_contrast: 20.0,
            min_inlier_fraction: 0.5,
            covariance_scale: 4.0,
            max_shift_px: 1.5,
            max_residual_px: 0.5,
        }
    }
}

impl RefineConfig {
    pub fn validate(&self) -> Result<(), String> {
        let check = |ok: bool, msg: &str| if ok { Ok(()) } else { Err(format!("refine.{msg}")) };
        check(
            self.window_px.is_finite() && (1.0..=10.0).contains(&self.window_px),
            "window_px: must be in [1, 10]",
        )?;
        check(
            self.step_px.is_finite() && (0.5..=50.0).contains(&self.step_px),
            "step_px: must be in [0.5, 50]",
        )?;
        check(
            (100..=100_000).contains(&self.max_samples),
            "max_samples: must be in 100..=100000",
        )?;
        check((1..=20).contains(&self.iterations), "iterations: must be in 1..=20")?;
        check(
            self.min_contrast.is_finite() && self.min_contrast > 0.0,
            "min_contrast: must be > 0",
        )?;
        check(
            (0.0..=1.0).contains(&self.min_inlier_fraction),
            "min_inlier_fraction: must be in [0, 1]",
        )?;
        check(
            self.max_shift_px.is_finite() && self.max_shift_px > 0.0,
            "max_shift_px: must be > 0",
        )?;
        check(
            self.max_residual_px.is_finite() && self.max_residual_px > 0.0,
            "max_residual_px: must be > 0",
        )?;
        check(
            self.covariance_scale.is_finite() && self.covariance_scale > 0.0,
            "covariance_scale: must be > 0",
        )
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RefineError {
    #[error("edge refinement: image must be 8-bit grey of the intrinsics' size")]
    BadImage,
    #[error("edge refinement: only {0} usable edge samples")]
    TooFewSamples(usize),
    #[error("pose rejected: only {agree:.0} % of the detected markers' edges agree with it (need {need:.0} %)")]
    EdgesDisagree { agree: f64, need: f64 },
    #[error("pose rejected: the edge fit moved the board {shift_px:.2} px from the PnP pose (limit {limit_px:.2} px)")]
    Moved { shift_px: f64, limit_px: f64 },
    #[error(
        "pose rejected: edge residuals {residual_px:.2} px (limit {limit_px:.2} px): edges smeared or not the board's"
    )]
    Residual { residual_px: f64, limit_px: f64 },
}

/// A straight edge of the board texture: `fixed` coordinate (x for a vertical edge), running from
/// `a` to `b` along the other axis; the grey value steps from `v_neg` (at −normal) to `v_pos`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeSegment {
    pub vertical: bool,
    pub fixed: f64,
    pub a: f64,
    pub b: f64,
    pub v_neg: u8,
    pub v_pos: u8,
    /// The marker whose square holds the edge, or −1 (ChArUco squares).
    pub marker: i32,
}

impl EdgeSegment {
    fn point(&self, s: f64) -> (f64, f64) {
        if self.vertical {
            (self.fixed, s)
        } else {
            (s, self.fixed)
        }
    }
    fn normal(&self) -> (f64, f64) {
        if self.vertical {
            (1.0, 0.0)
        } else {
            (0.0, 1.0)
        }
    }
}

/// The board's edges and texture (built once per board).
#[derive(Debug, Clone)]
pub struct BoardEdges {
    pub texture: BoardTexture,
    pub segments: Vec<EdgeSegment>,
}

impl BoardEdges {
    pub fn new(board: &Board) -> Result<Self, crate::board::BoardError> {
        let texture = board.texture(None)?;
        let background = texture.value(f64::INFINITY, f64::INFINITY);
        let bounds: Vec<(i32, f64, f64, f64, f64)> = board
            .markers()
            .iter()
            .map(|m| {
                let xs = m.corners.map(|c| c.x);
                let ys = m.corners.map(|c| c.y);
                let f = |v: [f64; 4], max: bool| {
                    v.into_iter().fold(if max { f64::MIN } else { f64::MAX }, |a, b| {
                        if max {
                            a.max(b)
                        } else {
                            a.min(b)
                        }
                    })
                };
                (m.id, f(xs, false), f(ys, false), f(xs, true), f(ys, true))
            })
            .collect();
        let owner = |x: f64, y: f64| {
            bounds
                .iter()
                .find(|(_, x0, y0, x1, y1)| x >= x0 - 1e-9 && x <= x1 + 1e-9 && y >= y0 - 1e-9 && y <= y1 + 1e-9)
                .map_or(-1, |b| b.0)
        };
        let (xs, ys) = texture.breakpoints();
        let mut segments = Vec::new();
        for vertical in [true, false] {
            let (fixed_lines, run_lines) = if vertical { (xs, ys) } else { (ys, xs) };
            for &f in fixed_lines {
                // Runs between consecutive breakpoints of the other axis.
                let mut current: Option<EdgeSegment> = None;
                for w in run_lines.windows(2) {
                    let mid = 0.5 * (w[0] + w[1]);
                    let eps = 1e-7;
                    let (neg, pos) = if vertical {
                        (texture.value(f - eps, mid), texture.value(f + eps, mid))
                    } else {
                        (texture.value(mid, f - eps), texture.value(mid, f + eps))
                    };
                    let is_edge = neg != pos && neg != background && pos != background;
                    let marker = if vertical { owner(f, mid) } else { owner(mid, f) };
                    match (&mut current, is_edge) {
                        (Some(c), true)
                            if c.v_neg == neg && c.v_pos == pos && c.marker == marker && (c.b - w[0]).abs() < 1e-12 =>
                        {
                            c.b = w[1];
                        }
                        (_, true) => {
                            segments.extend(current.take());
                            current = Some(EdgeSegment {
                                vertical,
                                fixed: f,
                                a: w[0],
                                b: w[1],
                                v_neg: neg,
                                v_pos: pos,
                                marker,
                            });
                        }
                        (_, false) => segments.extend(current.take()),
                    }
                }
                segments.extend(current.take());
            }
        }
        Ok(BoardEdges { texture, segments })
    }
}

/// The refined pose and what the refinement saw.
#[derive(Debug, Clone, PartialEq)]
pub struct Refined {
    pub pose: BoardPose,
    /// Samples used in the last iteration (weight > 0) and measured in total.
    pub samples_used: usize,
    pub samples_measured: usize,
    /// Fraction of the detected markers' samples within 1 px of the refined prediction.
    pub agree_fraction: f64,
    /// Robust residual scale, px.
    pub residual_px: f64,
}

struct Sample {
    p: Point3<f64>,
    /// +1 if the grey value rises along +normal.
    polarity: f64,
    normal: Vector3<f64>,
}

/// Bilinear grey value at (u, v) (pixel centres at integers); None outside the image.
#[inline]
fn bilinear(data: &[u8], w: usize, h: usize, u: f64, v: f64) -> Option<f64> {
    if !(u >= 0.0 && v >= 0.0 && u < (w - 1) as f64 && v < (h - 1) as f64) {
        return None;
    }
    let (iu, iv) = (u as usize, v as usize);
    let (a, b) = (u - iu as f64, v - iv as f64);
    let k = iv * w + iu;
    let (p00, p10, p01, p11) = (
        data[k] as f64,
        data[k + 1] as f64,
        data[k + w] as f64,
        data[k + w + 1] as f64,
    );
    Some((1.0 - b) * ((1.0 - a) * p00 + a * p10) + b * ((1.0 - a) * p01 + a * p11))
}

/// π(X) and ∂π/∂X (2 × 3) through the distortion model.
#[inline]
fn project_with_jacobian(intr: &Intrinsics, x: &Vector3<f64>) -> Option<([f64; 2], SMatrix<f64, 2, 3>)> {
    if x.z <= 1e-6 {
        return None;
    }
    let (xn, yn) = (x.x / x.z, x.y / x.z);
    let (xd, yd) = intr.distort(xn, yn);
    let h = 1e-7;
    let (ax, ay) = intr.distort(xn + h, yn);
    let (bx, by) = intr.distort(xn, yn + h);
    let jd = nalgebra::Matrix2::new((ax - xd) / h, (bx - xd) / h, (ay - yd) / h, (by - yd) / h);
    let jn = SMatrix::<f64, 2, 3>::new(1.0 / x.z, 0.0, -xn / x.z, 0.0, 1.0 / x.z, -yn / x.z);
    let f = nalgebra::Matrix2::new(intr.fx, 0.0, 0.0, intr.fy);
    Some(([intr.fx * xd + intr.cx, intr.fy * yd + intr.cy], f * jd * jn))
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Samples on the edges of `markers` (and the ChArUco squares) for `pose`.
fn make_samples(
    edges: &BoardEdges,
    markers: &[i32],
    pose: &Isometry3<f64>,
    intr: &Intrinsics,
    cfg: &RefineConfig,
) -> Vec<Sample> {
    // Board metres per pixel at the board, from its centre's depth (foreshortening is handled per
    // sample through the texture check at the projected scale).
    let segs: Vec<&EdgeSegment> = edges
        .segments
        .iter()
        .filter(|s| s.marker < 0 || markers.contains(&s.marker))
        .collect();
    if segs.is_empty() {
        return Vec::new();
    }
    let total_len: f64 = segs.iter().map(|s| s.b - s.a).sum();
    let mid = segs[segs.len() / 2].point(0.5 * (segs[segs.len() / 2].a + segs[segs.len() / 2].b));
    let z = (pose * Point3::new(mid.0, mid.1, 0.0)).z.max(1e-3);
    let m_per_px = z / intr.fx;
    let mut step = cfg.step_px * m_per_px;
    if total_len / step > cfg.max_samples as f64 {
        step = total_len / cfg.max_samples as f64;
    }
    let mut out = Vec::new();
    let tex = &edges.texture;
    for s in segs {
        let (nx, ny) = s.normal();
        // Local scale: how many board metres one pixel is, along the normal and the edge.
        let p0 = s.point(0.5 * (s.a + s.b));
        let base = pose * Point3::new(p0.0, p0.1, 0.0);
        let (Some(u0), Some(un), Some(ut)) = (
            intr.project(&base.coords),
            intr.project(&(pose * Point3::new(p0.0 + nx * 1e-3, p0.1 + ny * 1e-3, 0.0)).coords),
            intr.project(&(pose * Point3::new(p0.0 + ny * 1e-3, p0.1 + nx * 1e-3, 0.0)).coords),
        ) else {
            continue;
        };
        let px_n = (un - u0).norm() / 1e-3;
        let px_t = (ut - u0).norm() / 1e-3;
        if px_n < 1e-6 || px_t < 1e-6 {
            continue;
        }
        let w_n = 1.3 * cfg.window_px / px_n;
        let m_t = (cfg.window_px + 1.0) / px_t;
        let (a, b) = (s.a + m_t, s.b - m_t);
        if b <= a {
            continue;
        }
        let n = ((b - a) / step).floor() as usize + 1;
        let off = 0.5 * ((b - a) - (n - 1) as f64 * step);
        for k in 0..n {
            let t = a + off + k as f64 * step;
            let (x, y) = s.point(t);
            let uniform = [-m_t, 0.0, m_t].iter().all(|&dt| {
                let (tx, ty) = (x + ny * dt, y + nx * dt);
                tex.value(tx - nx * w_n, ty - ny * w_n) == s.v_neg
                    && tex.value(tx - nx * 1e-7, ty - ny * 1e-7) == s.v_neg
                    && tex.value(tx + nx * 1e-7, ty + ny * 1e-7) == s.v_pos
                    && tex.value(tx + nx * w_n, ty + ny * w_n) == s.v_pos
            });
            if uniform {
                out.push(Sample {
                    p: Point3::new(x, y, 0.0),
                    polarity: if s.v_pos > s.v_neg { 1.0 } else { -1.0 },
                    normal: Vector3::new(nx, ny, 0.0),
                });
            }
        }
    }
    out
}

struct Measured {
    /// Signed edge offset along the image normal, px (measured − predicted).
    r: f64,
    j: SMatrix<f64, 1, 6>,
}

/// Refines `pose` (from PnP) on the grey image; `detected` are the marker ids the detector found.
pub fn refine_pose(
    grey: &Mat,
    pose: &BoardPose,
    detected: &[i32],
    edges: &BoardEdges,
    intr: &Intrinsics,
    cfg: &RefineConfig,
) -> Result<Refined, RefineError> {
    if grey.typ() != opencv::core::CV_8UC1
        || grey.cols() as u32 != intr.width
        || grey.rows() as u32 != intr.height
        || !grey.is_continuous()
    {
        return Err(RefineError::BadImage);
    }
    let data = grey.data_bytes().map_err(|_| RefineError::BadImage)?;
    let (w, h) = (intr.width as usize, intr.height as usize);
    let mut t = pose.t_cam_board;
    let samples = make_samples(edges, detected, &t, intr, cfg);
    let win = cfg.window_px;
    let step = 0.5;
    let nprof = (2.0 * win / step).round() as usize + 1;
    let mut profile = vec![0.0; nprof];
    let mut last = (Matrix6::<f64>::zeros(), 0.0, 0usize, 0usize, 0.0, 0.0);
    for _iter in 0..cfg.iterations {
        let r_mat = t.rotation.to_rotation_matrix();
        let mut meas: Vec<Measured> = Vec::with_capacity(samples.len());
        for s in &samples {
            let x = t * s.p;
            let Some((u, jp)) = project_with_jacobian(intr, &x.coords) else {
                continue;
            };
            // Image normal: the projected board normal direction.
            let xn = x.coords + r_mat * s.normal * 1e-4;
            let Some(un) = intr.project(&xn) else { continue };
            let (dx, dy) = (un.x - u[0], un.y - u[1]);
            let len = dx.hypot(dy);
            if len < 1e-9 {
                continue;
            }
            let (nu, nv) = (dx / len, dy / len);
            let mut ok = true;
            for (k, pv) in profile.iter_mut().enumerate() {
                let o = -win + k as f64 * step;
                match bilinear(data, w, h, u[0] + o * nu, u[1] + o * nv) {
                    Some(v) => *pv = v,
                    None => {
                        ok = false;
                        break;
                    }
                }
            }
            if !ok {
                continue;
            }
            let lo = 0.5 * (profile[0] + profile[1]);
            let hi = 0.5 * (profile[nprof - 1] + profile[nprof - 2]);
            let contrast = (hi - lo) * s.polarity;
            if contrast < cfg.min_contrast {
                continue;
            }
            let sum: f64 = profile.iter().map(|v| ((v - lo) / (hi - lo)).clamp(-0.5, 1.5)).sum();
            // Ends at ±(W + h/2) of the sampled interval.
            let s0 = win + 0.5 * step - step * sum;
            if s0.abs() > win - 1.0 {
                continue;
            }
            let n_row = SMatrix::<f64, 1, 2>::new(nu, nv);
            let mut dxd = SMatrix::<f64, 3, 6>::zeros();
            dxd.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
            dxd.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-skew(&x.coords)));
            meas.push(Measured {
                r: s0,
                j: n_row * jp * dxd,
            });
        }
        if meas.len() < 12 {
            return Err(RefineError::TooFewSamples(meas.len()));
        }
        // Robust scale (MAD) and Tukey weights.
        let mut abs: Vec<f64> = meas.iter().map(|m| m.r.abs()).collect();
        let mid = abs.len() / 2;
        abs.select_nth_unstable_by(mid, f64::total_cmp);
        let sigma = (1.4826 * abs[mid]).max(0.02);
        let c = 4.685 * sigma;
        let mut jtj = Matrix6::<f64>::zeros();
        let mut jtr = Vector6::<f64>::zeros();
        let (mut wsum, mut wr2, mut used) = (0.0, 0.0, 0usize);
        for m in &meas {
            let q = m.r / c;
            if q.abs() >= 1.0 {
                continue;
            }
            let wt = (1.0 - q * q).powi(2);
            jtj += m.j.transpose() * m.j * wt;
            jtr += m.j.transpose() * (m.r * wt);
            wsum += wt;
            wr2 += wt * m.r * m.r;
            used += 1;
        }
        let Some(inv) = jtj.try_inverse() else {
            return Err(RefineError::TooFewSamples(used));
        };
        // r = measured − predicted ≈ J δ  →  δ = (JᵀWJ)⁻¹ JᵀW r.
        let delta = inv * jtr;
        let dt = Vector3::new(delta[0], delta[1], delta[2]);
        let dr = UnitQuaternion::from_scaled_axis(Vector3::new(delta[3], delta[4], delta[5]));
        t = Isometry3::from_parts(Translation3::from(dr * t.translation.vector + dt), dr * t.rotation);
        let agree = meas.iter().filter(|m| (m.r - (m.j * delta)[0]).abs() < 1.0).count();
        let sigma2 = wr2 / (wsum - 6.0).max(1.0);
        last = (
            inv,
            sigma2,
            used,
            meas.len(),
            agree as f64 / samples.len().max(1) as f64,
            sigma,
        );
        if delta.norm() < 1e-9 {
            break;
        }
    }
    let (inv, sigma2, used, measured, agree, sigma) = last;
    if agree < cfg.min_inlier_fraction {
        return Err(RefineError::EdgesDisagree {
            agree: agree * 100.0,
            need: cfg.min_inlier_fraction * 100.0,
        });
    }
    if sigma > cfg.max_residual_px {
        return Err(RefineError::Residual {
            residual_px: sigma,
            limit_px: cfg.max_residual_px,
        });
    }
    let mut shift = 0.0f64;
    for s in samples.iter().step_by(16) {
        if let (Some(a), Some(b)) = (
            intr.project(&(pose.t_cam_board * s.p).coords),
            intr.project(&(t * s.p).coords),
        ) {
            shift = shift.max((a - b).norm());
        }
    }
    if shift > cfg.max_shift_px {
        return Err(RefineError::Moved {
            shift_px: shift,
            limit_px: cfg.max_shift_px,
        });
    }
    // Covariance of (δt, δθ) → of (rvec, tvec): tvec' = exp(δθ) t + δt, rvec' = log(exp(δθ) R).
    let cov_dt = inv * (sigma2 * cfg.covariance_scale);
    let rvec = t.rotation.scaled_axis();
    let tvec = t.translation.vector;
    let mut a = Matrix6::<f64>::zeros(); // ∂(rvec, tvec)/∂(δt, δθ)
    let hstep = 1e-7;
    for k in 0..3 {
        let mut d = Vector3::zeros();
        d[k] = hstep;
        let rot = |sgn: f64| Rotation3::from_scaled_axis(d * sgn) * t.rotation.to_rotation_matrix();
        let rp = rot(1.0).scaled_axis();
        let rm = rot(-1.0).scaled_axis();
        let tp = Rotation3::from_scaled_axis(d) * tvec;
        let tm = Rotation3::from_scaled_axis(-d) * tvec;
        let col_r = (rp - rm) / (2.0 * hstep);
        let col_t = (tp - tm) / (2.0 * hstep);
        for i in 0..3 {
            a[(i, 3 + k)] = col_r[i];
            a[(3 + i, 3 + k)] = col_t[i];
            a[(3 + i, k)] = if i == k { 1.0 } else { 0.0 };
        }
    }
    let covariance = a * cov_dt * a.transpose();
    Ok(Refined {
        pose: BoardPose {
            t_cam_board: t,
            rvec,
            tvec,
            covariance,
            ..pose.clone()
        },
        samples_used: used,
        samples_measured: measured,
        agree_fraction: agree,
        residual_px: sigma,
    })
}
