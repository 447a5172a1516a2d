//! The scripted operator of the pipeline: it traces the AR task path that the vision service
//! publishes (`TaskPath`, base frame, re-published as the board moves with the patient).
//!
//! Progress along the path is by arc length with the smooth there-and-back timing of the
//! simulator's teleoperator (`ping_pong`, `operator.path_period_s` per pass). The target
//! X_t(t) = P(s(t)) is taken from the *newest* path every tick, so it rides on the breathing
//! board; Ẋ_t = P'(s) ṡ + v_board, with v_board the trocar velocity (the board moves rigidly
//! with the trocar). The path is moved by v_board·(now − capture) before use: vision publishes
//! it tens of milliseconds after the frame it was seen in (the trocar gets the same latency
//! compensation, `trocar.predict`). X_d follows X_t through the first-order interpolation of
//! 001 eq. 15 (`Ẋ_d = −k₀ (X_d − X_t) + Ẋ_t`, docs/controllers.md), which also smooths each
//! re-publication. Teleop begins with an approach: X_t blends from the tip where teleop began
//! to the path's start over `APPROACH_S` (the patient breathed since the path was planned), and
//! the path is traced from then on; [`PathFollower::on_path`] tells the metrics which is which.
//! Fixed-size storage: nothing allocates per tick.

use nalgebra::Vector3;
use trocar_shared::messages::MAX_PATH_POINTS;
use trocar_shared::TaskPath;
use trocar_sim::teleoperator::ping_pong;

/// Duration of the approach onto the path's start (s).
pub const APPROACH_S: f64 = 1.0;

/// Longest latency compensated (older paths are used as they are), ns.
const MAX_SHIFT_NS: u64 = 200_000_000;

#[derive(Clone, Copy, Debug)]
pub struct PathFollower {
    points: [Vector3<f64>; MAX_PATH_POINTS],
    /// CLOCK_MONOTONIC capture time of the frame the path was seen in.
    capture_ns: u64,
    /// Cumulative arc length at each point.
    arc: [f64; MAX_PATH_POINTS],
    count: usize,
    path_id: u32,
    period_s: f64,
    k0: f64,
    started_s: Option<f64>,
    /// The tip when teleop began (start of the approach).
    start_tip: Vector3<f64>,
    /// The path's shift to now: v_board·(now − capture), set each tick by `desired`.
    shift: Vector3<f64>,
    desired: Vector3<f64>,
}

impl PathFollower {
    /// Follows the path with `path_id` (0: the first path that arrives), `period_s` per pass.
    pub fn new(path_id: u32, period_s: f64, k0: f64) -> Self {
        Self {
            points: [Vector3::zeros(); MAX_PATH_POINTS],
            capture_ns: 0,
            arc: [0.0; MAX_PATH_POINTS],
            count: 0,
            path_id,
            period_s,
            k0,
            started_s: None,
            start_tip: Vector3::zeros(),
            shift: Vector3::zeros(),
            desired: Vector3::zeros(),
        }
    }

    /// Teleop has passed the approach and traces the path.
    pub fn on_path(&self, now_s: f64) -> bool {
        self.has_path() && self.started_s.is_some_and(|s| now_s - s >= APPROACH_S)
    }

    pub fn has_path(&self) -> bool {
        self.count > 0
    }

    /// Takes a published path if it is the one followed (a validated message: 1..=48 points).
    pub fn set_path(&mut self, msg: &TaskPath) {
        if self.path_id == 0 {
            self.path_id = msg.path_id;
        }
        if msg.path_id != self.path_id {
            return;
        }
        let pts = msg.points();
        self.capture_ns = msg.capture_ns;
        self.count = pts.len();
        let mut length = 0.0;
        for (i, p) in pts.iter().enumerate() {
            let p = Vector3::from(*p);
            if i > 0 {
                length += (p - self.points[i - 1]).norm();
            }
            self.points[i] = p;
            self.arc[i] = length;
        }
    }

