//! Synthetic camera: renders a marker board at a known pose through the distorted pinhole model.
//!
//! Exactness first (the accuracy sweep must measure the detector, not this renderer):
//! * the board is a [`BoardTexture`] — an exact rectilinear colouring of the board plane built
//!   from the OpenCV board's own object points and the dictionary's bits, so there is no
//!   canonical image to resample;
//! * every pixel corner (u ± ½, v ± ½) is undistorted exactly ([`Intrinsics::undistort`],
//!   Newton to 1e-13) and intersected with the board plane (the plane ↔ normalised image map is
//!   the homography H = [r₁ r₂ t], so the ray-plane intersection is H⁻¹·(x, y, 1));
//! * a pixel whose four corners fall in the same texture cell lies wholly inside it (cells are
//!   rectangles, hence convex) and takes its colour; any other pixel — where the sub-pixel-true
//!   edges come from — either integrates the texture exactly over its footprint
//!   ([`Renderer::exact_area`]: the quadrilateral of its four corners on the board, clipped
//!   against every texture cell it touches, as an ideal area-sampling sensor pixel does), or
//!   is supersampled S × S, interpolating the undistorted coordinates bilinearly between its
//!   corners ([`Renderer::new`]). S point samples put an edge on a 1/S px grid: at S = 2 the
//!   demo camera's board depth was 0.18 mm RMS off on a noise-free image, exact coverage 0.09
//!   (`exact_area_coverage_puts_edges_where_supersampling_cannot`).
//!
//! Effects, applied after the exact image (in this order): lighting (gain, offset, linear
//! gradient), specular highlights (glare of a lamp on the glossy board: a saturated ellipse
//! with a soft halo), occluders (filled polygons, above the board so they hide its glare),
//! the optics (linear motion blur, defocus disk, Gaussian blur), Gaussian noise, 8-bit
//! quantisation.

use nalgebra::{Isometry3, Matrix3, Point2};
use opencv::core::{Mat, Scalar, CV_32F, CV_8U};
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::intrinsics::Intrinsics;

/// Grey value (0–255) of the plane outside the printed paper.
pub const DEFAULT_BACKGROUND: u8 = 110;

/// A piecewise-constant colouring of the board plane on the rectangles of a grid whose lines are
/// at `xs` (board x, sorted) and `ys` (board y, sorted); cell (i, j) covers
/// `[xs[i−1], xs[i]) × [ys[j−1], ys[j])` with `xs[−1] = −∞`, `xs[len] = +∞`.
#[derive(Debug, Clone)]
pub struct BoardTexture {
    xs: Vec<f64>,
    ys: Vec<f64>,
    cells: Vec<u8>,
}

/// An axis-aligned filled rectangle on the board plane (x0 < x1, y0 < y1), board frame, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
    pub value: u8,
}

impl BoardTexture {
    /// Paints `rects` in order over `background` (later rectangles win).
    pub fn from_rects(background: u8, rects: &[Rect]) -> Self {
        let mut xs: Vec<f64> = rects.iter().flat_map(|r| [r.x0, r.x1]).collect();
        let mut ys: Vec<f64> = rects.iter().flat_map(|r| [r.y0, r.y1]).collect();
        for v in [&mut xs, &mut ys] {
            v.sort_by(f64::total_cmp);
            v.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
        }
        let (nx, ny) = (xs.len() + 1, ys.len() + 1);
        let mut cells = vec![background; nx * ny];
        for r in rects {
            let (i0, i1) = (
                xs.partition_point(|&x| x < r.x0 - 1e-12),
                xs.partition_point(|&x| x < r.x1 - 1e-12),
            );
            let (j0, j1) = (
                ys.partition_point(|&y| y < r.y0 - 1e-12),
                ys.partition_point(|&y| y < r.y1 - 1e-12),
            );
            // Cell index = breakpoints ≤ coordinate; the rectangle spans cells i0+1 ..= i1.
            for j in j0 + 1..=j1 {
                for i in i0 + 1..=i1 {
                    cells[j * nx + i] = r.value;
                }
            }
        }
        BoardTexture { xs, ys, cells }
    }

    /// The cell index of a board point.
    #[inline]
    pub fn cell(&self, x: f64, y: f64) -> u32 {
        self.index((
            self.xs.partition_point(|&v| v <= x),
            self.ys.partition_point(|&v| v <= y),
        ))
    }

