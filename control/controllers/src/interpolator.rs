//! Reference interpolation from the master (000 eq. 23, 001 eq. 15) and the master→slave map.
//!
//! 000 eq. 23 reads r_1d = −k₀(r_1 − r_1f) + ṙ_1f, a velocity on the left and a position on the
//! right; the consistent reading is a first-order reference filter
//!   ṙ_1d = −k₀ (r_1d − r_1f) + ṙ_1f,
//! driven by its own state r_1d (not the measured tip, which would feed tracking error back into
//! the reference). With the feed-forward ṙ_1f it tracks the master exactly once converged; k₀
//! only sets how fast an initial offset fades (k₀ = 0.1 /s in the papers). 001 eq. 15 is the same
//! with r_1f = ˢT_m X_r, the master position mapped into the robot base frame.

use nalgebra::{Matrix3, Vector3};

/// Master→slave transform with motion scaling (001 eq. 15): x_slave = origin + scale · R x_master.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MasterToSlave {
    /// R = ˢR_m: the master's axes expressed in the robot base frame.
    pub rotation: Matrix3<f64>,
    /// Base-frame point the master's origin maps to (m).
    pub origin: Vector3<f64>,
    /// Motion scaling: slave metres per master metre (0.5 halves the surgeon's motion).
    pub scale: f64,
}

impl MasterToSlave {
    /// Slave position x_slave = origin + scale · R x_master (base frame, m).
    pub fn position(&self, master: &Vector3<f64>) -> Vector3<f64> {
        self.origin + self.rotation * master * self.scale
    }

    /// Slave velocity ẋ_slave = scale · R ẋ_master (base frame, m/s).
    pub fn velocity(&self, master_velocity: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * master_velocity * self.scale
    }
}

/// The reference filter state r_1d.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceFilter {
    /// k₀ (1/s): rate at which an initial offset from the master fades.
    pub k0: f64,
    /// Filtered reference r_1d, base frame (m).
    pub position: Vector3<f64>,
    /// Its rate ṙ_1d from the last step (m/s).
    pub velocity: Vector3<f64>,
}

impl ReferenceFilter {
    /// A filter with gain `k0` (1/s) at rest at `start` (m).
    pub fn new(k0: f64, start: Vector3<f64>) -> Self {
        Self {
            k0,
            position: start,
            velocity: Vector3::zeros(),
        }
    }

    /// Put the filter at rest at `start` (m).
    pub fn reset(&mut self, start: Vector3<f64>) {
        self.position = start;
        self.velocity = Vector3::zeros();
    }

    /// One step toward the (mapped) master target and its velocity; returns (r_1d, ṙ_1d).
    pub fn step(
        &mut self,
        target: &Vector3<f64>,
        target_velocity: &Vector3<f64>,
        dt: f64,
    ) -> (Vector3<f64>, Vector3<f64>) {
        self.velocity = -(self.position - target) * self.k0 + target_velocity;
        self.position += self.velocity * dt;
        (self.position, self.velocity)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filter_tracks_a_moving_master_and_fades_an_initial_offset() {
        let mut f = ReferenceFilter::new(2.0, Vector3::new(0.01, 0.0, 0.0));
        let dt = 1e-3;
        for k in 0..10_000 {
            let t = k as f64 * dt;
            let target = Vector3::new(0.05 * t, 0.0, 0.0);
            f.step(&target, &Vector3::new(0.05, 0.0, 0.0), dt);
        }
        // After 10 s with k0 = 2 the 1 cm offset has decayed by e^-20.
        assert!((f.position.x - 0.05 * 10.0).abs() < 1e-4);
    }

    #[test]
    fn master_map_scales_and_rotates() {
        let m = MasterToSlave {
            rotation: Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
            origin: Vector3::new(0.5, 0.0, 0.3),
            scale: 0.5,
        };
        assert!((m.position(&Vector3::new(0.1, 0.0, 0.0)) - Vector3::new(0.5, 0.05, 0.3)).norm() < 1e-12);
    }
}
