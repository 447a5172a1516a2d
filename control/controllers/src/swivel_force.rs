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
//! - Optionally (`onset` w > 0, not in 002) the spring's stiffness ramps from 0 to k_ψ over the
//!   first w past the activation point, and the damping with it: the force is then C¹ in ψ and
//!   continuous in ψ̇. With a stiff spring the elbow, arriving at the nurse's pace, is otherwise
//!   stopped within a few hundredths of a radian, and that deceleration leaks into the tip and
//!   the RCM through the elastic joints (docs/controllers.md, "Swivel onset").

use super::common::ramped_spring;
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
    /// w (rad): width of the soft onset past the activation point; 0 = 002's spring.
    pub onset: f64,
}

impl SwivelSpring {
    /// Signed swivel force f (N along ê_ψ): 0 inside the active band, restoring outside.
    pub fn force_magnitude(&self, psi: f64, psi_dot: f64) -> f64 {
        let low = self.min + self.margin;
        let high = self.max - self.margin;
        // δ ≥ 0: how far ψ is past the activation point; `restoring` points back into the band.
        let (depth, restoring) = if psi < low {
            (low - psi, 1.0)
        } else if psi > high {
            (psi - high, -1.0)
        } else {
            return 0.0;
        };
        // 002 eq. 6's spring k_ψ δ, or with an onset w a stiffness ramping 0 → k_ψ over [0, w].
        let (spring, damping_share) = ramped_spring(self.stiffness, self.onset, depth);
        restoring * spring - damping_share * self.damping * psi_dot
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
            onset: 0.0,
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
    fn a_soft_onset_is_smooth_at_both_ends_and_the_spring_beyond_it() {
        let w = 0.1;
        let b = SwivelSpring { onset: w, ..band() };
        let high = 0.44;
        // The force and its slope are continuous where the force starts (ψ = 0.44) and where
        // the ramp ends (0.54); 002's spring (onset 0) jumps in slope from 0 to k_ψ at 0.44.
        let slope = |s: &SwivelSpring, psi: f64| {
            (s.force_magnitude(psi + 1e-7, 0.0) - s.force_magnitude(psi - 1e-7, 0.0)) / 2e-7
        };
        for edge in [high, high + w] {
            let (below, above) = (slope(&b, edge - 1e-4), slope(&b, edge + 1e-4));
            assert!(
                (below - above).abs() < 150.0 * 2e-3 / w,
                "slope at {edge}: {below} vs {above}"
            );
        }
        assert!(slope(&b, high + 1e-4).abs() < 1.0, "starts with zero stiffness");
        assert!(
            (slope(&band(), high + 1e-4) + 150.0).abs() < 1e-3,
            "002's spring starts at k_ψ"
        );
        // Beyond the ramp: 002's spring shifted by w/2 (the force the ramp did not build).
        let psi = 0.6;
        assert!((b.force_magnitude(psi, 0.0) + 150.0 * (psi - high - w / 2.0)).abs() < 1e-12);
        // Symmetric at the lower edge.
        assert!((b.force_magnitude(-psi, 0.0) + b.force_magnitude(psi, 0.0)).abs() < 1e-12);
        // The damping ramps in with the stiffness: none at the activation point, half at w/2,
        // all of d_ψ beyond w.
        let damping = |s: &SwivelSpring, psi: f64| s.force_magnitude(psi, 0.0) - s.force_magnitude(psi, 1.0);
        assert!(damping(&b, high + 1e-9).abs() < 1e-6);
        assert!((damping(&b, high + w / 2.0) - 2.5).abs() < 1e-9);
        assert!((damping(&b, psi) - 5.0).abs() < 1e-12);
        assert!(
            (damping(&band(), high + 1e-9) - 5.0).abs() < 1e-12,
            "002's damping steps on"
        );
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