    /// The index of cell (i, j): row-major over the (len(xs) + 1) columns.
    #[inline]
    fn index(&self, (i, j): (usize, usize)) -> u32 {
        (j * (self.xs.len() + 1) + i) as u32
    }

    /// Cell (i, j) of an index ([`BoardTexture::index`] inverted).
    #[inline]
    fn column_row(&self, cell: u32) -> (usize, usize) {
        let nx = self.xs.len() + 1;
        (cell as usize % nx, cell as usize / nx)
    }

    #[inline]
    pub fn value_of_cell(&self, cell: u32) -> u8 {
        self.cells[cell as usize]
    }

    #[inline]
    pub fn value(&self, x: f64, y: f64) -> u8 {
        self.value_of_cell(self.cell(x, y))
    }

    /// The exact mean of the colouring over a convex quadrilateral (board frame, either
    /// orientation): Σ value · area(quad ∩ cell) / area(quad) over the cells its bounding box
    /// touches.
    pub fn mean_over(&self, quad: &[[f64; 2]; 4]) -> f64 {
        self.mean_over_cells(quad, quad.map(|[x, y]| self.column_row(self.cell(x, y))))
    }

    /// [`BoardTexture::mean_over`] given the cell (i, j) of each vertex: the vertices span the
    /// quad's bounding box, so their cells span the cells it can touch.
    fn mean_over_cells(&self, quad: &[[f64; 2]; 4], vertex_cells: [(usize, usize); 4]) -> f64 {
        let total = polygon_area(quad);
        if total <= 0.0 {
            return self.value(quad[0][0], quad[0][1]) as f64;
        }
        let (i0, i1) = vertex_cells
            .iter()
            .fold((usize::MAX, 0), |(a, b), c| (a.min(c.0), b.max(c.0)));
        let (j0, j1) = vertex_cells
            .iter()
            .fold((usize::MAX, 0), |(a, b), c| (a.min(c.1), b.max(c.1)));
        let value = |i: usize, j: usize| self.value_of_cell(self.index((i, j))) as f64;
        if i0 == i1 && j0 == j1 {
            return value(i0, j0);
        }
        // Cell i spans [xs[i−1], xs[i]) (xs[−1] = −∞, xs[len] = +∞).
        let mut acc = 0.0;
        // Vertical strips first, then each strip's cells. The quad lies within the outer cells'
        // far sides, so only the lines between its cells are clipped against, and the last
        // cell of each strip takes what the others left.
        let inner = |v: &[f64], k: usize, first: usize, last: usize| {
            let lo = if k == first { f64::NEG_INFINITY } else { v[k - 1] };
            let hi = if k == last { f64::INFINITY } else { v[k] };
            (lo, hi)
        };
        for i in i0..=i1 {
            let (x0, x1) = inner(&self.xs, i, i0, i1);
            let strip = Clip::of(quad).between(0, x0, x1);
            if strip.n < 3 {
                continue;
            }
            let mut left = polygon_area(&strip.p[..strip.n]);
            for j in j0..j1 {
                let (y0, y1) = inner(&self.ys, j, j0, j1);
                let cell = strip.between(1, y0, y1);
                if cell.n >= 3 {
                    let area = polygon_area(&cell.p[..cell.n]);
                    acc += area * value(i, j);
                    left -= area;
                }
            }
            acc += left.max(0.0) * value(i, j1);
        }
        acc / total
    }
}

/// The index i with v[i−1] ≤ x < v[i] (v[−1] = −∞, v[len] = +∞; `partition_point(|w| w ≤ x)`),
/// walking from `from`: O(1) for a neighbour of the last lookup.
#[inline]
fn walk_to(v: &[f64], x: f64, from: usize) -> usize {
    let mut i = from.min(v.len());
    while i > 0 && v[i - 1] > x {
        i -= 1;
    }
    while i < v.len() && v[i] <= x {
        i += 1;
    }
    i
}

/// Unsigned area of a polygon (shoelace).
fn polygon_area(poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    let twice: f64 = (0..n)
        .map(|a| {
            let (p, q) = (poly[a], poly[(a + 1) % n]);
            p[0] * q[1] - q[0] * p[1]
        })
        .sum();
    twice.abs() / 2.0
}

/// A convex polygon clipped by axis-aligned lines (Sutherland–Hodgman): a quadrilateral cut
/// by 4 half-planes keeps ≤ 8 vertices, on the stack.
#[derive(Clone, Copy)]
struct Clip {
    p: [[f64; 2]; 8],
    n: usize,
}

