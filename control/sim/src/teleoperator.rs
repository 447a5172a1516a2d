//! A scripted teleoperator: master positions X_r(t) along the papers' task paths, the
//! master→slave mapping `ˢT_m` with motion scaling, and the interpolation of 001 eq. 15.
//!
//! Paths (master frame, offsets X_r(t) in m; t in s):
//! - `Fixed`: X_r = 0 (002 fixed-pose experiment, 001 Fig. 10).
//! - `Line` (000 Sec. 3): X_r = v t, paper v = (0.013, 0.1, 0.0095) m/s.
//! - `SineSweep` (000 Sec. 3): X_r = (v t, A sin(2π f t), 0), paper v = 0.1 m/s, A = 0.05 m, f = 2 Hz.
//! - `Helix` (000 Sec. 3): X_r = ((r₀ + ṙ t) cos(2π f t), (r₀ + ṙ t) sin(2π f t), v_z t), paper
//!   r₀ = 0.025 m, ṙ = 0.02 m/s, f = 4 Hz, v_z = 0.02 m/s (X_r(0) ≠ 0: the 2.5 cm start offset is
//!   what the eq. 15 interpolation smooths).
//! - `HalfEllipse`, `Sine`, `Triangle` (002 Sec. IV, "around 8.0 cm × 15.0 cm on the horizontal
//!   plane"): a curve of width W along x and height H along y in the master's horizontal plane,
//!   traversed there and back with a smooth (cosine) timing of period T per pass, starting at
//!   X_r = 0. Half ellipse `(W/2 (1 − cos πs), H sin πs)`; sine `(W s, H/2 sin(2π k s))`; triangle
//!   `(W s, H·tri(k s))` with k waves, s ∈ [0, 1].
//!
//! Mapping: `X_t = p_a + σ R X_r`, `Ẋ_t = σ R Ẋ_r` (σ the motion scale, R the master→slave
//! rotation, p_a the anchor: the initial tip plus an optional offset), i.e. `ˢT_m` of 001 eq. 15
//! with scaling. Eq. 15 as printed, `X_d = −k₀ (X − ˢT_m X_r) + ˢT_m Ẋ_r`, has a velocity on the
//! right and a position on the left; we read it as the first-order interpolation
//! `Ẋ_d = −k₀ (X_d − X_t) + Ẋ_t` (X_d, not the measured X, so the reference does not inherit the
//! tracking error and E_X = X_d − X stays a pure tracking measure), integrated at the control rate.

use nalgebra::{Matrix3, Vector3};
use std::f64::consts::{PI, TAU};

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TaskPath {
    Fixed,
    Line {
        velocity: Vector3<f64>,
    },
    SineSweep {
        speed: f64,
        amplitude: f64,
        frequency: f64,
    },
    Helix {
        radius: f64,
        radius_rate: f64,
        frequency: f64,
        climb: f64,
    },
    HalfEllipse {
        width: f64,
        height: f64,
        period: f64,
    },
    Sine {
        width: f64,
        height: f64,
        period: f64,
        waves: f64,
    },
    Triangle {
        width: f64,
        height: f64,
        period: f64,
        waves: f64,
    },
}

/// Smooth there-and-back progress s ∈ [0, 1] with period T per pass, and ds/dt.
pub fn ping_pong(t: f64, period: f64) -> (f64, f64) {
    let phase = (t / period).max(0.0);
    let pass = phase.floor();
    let f = phase - pass;
    let s = 0.5 * (1.0 - (PI * f).cos());
    let ds = 0.5 * PI * (PI * f).sin() / period;
    if (pass as u64).is_multiple_of(2) {
        (s, ds)
    } else {
        (1.0 - s, -ds)
    }
}

/// Triangle wave 0 → 1 → 0 over one unit of x, and its slope.
fn triangle(x: f64) -> (f64, f64) {
    let f = x - x.floor();
    if f < 0.5 {
        (2.0 * f, 2.0)
    } else {
        (2.0 - 2.0 * f, -2.0)
    }
}

