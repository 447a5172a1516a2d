//! Instrument- and hand-shaped occluders over the board, and which markers they hide.
//!
//! Shapes are convex polygons drawn in the board plane (m) and projected through the camera,
//! so they scale with distance and tilt like the board. An instrument is a shaft 5–12 mm in
//! diameter (laparoscopic graspers are 5 mm, scopes and staplers 10–12 mm) that enters from
//! beyond the board and ends in a rounded tip on it; a hand is a palm (ellipse ≈ 85 × 100 mm)
//! with four fingers and a thumb (capsules ≈ 18 mm wide). A marker counts as hidden when any
//! part of it is covered (the separating-axis test of two convex polygons, exact for the
//! polygons): the strict reading, so "30 % occluded" means 30 % of the markers are not wholly
//! visible.

use nalgebra::Isometry3;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::board::Board;
use crate::intrinsics::Intrinsics;
use crate::render::Occluder;

/// What covers the board.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OccluderKind {
    Instrument,
    Hand,
}

/// Convex polygons in the board plane (m) with their grey values, and the board markers they
/// hide.
#[derive(Debug, Clone, PartialEq)]
pub struct OcclusionScene {
    pub shapes: Vec<(Vec<[f64; 2]>, u8)>,
    pub hidden: Vec<i32>,
}

/// Polygon vertex spacing, m: fine enough that the projected edges follow the lens distortion.
const STEP_M: f64 = 0.002;

/// A capsule around the segment a → b of `radius`: rounded at b, and at a when `round_a`
/// (else cut square there). Counter-clockwise.
pub fn capsule(a: [f64; 2], b: [f64; 2], radius: f64, round_a: bool) -> Vec<[f64; 2]> {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len = dx.hypot(dy).max(1e-12);
    let (ux, uy) = (dx / len, dy / len);
    let side = (len / STEP_M).ceil().max(1.0) as usize;
    let arc = ((std::f64::consts::PI * radius / STEP_M).ceil() as usize).max(8);
    let mut out = Vec::with_capacity(2 * (side + arc) + 2);
    let at = |p: [f64; 2], ang: f64| {
        // Angle measured from the direction a → b.
        let (c, s) = (ang.cos(), ang.sin());
        [p[0] + radius * (c * ux - s * uy), p[1] + radius * (s * ux + c * uy)]
    };
    let half_pi = std::f64::consts::FRAC_PI_2;
    for k in 0..side {
        let t = k as f64 / side as f64;
        out.push(at([a[0] + t * dx, a[1] + t * dy], -half_pi));
    }
    for k in 0..=arc {
        out.push(at(b, -half_pi + std::f64::consts::PI * k as f64 / arc as f64));
    }
    for k in 1..side {
        let t = 1.0 - k as f64 / side as f64;
        out.push(at([a[0] + t * dx, a[1] + t * dy], half_pi));
    }
    if round_a {
        for k in 0..=arc {
            out.push(at(a, half_pi + std::f64::consts::PI * k as f64 / arc as f64));
        }
    } else {
        out.push(at(a, half_pi));
    }
    out
}

/// An ellipse with semi-axes `ax` (along `angle_rad`) and `ay`, counter-clockwise.
pub fn ellipse(centre: [f64; 2], ax: f64, ay: f64, angle_rad: f64) -> Vec<[f64; 2]> {
    let n = ((std::f64::consts::TAU * ax.max(ay) / STEP_M).ceil() as usize).max(16);
    let (c, s) = (angle_rad.cos(), angle_rad.sin());
    (0..n)
        .map(|k| {
            let t = std::f64::consts::TAU * k as f64 / n as f64;
            let (x, y) = (ax * t.cos(), ay * t.sin());
            [centre[0] + c * x - s * y, centre[1] + s * x + c * y]
        })
        .collect()
}

/// A hand with its palm at `centre`, fingers pointing along `angle_rad`, sized by `scale`
/// (1 = an adult hand in a glove): the palm ellipse, four finger capsules, the thumb.
pub fn hand(centre: [f64; 2], angle_rad: f64, scale: f64) -> Vec<Vec<[f64; 2]>> {
    let s = scale;
    let mut shapes = vec![ellipse(centre, 0.05 * s, 0.042 * s, angle_rad)];
    let dir = |a: f64| [a.cos(), a.sin()];
    let along = |p: [f64; 2], d: [f64; 2], l: f64| [p[0] + d[0] * l, p[1] + d[1] * l];
    let normal = dir(angle_rad + std::f64::consts::FRAC_PI_2);
    // Index to little finger across the palm's top, fanned by ±12°, lengths as a real hand.
    for (k, (offset, len, fan)) in [
        (-0.027, 0.075, -12f64),
        (-0.009, 0.082, -4.0),
        (0.009, 0.077, 4.0),
        (0.027, 0.062, 12.0),
    ]
    .into_iter()
    .enumerate()
    {
        let base = along(along(centre, dir(angle_rad), 0.035 * s), normal, offset * s);
        let tip = along(base, dir(angle_rad + fan.to_radians()), len * s);
        shapes.push(capsule(base, tip, (0.0095 - 0.0005 * k as f64) * s, true));
    }
    let thumb_base = along(along(centre, normal, -0.035 * s), dir(angle_rad), -0.01 * s);
    let thumb_tip = along(thumb_base, dir(angle_rad - 55f64.to_radians()), 0.06 * s);
    shapes.push(capsule(thumb_base, thumb_tip, 0.011 * s, true));
    shapes
}