impl Clip {
    fn of(quad: &[[f64; 2]; 4]) -> Clip {
        let mut p = [[0.0; 2]; 8];
        p[..4].copy_from_slice(quad);
        Clip { p, n: 4 }
    }

    /// The part with lo ≤ coordinate `axis` ≤ hi (an infinite bound clips nothing).
    fn between(self, axis: usize, lo: f64, hi: f64) -> Clip {
        let low = if lo.is_finite() {
            self.half(axis, lo, false)
        } else {
            self
        };
        if hi.is_finite() {
            low.half(axis, hi, true)
        } else {
            low
        }
    }

    fn half(self, axis: usize, bound: f64, keep_below: bool) -> Clip {
        let inside = |p: &[f64; 2]| if keep_below { p[axis] <= bound } else { p[axis] >= bound };
        let mut out = Clip { p: [[0.0; 2]; 8], n: 0 };
        if self.n < 3 {
            return out;
        }
        for a in 0..self.n {
            let (p, q) = (self.p[a], self.p[(a + 1) % self.n]);
            let (pin, qin) = (inside(&p), inside(&q));
            if pin {
                out.p[out.n] = p;
                out.n += 1;
            }
            if pin != qin {
                let t = (bound - p[axis]) / (q[axis] - p[axis]);
                let mut x = [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])];
                x[axis] = bound;
                out.p[out.n] = x;
                out.n += 1;
            }
        }
        out
    }
}

/// A filled polygon in pixel coordinates drawn over the board (a tool, a hand, a drape).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Occluder {
    pub polygon_px: Vec<[f64; 2]>,
    pub value: u8,
}

/// A specular highlight: inside the ellipse (normalised radius r ≤ 1) the image is `value`
/// (saturated), outside it is pulled towards `value` by exp(−((r − 1)/`halo`)²).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Highlight {
    pub centre_px: [f64; 2],
    pub semi_axes_px: [f64; 2],
    /// Angle of the first semi-axis from +u, rad.
    pub angle_rad: f64,
    /// Grey level of the core (255 = saturated).
    pub value: f64,
    /// Halo width relative to the semi-axes.
    pub halo: f64,
}

/// Linear motion blur: the image averaged along a segment of `length_px` at `angle_rad` from
/// +u (the image moving during the exposure, e.g. with breathing).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotionBlur {
    pub length_px: f64,
    pub angle_rad: f64,
}

/// Image degradations; the default is a perfect image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Effects {
    /// Multiplicative gain on the exact image.
    pub gain: f64,
    /// Additive offset, grey levels.
    pub offset: f64,
    /// Relative brightness change per image width along u and per image height along v.
    pub gradient: [f64; 2],
    pub highlights: Vec<Highlight>,
    pub occluders: Vec<Occluder>,
    pub motion_blur: Option<MotionBlur>,
    /// Defocus: a uniform disk (pillbox) of this radius, px (0 = none).
    pub defocus_radius_px: f64,
    /// Gaussian blur σ, px (0 = none).
    pub blur_sigma_px: f64,
    /// Gaussian noise σ, grey levels.
    pub noise_sigma: f64,
    pub seed: u64,
}

impl Default for Effects {
    fn default() -> Self {
        Effects {
            gain: 1.0,
            offset: 0.0,
            gradient: [0.0, 0.0],
            highlights: Vec::new(),
            occluders: Vec::new(),
            motion_blur: None,
            defocus_radius_px: 0.0,
            blur_sigma_px: 0.0,
            noise_sigma: 0.0,
            seed: 1,
        }
    }
}

/// The renderer for one camera and one board; holds the undistorted pixel-corner grid.
pub struct Renderer {
    intrinsics: Intrinsics,
    texture: BoardTexture,
    /// S × S point samples per edge pixel; [`EXACT_AREA`] integrates the footprint instead.
    supersample: usize,
    /// Undistorted normalised coordinates of pixel corners, (W+1)×(H+1), row-major.
    corners: Vec<[f64; 2]>,
}

/// `supersample` value of [`Renderer::exact_area`] (and of `source.supersample = 0`).
pub const EXACT_AREA: usize = 0;

/// Point samples per axis for an edge pixel whose footprint is not a quadrilateral on the board
/// (a corner ray misses the board plane) in exact-area mode.
const MISS_SUPERSAMPLE: usize = 4;

