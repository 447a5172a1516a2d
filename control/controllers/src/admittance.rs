//! Cartesian admittance model (000 eq. 14): F_ext = M_d r̈_e + D_d ṙ_e + K_d r_e with
//! r_e = r_1c − r_1d. A force on the tip shifts the commanded reference r_1c away from the
//! planned r_1d and springs it back when the force goes; without force r_1c = r_1d.
//! Integrated with semi-implicit Euler (velocity first), stable for dt·√(K_d/M_d) < 2.

use nalgebra::Vector3;

/// Diagonal M_d, D_d, K_d of the admittance model (000 eq. 14), per base-frame axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdmittanceGains {
    /// M_d: desired inertia (kg).
    pub mass: Vector3<f64>,
    /// D_d (N·s/m).
    pub damping: Vector3<f64>,
    /// K_d (N/m).
    pub stiffness: Vector3<f64>,
}

/// State of the admittance model: the offset r_e and its rate.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AdmittanceModel {
    /// r_e = r_1c − r_1d, base frame (m).
    pub offset: Vector3<f64>,
    /// ṙ_e (m/s).
    pub offset_rate: Vector3<f64>,
}

impl AdmittanceModel {
    /// Back to rest: r_e = ṙ_e = 0, so r_1c = r_1d.
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Advance by `dt` under the external tip force; returns (r_1c, ṙ_1c) for the planned
    /// reference (r_1d, ṙ_1d).
    pub fn step(
        &mut self,
        gains: &AdmittanceGains,
        force: &Vector3<f64>,
        dt: f64,
        planned: &Vector3<f64>,
        planned_rate: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let acc =
            (force - gains.damping.component_mul(&self.offset_rate) - gains.stiffness.component_mul(&self.offset))
                .component_div(&gains.mass);
        self.offset_rate += acc * dt;
        self.offset += self.offset_rate * dt;
        (planned + self.offset, planned_rate + self.offset_rate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_force_settles_at_force_over_stiffness_and_springs_back() {
        let g = AdmittanceGains {
            mass: Vector3::repeat(2.0),
            damping: Vector3::repeat(80.0),
            stiffness: Vector3::repeat(400.0),
        };
        let mut m = AdmittanceModel::default();
        let f = Vector3::new(4.0, -2.0, 0.0);
        for _ in 0..5000 {
            m.step(&g, &f, 1e-3, &Vector3::zeros(), &Vector3::zeros());
        }
        assert!((m.offset - f / 400.0).norm() < 1e-6);
        for _ in 0..5000 {
            m.step(&g, &Vector3::zeros(), 1e-3, &Vector3::zeros(), &Vector3::zeros());
        }
        assert!(m.offset.norm() < 1e-6);
    }
}