/// Separating-axis test: do two convex polygons overlap?
fn convex_overlap(a: &[[f64; 2]], b: &[[f64; 2]]) -> bool {
    for poly in [a, b] {
        for k in 0..poly.len() {
            let (p, q) = (poly[k], poly[(k + 1) % poly.len()]);
            let axis = [q[1] - p[1], p[0] - q[0]];
            let span = |s: &[[f64; 2]]| {
                s.iter()
                    .map(|v| v[0] * axis[0] + v[1] * axis[1])
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| (lo.min(d), hi.max(d)))
            };
            let ((alo, ahi), (blo, bhi)) = (span(a), span(b));
            if ahi < blo || bhi < alo {
                return false;
            }
        }
    }
    true
}

/// The board markers that any of `shapes` (board plane) touches, sorted.
pub fn hidden_markers(board: &Board, shapes: &[Vec<[f64; 2]>]) -> Vec<i32> {
    let mut ids: Vec<i32> = board
        .markers()
        .iter()
        .filter(|m| {
            let quad = m.corners.map(|c| [c.x, c.y]);
            shapes.iter().any(|s| convex_overlap(&quad, s))
        })
        .map(|m| m.id)
        .collect();
    ids.sort_unstable();
    ids
}

/// A random scene of `kind` hiding a share of the markers within `target ± tolerance`
/// (shapes are added until the share reaches the band; a scene that overshoots it is
/// redrawn), or None after 500 draws. A target of 0 gives the empty scene.
pub fn random_scene(
    board: &Board,
    kind: OccluderKind,
    target: f64,
    tolerance: f64,
    rng: &mut impl Rng,
) -> Option<OcclusionScene> {
    let n = board.markers().len() as f64;
    if target <= 0.0 {
        return Some(OcclusionScene {
            shapes: vec![],
            hidden: vec![],
        });
    }
    let (w, h) = board.extent_m();
    for _ in 0..500 {
        let mut shapes: Vec<(Vec<[f64; 2]>, u8)> = Vec::new();
        let mut hidden = Vec::new();
        while (hidden.len() as f64) < (target - tolerance) * n {
            match kind {
                OccluderKind::Instrument => {
                    let tip = [rng.random_range(0.0..w), rng.random_range(0.0..h)];
                    let ang: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                    // From beyond the board (its diagonal back) to the tip.
                    let reach = w.hypot(h) + 0.05;
                    let entry = [tip[0] - reach * ang.cos(), tip[1] - reach * ang.sin()];
                    let radius = rng.random_range(0.0025..0.006);
                    // Black plastic or steel.
                    let value = if rng.random_bool(0.5) {
                        rng.random_range(25..60)
                    } else {
                        rng.random_range(170..220)
                    };
                    shapes.push((capsule(entry, tip, radius, false), value));
                }
                OccluderKind::Hand => {
                    let c = [rng.random_range(-0.03..w + 0.03), rng.random_range(-0.03..h + 0.03)];
                    let ang = rng.random_range(0.0..std::f64::consts::TAU);
                    let value = rng.random_range(140..200);
                    for s in hand(c, ang, rng.random_range(0.8..1.1)) {
                        shapes.push((s, value));
                    }
                }
            }
            let polys: Vec<Vec<[f64; 2]>> = shapes.iter().map(|(p, _)| p.clone()).collect();
            hidden = hidden_markers(board, &polys);
        }
        if hidden.len() as f64 <= (target + tolerance) * n {
            return Some(OcclusionScene { shapes, hidden });
        }
    }
    None
}

impl OcclusionScene {
    /// The shapes as image polygons for the renderer at `t_cam_board` (vertices behind the
    /// camera are dropped).
    pub fn occluders(&self, intr: &Intrinsics, t_cam_board: &Isometry3<f64>) -> Vec<Occluder> {
        self.shapes
            .iter()
            .map(|(poly, value)| Occluder {
                polygon_px: poly
                    .iter()
                    .filter_map(|p| intr.project(&(t_cam_board * nalgebra::Point3::new(p[0], p[1], 0.0)).coords))
                    .map(|q| [q.x, q.y])
                    .collect(),
                value: *value,
            })
            .collect()
    }

    /// Share of the board's markers hidden.
    pub fn share(&self, board: &Board) -> f64 {
        self.hidden.len() as f64 / board.markers().len() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::board::BoardSpec;
    use rand::SeedableRng;

    #[test]
    fn a_shaft_across_one_marker_row_hides_that_row_and_scenes_hit_their_share() {
        let board = Board::new(&BoardSpec::default_grid()).unwrap();
        // Row 0 spans y ∈ [0, 0.03]: a 10 mm shaft along y = 0.015 hides its 5 markers only.
        let shaft = capsule([-0.1, 0.015], [0.3, 0.015], 0.005, false);
        assert_eq!(hidden_markers(&board, &[shaft]), vec![0, 1, 2, 3, 4]);
        // In the 6 mm gap between rows 0 and 1 a 4 mm shaft touches nothing.
        let gap = capsule([-0.1, 0.033], [0.3, 0.033], 0.002, false);
        assert!(hidden_markers(&board, &[gap]).is_empty());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for kind in [OccluderKind::Instrument, OccluderKind::Hand] {
            for target in [0.15, 0.3, 0.6] {
                let s = random_scene(&board, kind, target, 0.075, &mut rng).unwrap();
                assert!((s.share(&board) - target).abs() <= 0.075 + 1e-9, "{kind:?} {target}");
                let polys: Vec<_> = s.shapes.iter().map(|(p, _)| p.clone()).collect();
                assert_eq!(hidden_markers(&board, &polys), s.hidden);
            }
        }
    }
}