impl Renderer {
    /// `supersample` S ≥ 1: edge pixels are averaged over S×S samples (8 gives 1/64 grey
    /// levels); [`EXACT_AREA`] (0) is [`Renderer::exact_area`].
    pub fn new(intrinsics: Intrinsics, texture: BoardTexture, supersample: usize) -> Self {
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        let mut corners = Vec::with_capacity((w + 1) * (h + 1));
        for j in 0..=h {
            for i in 0..=w {
                let (x, y) = intrinsics.pixel_to_normalized(i as f64 - 0.5, j as f64 - 0.5);
                corners.push([x, y]);
            }
        }
        Renderer {
            intrinsics,
            texture,
            supersample,
            corners,
        }
    }

    /// Edge pixels take the texture's exact mean over their footprint: the quadrilateral of the
    /// pixel's four corners on the board, clipped against each texture cell it touches (the
    /// footprint's straight sides and uniform weight are exact for a pinhole to ~1e-3 px; with
    /// distortion the sides bend by ~1e-4 px, as with bilinear supersampling).
    pub fn exact_area(intrinsics: Intrinsics, texture: BoardTexture) -> Self {
        Renderer::new(intrinsics, texture, EXACT_AREA)
    }

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    pub fn texture(&self) -> &BoardTexture {
        &self.texture
    }

    /// The exact (noise-free) image as f32 grey levels.
    pub fn render_exact(&self, t_cam_board: &Isometry3<f64>) -> opencv::Result<Mat> {
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        let r = t_cam_board.rotation.to_rotation_matrix();
        let t = t_cam_board.translation.vector;
        let hom = Matrix3::from_columns(&[r.matrix().column(0).into_owned(), r.matrix().column(1).into_owned(), t]);
        let hinv = hom.try_inverse().unwrap_or_else(Matrix3::zeros);
        let tex = &self.texture;
        // u32::MAX marks a corner whose ray misses the board plane (behind the camera).
        const MISS: u32 = u32::MAX;
        let board_point = |x: f64, y: f64| -> Option<(f64, f64)> {
            let a = hinv[(0, 0)] * x + hinv[(0, 1)] * y + hinv[(0, 2)];
            let b = hinv[(1, 0)] * x + hinv[(1, 1)] * y + hinv[(1, 2)];
            let c = hinv[(2, 0)] * x + hinv[(2, 1)] * y + hinv[(2, 2)];
            (c > 1e-12).then(|| (a / c, b / c))
        };
        let background = tex.value(f64::INFINITY, f64::INFINITY);
        let sample = |x: f64, y: f64| -> u8 { board_point(x, y).map_or(background, |(bx, by)| tex.value(bx, by)) };
        let corner_board: Vec<Option<(f64, f64)>> = self.corners.iter().map(|&[x, y]| board_point(x, y)).collect();
        // Neighbouring corners mostly share a cell: each lookup walks from the previous one's.
        let mut hint = (0, 0);
        let corner_cells: Vec<u32> = corner_board
            .iter()
            .map(|b| {
                b.map_or(MISS, |(bx, by)| {
                    hint = (walk_to(&tex.xs, bx, hint.0), walk_to(&tex.ys, by, hint.1));
                    tex.index(hint)
                })
            })
            .collect();
        let mut out = Mat::new_rows_cols_with_default(h as i32, w as i32, CV_32F, Scalar::all(0.0))?;
        let data = out.data_typed_mut::<f32>()?;
        let exact = self.supersample == EXACT_AREA;
        let s = if exact { MISS_SUPERSAMPLE } else { self.supersample };
        let inv = 1.0 / (s * s) as f64;
        let stride = w + 1;
        for j in 0..h {
            for i in 0..w {
                let k = [
                    j * stride + i,
                    j * stride + i + 1,
                    (j + 1) * stride + i,
                    (j + 1) * stride + i + 1,
                ];
                let c0 = corner_cells[k[0]];
                let uniform = c0 != MISS && k[1..].iter().all(|&q| corner_cells[q] == c0);
                // The footprint's corners counter-clockwise in the image: (i, j), (i+1, j),
                // (i+1, j+1), (i, j+1).
                let ccw = [k[0], k[1], k[3], k[2]];
                let footprint = || -> Option<[[f64; 2]; 4]> {
                    let b = ccw.map(|q| corner_board[q]);
                    Some([b[0]?, b[1]?, b[2]?, b[3]?].map(|(x, y)| [x, y]))
                };
                data[j * w + i] = if uniform {
                    tex.value_of_cell(c0) as f32
                } else if let Some(quad) = exact.then(footprint).flatten() {
                    tex.mean_over_cells(&quad, ccw.map(|q| tex.column_row(corner_cells[q]))) as f32
                } else {
                    let [p00, p10, p01, p11] = k.map(|q| self.corners[q]);
                    let mut acc = 0.0;
                    for sj in 0..s {
                        let b = (sj as f64 + 0.5) / s as f64;
                        for si in 0..s {
                            let a = (si as f64 + 0.5) / s as f64;
                            let x =
                                (1.0 - b) * ((1.0 - a) * p00[0] + a * p10[0]) + b * ((1.0 - a) * p01[0] + a * p11[0]);
                            let y =
                                (1.0 - b) * ((1.0 - a) * p00[1] + a * p10[1]) + b * ((1.0 - a) * p01[1] + a * p11[1]);
                            acc += sample(x, y) as f64;
                        }
                    }
                    (acc * inv) as f32
                };
            }
        }
        Ok(out)
    }