impl TaskPath {
    /// Master offset X_r(t) and velocity Ẋ_r(t).
    pub fn sample(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        match *self {
            TaskPath::Fixed => (Vector3::zeros(), Vector3::zeros()),
            TaskPath::Line { velocity } => (velocity * t, velocity),
            TaskPath::SineSweep {
                speed,
                amplitude,
                frequency,
            } => {
                let w = TAU * frequency;
                let (s, c) = (w * t).sin_cos();
                (
                    Vector3::new(speed * t, amplitude * s, 0.0),
                    Vector3::new(speed, amplitude * w * c, 0.0),
                )
            }
            TaskPath::Helix {
                radius,
                radius_rate,
                frequency,
                climb,
            } => {
                let w = TAU * frequency;
                let (s, c) = (w * t).sin_cos();
                let r = radius + radius_rate * t;
                (
                    Vector3::new(r * c, r * s, climb * t),
                    Vector3::new(radius_rate * c - r * w * s, radius_rate * s + r * w * c, climb),
                )
            }
            TaskPath::HalfEllipse { width, height, period } => {
                let (s, ds) = ping_pong(t, period);
                let (sn, cs) = (PI * s).sin_cos();
                (
                    Vector3::new(0.5 * width * (1.0 - cs), height * sn, 0.0),
                    Vector3::new(0.5 * width * PI * sn, height * PI * cs, 0.0) * ds,
                )
            }
            TaskPath::Sine {
                width,
                height,
                period,
                waves,
            }
            | TaskPath::Triangle {
                width,
                height,
                period,
                waves,
            } => {
                let (s, ds) = ping_pong(t, period);
                // y(s) = H·w(k s) with w the sine (about 0, amplitude ½) or triangle (0 … 1) wave.
                let (w, slope) = if matches!(self, TaskPath::Sine { .. }) {
                    let (sn, cs) = (TAU * waves * s).sin_cos();
                    (0.5 * sn, 0.5 * TAU * cs)
                } else {
                    triangle(waves * s)
                };
                (
                    Vector3::new(width * s, height * w, 0.0),
                    Vector3::new(width, height * slope * waves, 0.0) * ds,
                )
            }
        }
    }
}

/// The teleoperator and the eq. 15 interpolation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Teleoperator {
    pub path: TaskPath,
    /// Motion scale σ and master→slave rotation R.
    pub scale: f64,
    pub rotation: Matrix3<f64>,
    /// Anchor p_a (slave base frame).
    pub anchor: Vector3<f64>,
    /// Interpolation gain k₀ (1/s).
    pub k0: f64,
    /// After this time the master holds still (path time freezes).
    pub hold_after: f64,
    /// Interpolated desired tip X_d and Ẋ_d.
    pub desired: Vector3<f64>,
    pub desired_velocity: Vector3<f64>,
}

impl Teleoperator {
    /// Starts with X_d = `tip0` (the initial tip).
    pub fn new(
        path: TaskPath,
        scale: f64,
        rotation: Matrix3<f64>,
        anchor: Vector3<f64>,
        k0: f64,
        hold_after: f64,
        tip0: Vector3<f64>,
    ) -> Self {
        let mut t = Self {
            path,
            scale,
            rotation,
            anchor,
            k0,
            hold_after,
            desired: tip0,
            desired_velocity: Vector3::zeros(),
        };
        t.desired_velocity = t.rate(0.0);
        t
    }

    /// Slave target X_t(t) = p_a + σ R X_r(t) and Ẋ_t.
    pub fn target(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let held = t >= self.hold_after;
        let (x, v) = self.path.sample(t.min(self.hold_after));
        let v = if held { Vector3::zeros() } else { v };
        (
            self.anchor + self.rotation * x * self.scale,
            self.rotation * v * self.scale,
        )
    }

    fn rate(&self, t: f64) -> Vector3<f64> {
        let (xt, vt) = self.target(t);
        -(self.desired - xt) * self.k0 + vt
    }

    /// Advance X_d from `t` to `t + dt` (the rate is evaluated at `t`).
    pub fn advance(&mut self, t: f64, dt: f64) {
        self.desired += self.desired_velocity * dt;
        self.desired_velocity = self.rate(t + dt);
    }
}
