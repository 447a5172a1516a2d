//! Swivel-angle safety force (002 eq. 6 and the F_ψ cases): keeps the arm plane inside a safe
//! band [ψ_minf, ψ_maxf] chosen for the operating room, while the nurse may move it freely inside.
//!
//! Departures from 002 (docs/controllers.md):
//! - 002 multiplies a signed magnitude k_ψ(ψ_lim ∓ ρ − ψ) − d_ψψ̇ by a direction that already
//!   carries sgn(ψ_mid − ψ), so both boundaries push the same way. We use one signed scalar
//!   f = k_ψ(ψ_target − ψ) − d_ψψ̇ along the elbow's swivel direction ê_ψ (the direction the
//!   elbow moves when ψ increases), which is restoring at both ends.
//! - 002 switches the force on at the band edge with a step k_ψρ. We switch it on ρ *before* the
//!   edge and aim at that point (ψ_target = ψ_minf + ρ or ψ_maxf − ρ), so the force starts at
//!   zero and is continuous: zero inside [ψ_minf + ρ, ψ_maxf − ρ], restoring outside.

use nalgebra::Vector3;

/// The safe swivel band and the spring-damper that defends it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SwivelSpring {
    /// ψ_minf (rad): lower edge of the safe band.
    pub min: f64,
    /// ψ_maxf (rad): upper edge of the safe band.
    pub max: f64,
    /// ρ (rad): margin inside the band where the force starts.
    pub margin: f64,
    /// k_ψ (N of elbow force per rad), 002 Table I: 150 (and d_ψ = 5).
    pub stiffness: f64,
    /// d_ψ (N·s/rad): damping on ψ̇ outside the active band.
    pub damping: f64,
}

impl SwivelSpring {
    /// Signed swivel force f (N along ê_ψ): 0 inside the active band, restoring outside.
    pub fn force_magnitude(&self, psi: f64, psi_dot: f64) -> f64 {
        let low = self.min + self.margin;
        let high = self.max - self.margin;
        if psi < low {
            self.stiffness * (low - psi) - self.damping * psi_dot
        } else if psi > high {
            self.stiffness * (high - psi) - self.damping * psi_dot
        } else {
            0.0
        }
    }

    /// Whether ψ is inside the safe band proper.
    pub fn contains(&self, psi: f64) -> bool {
        psi >= self.min && psi <= self.max
    }
}

/// Direction the elbow moves when ψ increases: ê_ψ = û × (E − S)/‖·‖, û = SW/‖SW‖ (rotation of
/// the arm plane about the shoulder–wrist axis; matches the sign of `Model::swivel`).
pub fn elbow_swivel_direction(shoulder: &Vector3<f64>, elbow: &Vector3<f64>, wrist: &Vector3<f64>) -> Vector3<f64> {
    let u = (wrist - shoulder).normalize();
    let d = u.cross(&(elbow - shoulder));
    let n = d.norm();
    if n < 1e-12 {
        Vector3::zeros()
    } else {
        d / n
    }
}

/// F_ψ on the elbow (N, base frame).
pub fn swivel_force(
    band: &SwivelSpring,
    psi: f64,
    psi_dot: f64,
    shoulder: &Vector3<f64>,
    elbow: &Vector3<f64>,
    wrist: &Vector3<f64>,
) -> Vector3<f64> {
    elbow_swivel_direction(shoulder, elbow, wrist) * band.force_magnitude(psi, psi_dot)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn band() -> SwivelSpring {
        SwivelSpring {
            min: -0.5,
            max: 0.5,
            margin: 0.06,
            stiffness: 150.0,
            damping: 5.0,
        }
    }

    #[test]
    fn zero_inside_the_band_and_restoring_outside() {
        let b = band();
        for psi in [-0.44, -0.2, 0.0, 0.3, 0.44] {
            assert_eq!(b.force_magnitude(psi, 0.3), 0.0, "ψ = {psi}");
        }
        assert!(b.force_magnitude(-0.6, 0.0) > 0.0, "below: pushes ψ up");
        assert!(b.force_magnitude(0.6, 0.0) < 0.0, "above: pushes ψ down");
        assert!((b.force_magnitude(0.6, 0.0) + 150.0 * 0.16).abs() < 1e-12);
        // Continuous at the activation point.
        assert!(b.force_magnitude(0.44 + 1e-9, 0.0).abs() < 1e-6);
        // Damping opposes the swivel velocity outside.
        assert!(b.force_magnitude(0.6, 1.0) < b.force_magnitude(0.6, 0.0));
    }

    #[test]
    fn elbow_direction_is_the_motion_of_increasing_swivel() {
        // Arm plane = x-z plane; S at origin, W on +z: increasing ψ rotates about +z.
        let s = Vector3::zeros();
        let w = Vector3::new(0.0, 0.0, 0.8);
        let e = Vector3::new(0.2, 0.0, 0.4);
        let d = elbow_swivel_direction(&s, &e, &w);
        assert!((d - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
    }
}