    /// The rendered 8-bit grey image with `effects`.
    pub fn render(&self, t_cam_board: &Isometry3<f64>, effects: &Effects) -> opencv::Result<Mat> {
        self.degrade(self.render_exact(t_cam_board)?, effects)
    }

    /// `exact` (from [`Renderer::render_exact`]) with `effects`, as 8-bit grey: one exact render
    /// serves many effect levels.
    pub fn degrade(&self, exact: Mat, effects: &Effects) -> opencv::Result<Mat> {
        let mut img = exact;
        apply_effects(&mut img, &self.intrinsics, effects)?;
        let mut out = Mat::default();
        img.convert_to(&mut out, CV_8U, 1.0, 0.0)?; // saturating, rounds to nearest
        Ok(out)
    }

    /// Where the renderer puts a board point (px), for tests and ground truth.
    pub fn project_board_point(&self, t_cam_board: &Isometry3<f64>, x: f64, y: f64) -> Option<Point2<f64>> {
        self.intrinsics
            .project(&(t_cam_board * nalgebra::Point3::new(x, y, 0.0)).coords)
    }
}

/// One standard-normal sample (Box–Muller, cosine branch): the renderer's image noise, and the
/// measurement noise of vision's tests and benches, from one seeded stream.
pub fn standard_normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random_range(1e-12..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn apply_effects(img: &mut Mat, intr: &Intrinsics, e: &Effects) -> opencv::Result<()> {
    let (w, h) = (intr.width as usize, intr.height as usize);
    if e.gain != 1.0 || e.offset != 0.0 || e.gradient != [0.0, 0.0] {
        let data = img.data_typed_mut::<f32>()?;
        for j in 0..h {
            for i in 0..w {
                let g = 1.0
                    + e.gradient[0] * (i as f64 - w as f64 / 2.0) / w as f64
                    + e.gradient[1] * (j as f64 - h as f64 / 2.0) / h as f64;
                let v = &mut data[j * w + i];
                *v = (*v as f64 * e.gain * g + e.offset) as f32;
            }
        }
    }
    for hl in &e.highlights {
        draw_highlight(img, w, h, hl)?;
    }
    for occ in &e.occluders {
        let pts: opencv::core::Vector<opencv::core::Point> = occ
            .polygon_px
            .iter()
            .map(|p| opencv::core::Point::new(p[0].round() as i32, p[1].round() as i32))
            .collect();
        let polys = opencv::core::Vector::<opencv::core::Vector<opencv::core::Point>>::from_iter([pts]);
        opencv::imgproc::fill_poly_def(img, &polys, Scalar::all(occ.value as f64))?;
    }
    if let Some(mb) = e.motion_blur.filter(|m| m.length_px > 0.0) {
        convolve(img, &line_kernel(mb.length_px, mb.angle_rad)?)?;
    }
    if e.defocus_radius_px > 0.0 {
        convolve(img, &disk_kernel(e.defocus_radius_px)?)?;
    }
    if e.blur_sigma_px > 0.0 {
        let mut blurred = Mat::default();
        opencv::imgproc::gaussian_blur_def(img, &mut blurred, opencv::core::Size::new(0, 0), e.blur_sigma_px)?;
        *img = blurred;
    }
    if e.noise_sigma > 0.0 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(e.seed);
        for v in img.data_typed_mut::<f32>()? {
            *v += (e.noise_sigma * standard_normal(&mut rng)) as f32;
        }
    }
    Ok(())
}

