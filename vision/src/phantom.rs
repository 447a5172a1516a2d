//! Breathing phantom: the board pose as a function of time, with exact velocity.
//!
//! T_cam_board(t) = T_cam_board(0) · Trans(a · s(t)) with `a` the displacement amplitude in the
//! board frame (default −z, towards a camera facing the board: in the 4.6 board frame +z points
//! into the board) and s(t) the profile: `sine`: s = sin(2π f t); `lujan`: s = cos^{2n}(π f t)
//! (Lujan et al., Med. Phys. 1999 — the classic respiratory model, a sharp inhale and a long
//! exhale rest); `waveform`: breathing that is not a sine (`trocar_shared::respiration::Waveform`:
//! period and amplitude variability, sighs, drift, a breath hold, a ventilator's square-ish
//! flow; seeded, the same generator as the simulator's; its own `period_s` replaces
//! `frequency_hz`).

use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    Sine,
    Lujan { n: u32 },
    Waveform(trocar_shared::respiration::Waveform),
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Breathing {
    pub frequency_hz: f64,
    /// Peak displacement, board frame, m.
    pub amplitude_m: [f64; 3],
    pub profile: Profile,
}

impl Default for Breathing {
    fn default() -> Self {
        Breathing {
            frequency_hz: 0.25,
            amplitude_m: [0.0, 0.0, -0.005],
            profile: Profile::Sine,
        }
    }
}

impl Breathing {
    /// s(t) and ds/dt.
    pub fn shape(&self, t: f64) -> (f64, f64) {
        let f = self.frequency_hz;
        match self.profile {
            Profile::Sine => {
                let w = std::f64::consts::TAU * f;
                ((w * t).sin(), w * (w * t).cos())
            }
            Profile::Lujan { n } => {
                let n = n.max(1) as i32;
                let a = std::f64::consts::PI * f * t;
                let c = a.cos();
                let s = c.powi(2 * n);
                let ds = -(2 * n) as f64 * c.powi(2 * n - 1) * a.sin() * std::f64::consts::PI * f;
                (s, ds)
            }
            Profile::Waveform(w) => w.displacement(t),
        }
    }

    /// Board displacement in the board frame at t, and its rate.
    pub fn displacement(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let (s, ds) = self.shape(t);
        let a = Vector3::from(self.amplitude_m);
        (a * s, a * ds)
    }

    /// T_cam_board(t).
    pub fn pose_at(&self, rest: &Isometry3<f64>, t: f64) -> Isometry3<f64> {
        let (d, _) = self.displacement(t);
        rest * Translation3::from(d)
    }

    /// Velocity (camera frame) of a board-fixed point at t; rigid translation, so the same for
    /// every point.
    pub fn velocity_cam(&self, rest: &Isometry3<f64>, t: f64) -> Vector3<f64> {
        rest.rotation * self.displacement(t).1
    }

    /// Position (camera frame) of a board point at t.
    pub fn point_cam(&self, rest: &Isometry3<f64>, p_board: &Point3<f64>, t: f64) -> Point3<f64> {
        self.pose_at(rest, t) * p_board
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn velocity_is_the_derivative_of_position() {
        let irregular = trocar_shared::respiration::Waveform {
            period_cv: 0.2,
            sigh_every: 4,
            seed: 2,
            ..Default::default()
        };
        for profile in [Profile::Sine, Profile::Lujan { n: 2 }, Profile::Waveform(irregular)] {
            let b = Breathing {
                profile,
                ..Breathing::default()
            };
            let rest = Isometry3::translation(0.0, 0.0, 0.4);
            for &t in &[0.3, 1.1, 2.7] {
                let h = 1e-6;
                let p = Point3::new(0.05, 0.02, 0.0);
                let num = (b.point_cam(&rest, &p, t + h) - b.point_cam(&rest, &p, t - h)) / (2.0 * h);
                assert!((num - b.velocity_cam(&rest, t)).norm() < 1e-8);
            }
        }
    }
}
