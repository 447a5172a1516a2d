//! Soft joint limits (not in the papers). Inside the last [`ZONE_RAD`] before a joint limit a
//! spring pushes the joint back, starting at zero stiffness (C¹, like the swivel onset) and
//! damping motion toward the limit; every controller passes it through its deepest null space
//! with the joint damping, so it does not touch the tasks. Without it a controller that leaves
//! the swivel free (`decoupled`, `neural-admittance`, `dcac`, `ccc`) is pushed by the goals'
//! 20 N nurse until a wrist joint meets its end stop (docs/controllers.md, "Soft joint limits").

use super::arm::Joints;
use super::common::ramped_spring;
use trocar_model::JointLimits;

/// Width of the zone before each limit where the spring acts (rad).
pub const ZONE_RAD: f64 = 0.3;
/// Spring stiffness reached at the zone's end, per joint (Nm/rad): 25× the null-space joint
/// damping's scale (`DEFAULT_NULL_DAMPING`), so each joint's spring sits well below what its
/// inertia takes at 1 kHz.
pub const STIFFNESS: [f64; 7] = [100.0, 100.0, 50.0, 50.0, 60.0, 60.0, 0.5];
/// Damping of motion toward the limit at the zone's end, per joint (Nm·s/rad).
pub const DAMPING: [f64; 7] = [10.0, 10.0, 5.0, 5.0, 6.0, 6.0, 0.05];

/// Signed depth of each joint in its zone (rad): > 0 toward the upper limit, < 0 toward the lower,
/// 0 outside both zones (and for joints without position limits).
pub fn depth(q: &Joints, limits: &[JointLimits; 7]) -> Joints {
    Joints::from_fn(|i, _| {
        let (lower, upper) = (limits[i].lower + ZONE_RAD, limits[i].upper - ZONE_RAD);
        if q[i] > upper {
            q[i] - upper
        } else if q[i] < lower {
            q[i] - lower
        } else {
            0.0
        }
    })
}

/// The soft-limit torque at `depth` (from [`depth`]) and speed `qd`: −k δ|δ|/2w inside the zone
/// (δ ≤ w), −k(δ − w/2) sgn δ beyond, minus d·min(|δ|/w, 1)·q̇ while q̇ moves toward the limit.
pub fn torque(depth: &Joints, qd: &Joints) -> Joints {
    Joints::from_fn(|i, _| {
        let d = depth[i];
        if d == 0.0 {
            return 0.0;
        }
        let (spring, damping_share) = ramped_spring(STIFFNESS[i], ZONE_RAD, d.abs());
        let toward = if qd[i] * d > 0.0 { qd[i] } else { 0.0 };
        -spring * d.signum() - DAMPING[i] * damping_share * toward
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> [JointLimits; 7] {
        [JointLimits {
            lower: -2.0,
            upper: 2.0,
            velocity: 1.0,
            effort: 100.0,
        }; 7]
    }

    #[test]
    fn zero_away_from_the_limits_and_restoring_and_smooth_near_them() {
        let l = limits();
        let q = |x: f64| Joints::from_element(x);
        assert_eq!(depth(&q(1.69), &l), Joints::zeros());
        assert_eq!(torque(&depth(&q(0.0), &l), &q(1.0)), Joints::zeros());
        let near_upper = torque(&depth(&q(1.9), &l), &Joints::zeros());
        let near_lower = torque(&depth(&q(-1.9), &l), &Joints::zeros());
        assert!(near_upper.iter().all(|t| *t < 0.0) && near_lower.iter().all(|t| *t > 0.0));
        assert!((near_upper + near_lower).norm() < 1e-12, "symmetric");
        // Zero stiffness where the zone starts, full stiffness where it ends, continuous there.
        let slope = |x: f64| {
            (torque(&depth(&q(x + 1e-7), &l), &Joints::zeros())[0]
                - torque(&depth(&q(x - 1e-7), &l), &Joints::zeros())[0])
                / 2e-7
        };
        assert!(slope(1.7 + 1e-4).abs() < 0.1);
        assert!((slope(2.0 - 1e-4) + STIFFNESS[0]).abs() < 0.1 && (slope(2.0 + 1e-4) + STIFFNESS[0]).abs() < 0.1);
        // Damping only toward the limit.
        let d = depth(&q(1.9), &l);
        assert!(torque(&d, &q(1.0))[0] < near_upper[0]);
        assert_eq!(torque(&d, &q(-1.0))[0], near_upper[0]);
        // A joint without position limits is never pushed.
        let mut free = l;
        free[0] = JointLimits::UNLIMITED;
        assert_eq!(depth(&q(1e6), &free)[0], 0.0);
    }
}