fn draw_highlight(img: &mut Mat, w: usize, h: usize, hl: &Highlight) -> opencv::Result<()> {
    let [a, b] = hl.semi_axes_px.map(|v| v.max(1e-6));
    let halo = hl.halo.max(1e-6);
    // Beyond r = 1 + 3·halo the pull is < 1.3e-4 of the gap: the box stops there.
    let reach = a.max(b) * (1.0 + 3.0 * halo);
    let (c, s) = (hl.angle_rad.cos(), hl.angle_rad.sin());
    let (u0, u1) = (
        (hl.centre_px[0] - reach).floor().max(0.0) as usize,
        (hl.centre_px[0] + reach).ceil().clamp(0.0, w as f64) as usize,
    );
    let (v0, v1) = (
        (hl.centre_px[1] - reach).floor().max(0.0) as usize,
        (hl.centre_px[1] + reach).ceil().clamp(0.0, h as f64) as usize,
    );
    let data = img.data_typed_mut::<f32>()?;
    for j in v0..v1 {
        for i in u0..u1 {
            let (du, dv) = (i as f64 - hl.centre_px[0], j as f64 - hl.centre_px[1]);
            let r = ((c * du + s * dv) / a).hypot((-s * du + c * dv) / b);
            let pull = if r <= 1.0 {
                1.0
            } else {
                (-((r - 1.0) / halo).powi(2)).exp()
            };
            let v = &mut data[j * w + i];
            *v += ((hl.value - *v as f64) * pull) as f32;
        }
    }
    Ok(())
}

/// A normalised kernel averaging along a centred segment (each of 64 samples per pixel of
/// length splats bilinearly, so sub-pixel lengths and any angle are exact to first order).
fn line_kernel(length_px: f64, angle_rad: f64) -> opencv::Result<Mat> {
    let half = (length_px / 2.0).ceil() as i32 + 1;
    let n = 2 * half + 1;
    let mut k = Mat::new_rows_cols_with_default(n, n, CV_32F, Scalar::all(0.0))?;
    let samples = (64.0 * length_px).ceil().max(1.0) as usize;
    let (c, s) = (angle_rad.cos(), angle_rad.sin());
    for q in 0..samples {
        let t = ((q as f64 + 0.5) / samples as f64 - 0.5) * length_px;
        let (x, y) = (half as f64 + t * c, half as f64 + t * s);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        for (dx, dy, wgt) in [
            (0, 0, (1.0 - fx) * (1.0 - fy)),
            (1, 0, fx * (1.0 - fy)),
            (0, 1, (1.0 - fx) * fy),
            (1, 1, fx * fy),
        ] {
            *k.at_2d_mut::<f32>(y0 as i32 + dy, x0 as i32 + dx)? += (wgt / samples as f64) as f32;
        }
    }
    Ok(k)
}

/// A normalised pillbox of `radius_px` (each tap weighted by its pixel's area inside the
/// disk, 8 × 8 samples).
fn disk_kernel(radius_px: f64) -> opencv::Result<Mat> {
    let half = radius_px.ceil() as i32;
    let n = 2 * half + 1;
    let mut k = Mat::new_rows_cols_with_default(n, n, CV_32F, Scalar::all(0.0))?;
    let mut total = 0.0;
    for j in 0..n {
        for i in 0..n {
            let mut inside = 0;
            for q in 0..64 {
                let x = (i - half) as f64 + ((q % 8) as f64 + 0.5) / 8.0 - 0.5;
                let y = (j - half) as f64 + ((q / 8) as f64 + 0.5) / 8.0 - 0.5;
                inside += usize::from(x.hypot(y) <= radius_px);
            }
            let wgt = inside as f64 / 64.0;
            *k.at_2d_mut::<f32>(j, i)? = wgt as f32;
            total += wgt;
        }
    }
    let mut out = Mat::default();
    k.convert_to(&mut out, CV_32F, 1.0 / total, 0.0)?;
    Ok(out)
}

