//! Cartesian impedance (compliance) laws: a virtual spring-damper on the tip.
//!
//! - 3-D position (001 eq. 10 without the feed-forward terms, 000 eq. 28):
//!   F = K (x_d − x) + D (ẋ_d − ẋ).
//! - 6-D pose (002 eqs. 4–5): the potential V = ½ x̃ᵀ K x̃ with the orientation error taken as
//!   the rotation vector of R_d Rᵀ (axis·angle, base frame), so that ∂V/∂X is well defined on
//!   SO(3) instead of on Euler angles (002 differentiates Euler angles, which is singular and
//!   frame-dependent; the rotation vector is the standard consistent choice).
//!
//! The joint torque is τ = Jᵀ F with the matching rows of the geometric Jacobian.

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3, Vector6};

/// Diagonal stiffness and damping of a 3-D spring-damper.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gains3 {
    /// K per base-frame axis (N/m, or Nm/rad for an orientation).
    pub stiffness: Vector3<f64>,
    /// D per base-frame axis (N·s/m, or Nm·s/rad for an orientation).
    pub damping: Vector3<f64>,
}

impl Gains3 {
    /// The same stiffness and damping on all three axes.
    pub fn uniform(stiffness: f64, damping: f64) -> Self {
        Self {
            stiffness: Vector3::repeat(stiffness),
            damping: Vector3::repeat(damping),
        }
    }

    /// F = K (x_d − x) + D (ẋ_d − ẋ).
    #[inline]
    pub fn force(
        &self,
        x: &Vector3<f64>,
        xd: &Vector3<f64>,
        x_des: &Vector3<f64>,
        xd_des: &Vector3<f64>,
    ) -> Vector3<f64> {
        self.stiffness.component_mul(&(x_des - x)) + self.damping.component_mul(&(xd_des - xd))
    }
}

/// Rotation vector (axis · angle) of `r_des · rᵀ`: the base-frame rotation that takes the actual
/// orientation to the desired one.
#[inline]
pub fn orientation_error(r: &Matrix3<f64>, r_des: &Matrix3<f64>) -> Vector3<f64> {
    Rotation3::from_matrix_unchecked(r_des * r.transpose()).scaled_axis()
}

/// 6-D pose compliance (002 eqs. 4–5): wrench (force; moment) from the pose error and the
/// twist, with `gains_position` on the position rows and `gains_orientation` on the rotation.
#[inline]
#[allow(clippy::too_many_arguments)] // actual and desired pose and velocity, each named as in 002 eq. 4
pub fn pose_wrench(
    gains_position: &Gains3,
    gains_orientation: &Gains3,
    x: &Vector3<f64>,
    r: &Matrix3<f64>,
    twist: &Vector6<f64>,
    x_des: &Vector3<f64>,
    r_des: &Matrix3<f64>,
    xd_des: &Vector3<f64>,
) -> Vector6<f64> {
    let v = twist.fixed_rows::<3>(0).into_owned();
    let w = twist.fixed_rows::<3>(3).into_owned();
    let f = gains_position.force(x, &v, x_des, xd_des);
    let m = gains_orientation.stiffness.component_mul(&orientation_error(r, r_des))
        - gains_orientation.damping.component_mul(&w);
    Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z)
}

/// τ = Jᵀ F for a 3-row (position) Jacobian.
#[inline]
pub fn jacobian_transpose_torque<const M: usize, const N: usize>(
    jac: &SMatrix<f64, M, N>,
    force: &SVector<f64, M>,
) -> SVector<f64, N> {
    jac.transpose() * force
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn position_spring_pulls_toward_the_target_and_damps_velocity() {
        let g = Gains3::uniform(3000.0, 30.0);
        let f = g.force(
            &Vector3::new(0.0, 0.0, 0.0),
            &Vector3::new(0.1, 0.0, 0.0),
            &Vector3::new(0.001, -0.002, 0.0),
            &Vector3::zeros(),
        );
        assert!((f - Vector3::new(3.0 - 3.0, -6.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn orientation_error_is_the_rotation_vector_to_the_target() {
        let r = Rotation3::from_euler_angles(0.1, -0.2, 0.3).into_inner();
        let delta = Rotation3::from_scaled_axis(Vector3::new(0.02, -0.01, 0.03));
        let r_des = delta.into_inner() * r;
        assert!((orientation_error(&r, &r_des) - Vector3::new(0.02, -0.01, 0.03)).norm() < 1e-12);
        // At the target the moment vanishes; a small rotation gives a restoring moment along it.
        let g = Gains3::uniform(300.0, 3.5);
        let w = pose_wrench(
            &g,
            &g,
            &Vector3::zeros(),
            &r,
            &Vector6::zeros(),
            &Vector3::zeros(),
            &r_des,
            &Vector3::zeros(),
        );
        assert!((w.fixed_rows::<3>(3) - Vector3::new(6.0, -3.0, 9.0)).norm() < 1e-9);
    }
}