    fn length(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.arc[self.count - 1]
        }
    }

    /// Point at arc-length fraction `s` ∈ [0, 1] (as published), and dP/ds.
    pub fn point_at(&self, s: f64) -> (Vector3<f64>, Vector3<f64>) {
        let n = self.count;
        if n == 0 {
            return (Vector3::zeros(), Vector3::zeros());
        }
        let total = self.length();
        if n == 1 || total <= 0.0 {
            return (self.points[0], Vector3::zeros());
        }
        let target = s.clamp(0.0, 1.0) * total;
        let mut i = 1;
        while i < n - 1 && self.arc[i] < target {
            i += 1;
        }
        let seg = self.arc[i] - self.arc[i - 1];
        let (a, b) = (self.points[i - 1], self.points[i]);
        if seg <= 0.0 {
            return (b, Vector3::zeros());
        }
        let f = ((target - self.arc[i - 1]) / seg).clamp(0.0, 1.0);
        (a + (b - a) * f, (b - a) * (total / seg))
    }

    /// Teleop starts with X_d at the current tip; the path is traced from its first point.
    pub fn start(&mut self, tip: &Vector3<f64>, now_s: f64) {
        self.started_s = Some(now_s);
        self.start_tip = *tip;
        self.desired = *tip;
    }

    /// X_d, Ẋ_d this tick; `board_velocity` the trocar velocity (the path moves with it),
    /// `now_ns` CLOCK_MONOTONIC. Without a path yet, or on `hold`, X_d stays where it is.
    pub fn desired(
        &mut self,
        now_s: f64,
        now_ns: u64,
        dt: f64,
        board_velocity: &Vector3<f64>,
        hold: bool,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let Some(started) = self.started_s else {
            return (self.desired, Vector3::zeros());
        };
        if hold || !self.has_path() {
            return (self.desired, Vector3::zeros());
        }
        let age_ns = now_ns.saturating_sub(self.capture_ns);
        self.shift = if age_ns <= MAX_SHIFT_NS {
            board_velocity * (age_ns as f64 * 1e-9)
        } else {
            Vector3::zeros()
        };
        let t = now_s - started;
        let (target, target_velocity) = if t < APPROACH_S {
            // Smooth (cosine) blend from the start tip onto the moving path start.
            let a = 0.5 * (1.0 - (std::f64::consts::PI * t / APPROACH_S).cos());
            let da = 0.5 * std::f64::consts::PI / APPROACH_S * (std::f64::consts::PI * t / APPROACH_S).sin();
            let start = self.point_at(0.0).0 + self.shift;
            (
                self.start_tip + (start - self.start_tip) * a,
                (start - self.start_tip) * da + board_velocity * a,
            )
        } else {
            let (s, ds) = ping_pong(t - APPROACH_S, self.period_s);
            let (p, tangent) = self.point_at(s);
            (p + self.shift, tangent * ds + board_velocity)
        };
        // 001 eq. 15 as first-order interpolation (docs/controllers.md).
        let velocity = -self.k0 * (self.desired - target) + target_velocity;
        let out = (self.desired, velocity);
        self.desired += velocity * dt;
        out
    }

    /// Distance from `p` to the path polyline, moved to the last tick's time (m); infinite
    /// without a path.
    pub fn deviation(&self, p: &Vector3<f64>) -> f64 {
        let p = &(p - self.shift);
        match self.count {
            0 => f64::INFINITY,
            1 => (p - self.points[0]).norm(),
            n => (1..n)
                .map(|i| {
                    let (a, b) = (self.points[i - 1], self.points[i]);
                    let ab = b - a;
                    let len2 = ab.norm_squared();
                    let f = if len2 > 0.0 {
                        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    (p - (a + ab * f)).norm()
                })
                .fold(f64::INFINITY, f64::min),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use trocar_shared::PathKind;

    fn square() -> TaskPath {
        // An L: 0.1 m along x, then 0.1 m along y.
        TaskPath::new(
            3,
            PathKind::Custom,
            1,
            &[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.1, 0.0]],
        )
    }

    #[test]
    fn points_are_interpolated_by_arc_length() {
        let mut f = PathFollower::new(0, 10.0, 5.0);
        f.set_path(&square());
        let (p, d) = f.point_at(0.25);
        assert!((p - Vector3::new(0.05, 0.0, 0.0)).norm() < 1e-12, "{p}");
        assert!((d - Vector3::new(0.2, 0.0, 0.0)).norm() < 1e-12, "{d}");
        let (p, _) = f.point_at(0.75);
        assert!((p - Vector3::new(0.1, 0.05, 0.0)).norm() < 1e-12, "{p}");
        assert!((f.point_at(1.0).0 - Vector3::new(0.1, 0.1, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn deviation_is_the_distance_to_the_nearest_segment() {
        let mut f = PathFollower::new(3, 10.0, 5.0);
        assert!(f.deviation(&Vector3::zeros()).is_infinite());
        f.set_path(&square());
        assert!((f.deviation(&Vector3::new(0.05, 0.002, 0.0)) - 0.002).abs() < 1e-12);
        assert!((f.deviation(&Vector3::new(0.103, 0.05, 0.0)) - 0.003).abs() < 1e-12);
        assert!((f.deviation(&Vector3::new(0.1, 0.1, 0.004)) - 0.004).abs() < 1e-12);
    }

    #[test]
    fn other_path_ids_are_ignored() {
        let mut f = PathFollower::new(7, 10.0, 5.0);
        f.set_path(&square());
        assert!(!f.has_path());
    }

    #[test]
    fn desired_converges_onto_a_moving_path() {
        // A path that translates at 10 mm/s (a breathing board): X_d must ride on it.
        let mut f = PathFollower::new(0, 4.0, 20.0);
        let v = Vector3::new(0.0, 0.0, 0.01);
        let dt = 1e-3;
        // Teleop starts 5 mm off the path; the path is published 30 ms after its capture.
        f.start(&Vector3::new(0.0, 0.0, 0.005), 0.0);
        let mut worst_late: f64 = 0.0;
        let latency_ns = 30_000_000u64;
        for k in 0..6000u64 {
            let t = k as f64 * dt;
            let now_ns = 1_000_000_000 + k * 1_000_000;
            let capture_ns = now_ns - latency_ns;
            let shift = v * (t - latency_ns as f64 * 1e-9);
            let pts: Vec<[f64; 3]> = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.1, 0.0]]
                .iter()
                .map(|p| (Vector3::from(*p) + shift).into())
                .collect();
            f.set_path(&TaskPath::new(3, PathKind::Custom, capture_ns, &pts));
            let (xd, _) = f.desired(t, now_ns, dt, &v, false);
            assert_eq!(f.on_path(t), t >= APPROACH_S);
            if t > APPROACH_S + 0.2 {
                worst_late = worst_late.max(f.deviation(&xd));
            }
        }
        assert!(worst_late < 2e-4, "X_d leaves the moving path by {worst_late} m");
    }
}