fn convolve(img: &mut Mat, kernel: &Mat) -> opencv::Result<()> {
    let mut out = Mat::default();
    opencv::imgproc::filter_2d(
        img,
        &mut out,
        -1,
        kernel,
        opencv::core::Point::new(-1, -1),
        0.0,
        opencv::core::BORDER_REPLICATE,
    )?;
    *img = out;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn texture_paints_rectangles_in_order() {
        let t = BoardTexture::from_rects(
            7,
            &[
                Rect {
                    x0: 0.0,
                    y0: 0.0,
                    x1: 1.0,
                    y1: 1.0,
                    value: 255,
                },
                Rect {
                    x0: 0.25,
                    y0: 0.25,
                    x1: 0.5,
                    y1: 0.5,
                    value: 0,
                },
            ],
        );
        assert_eq!(t.value(-0.1, 0.5), 7);
        assert_eq!(t.value(0.1, 0.1), 255);
        assert_eq!(t.value(0.3, 0.3), 0);
        assert_eq!(t.value(0.6, 0.3), 255);
        assert_eq!(t.value(1.01, 0.3), 7);
    }

    #[test]
    fn a_half_covered_pixel_gets_the_average() {
        // A black half-plane x < 0 seen fronto-parallel: with f = 100 px at 1 m, x = 0 maps to
        // u = cx; put cx on a pixel centre so that pixel is exactly half black.
        let mut intr = Intrinsics::pinhole(8, 4, 100.0);
        intr.cx = 3.0;
        intr.cy = 1.5;
        let tex = BoardTexture::from_rects(
            255,
            &[Rect {
                x0: -1.0,
                y0: -1.0,
                x1: 0.0,
                y1: 1.0,
                value: 0,
            }],
        );
        let r = Renderer::new(intr, tex, 8);
        let img = r.render_exact(&Isometry3::translation(0.0, 0.0, 1.0)).unwrap();
        let row: Vec<f32> = (0..8).map(|i| *img.at_2d::<f32>(1, i).unwrap()).collect();
        assert_eq!(row[2], 0.0);
        assert!((row[3] - 127.5).abs() < 1e-3, "{row:?}");
        assert_eq!(row[4], 255.0);
    }

    /// Where a vertical black→white step lies in each row of an f32 render: the white area of
    /// the row, counted from the right image edge (pixel i covers [i − ½, i + ½)).
    fn step_position_px(img: &Mat, row: i32) -> f64 {
        let w = img.cols();
        let white: f64 = (0..w).map(|i| *img.at_2d::<f32>(row, i).unwrap() as f64 / 255.0).sum();
        w as f64 - 0.5 - white
    }

    #[test]
    fn exact_area_coverage_puts_edges_where_supersampling_cannot() {
        // A black half-plane x < 0, fronto-parallel at 1 m (f = 100 px), slid in 1/20 px steps
        // across one pixel: the rendered step must sit where the projection puts it.
        let intr = Intrinsics::pinhole(16, 4, 100.0);
        let tex = BoardTexture::from_rects(
            255,
            &[Rect {
                x0: -5.0,
                y0: -5.0,
                x1: 0.0,
                y1: 5.0,
                value: 0,
            }],
        );
        let exact = Renderer::exact_area(intr.clone(), tex.clone());
        let two = Renderer::new(intr.clone(), tex, 2);
        let (mut worst_exact, mut worst_two) = (0.0f64, 0.0f64);
        for k in 0..20 {
            let u = 7.0 + k as f64 / 20.0;
            let pose = Isometry3::translation((u - intr.cx) / intr.fx, 0.0, 1.0);
            assert!((exact.project_board_point(&pose, 0.0, 0.0).unwrap().x - u).abs() < 1e-9);
            let e = step_position_px(&exact.render_exact(&pose).unwrap(), 1);
            let t = step_position_px(&two.render_exact(&pose).unwrap(), 1);
            worst_exact = worst_exact.max((e - u).abs());
            worst_two = worst_two.max((t - u).abs());
        }
        // Exact coverage is exact to f32 rounding; 2 × 2 point samples snap the step to a ½ px
        // grid, up to ¼ px off.
        assert!(worst_exact < 1e-4, "exact area: step {worst_exact} px off");
        assert!(worst_two > 0.2, "2 × 2 samples: step only {worst_two} px off");
    }

    #[test]
    fn the_mean_over_a_quad_is_its_area_weighted_colour() {
        let tex = BoardTexture::from_rects(
            0,
            &[Rect {
                x0: 0.0,
                y0: 0.0,
                x1: 1.0,
                y1: 1.0,
                value: 200,
            }],
        );
        // A unit square over the rectangle's corner: a quarter of it is inside.
        let corner = [[0.5, 0.5], [1.5, 0.5], [1.5, 1.5], [0.5, 1.5]];
        assert!((tex.mean_over(&corner) - 50.0).abs() < 1e-12);
        // A diamond centred on the rectangle's edge x = 1, either orientation: half inside.
        let diamond = [[1.0, 0.3], [1.2, 0.5], [1.0, 0.7], [0.8, 0.5]];
        assert!((tex.mean_over(&diamond) - 100.0).abs() < 1e-12);
        let mut reversed = diamond;
        reversed.reverse();
        assert!((tex.mean_over(&reversed) - 100.0).abs() < 1e-12);
        // Wholly inside, wholly outside.
        assert!((tex.mean_over(&[[0.2, 0.2], [0.4, 0.2], [0.4, 0.4], [0.2, 0.4]]) - 200.0).abs() < 1e-12);
        assert_eq!(tex.mean_over(&[[2.0, 2.0], [3.0, 2.0], [3.0, 3.0], [2.0, 3.0]]), 0.0);
    }

    fn effect_on(img: &Mat, e: &Effects) -> Mat {
        let mut f = Mat::default();
        img.convert_to(&mut f, CV_32F, 1.0, 0.0).unwrap();
        let intr = Intrinsics::pinhole(f.cols() as u32, f.rows() as u32, 100.0);
        apply_effects(&mut f, &intr, e).unwrap();
        f
    }

    #[test]
    fn motion_blur_smears_along_its_direction_only_and_defocus_keeps_the_light() {
        // One bright pixel on black: blurred along u by 8 px it becomes a 1-px-high streak
        // of ~8 px (total light kept); the disk of radius 3 spreads it over ≈ π·3² px.
        let mut img = Mat::new_rows_cols_with_default(21, 21, CV_32F, Scalar::all(0.0)).unwrap();
        *img.at_2d_mut::<f32>(10, 10).unwrap() = 1000.0;
        let blurred = effect_on(
            &img,
            &Effects {
                motion_blur: Some(MotionBlur {
                    length_px: 8.0,
                    angle_rad: 0.0,
                }),
                ..Effects::default()
            },
        );
        let at = |m: &Mat, r, c| *m.at_2d::<f32>(r, c).unwrap() as f64;
        let sum = |m: &Mat| opencv::core::sum_elems(m).unwrap()[0];
        assert!((sum(&blurred) - 1000.0).abs() < 0.1, "light kept");
        let row: f64 = (0..21).map(|c| at(&blurred, 10, c)).sum();
        assert!(row > 999.0, "streak stays on its row: {row}");
        let lit = (0..21).filter(|&c| at(&blurred, 10, c) > 50.0).count();
        assert!((8..=9).contains(&lit), "streak length {lit}");
        let disk = effect_on(
            &img,
            &Effects {
                defocus_radius_px: 3.0,
                ..Effects::default()
            },
        );
        assert!((sum(&disk) - 1000.0).abs() < 0.1);
        // Pixels more than half inside the disk: ≈ its area.
        let peak = at(&disk, 10, 10);
        let lit = (0..21 * 21).filter(|&k| at(&disk, k / 21, k % 21) > 0.5 * peak).count() as f64;
        assert!((lit - std::f64::consts::PI * 9.0).abs() < 5.0, "disk area {lit}");
    }

    #[test]
    fn a_highlight_saturates_its_core_and_fades_outside() {
        let img = Mat::new_rows_cols_with_default(40, 40, CV_32F, Scalar::all(50.0)).unwrap();
        let out = effect_on(
            &img,
            &Effects {
                highlights: vec![Highlight {
                    centre_px: [20.0, 20.0],
                    semi_axes_px: [8.0, 3.0],
                    angle_rad: 0.0,
                    value: 255.0,
                    halo: 0.5,
                }],
                ..Effects::default()
            },
        );
        let at = |r, c| *out.at_2d::<f32>(r, c).unwrap();
        assert_eq!(at(20, 27), 255.0, "inside the long semi-axis");
        assert!(at(20, 33) < 255.0 && at(20, 33) > 50.0, "halo");
        assert!(at(26, 20) < 100.0, "outside the short semi-axis: {}", at(26, 20));
        assert_eq!(at(0, 0), 50.0, "far pixel untouched");
    }
}
