//! The frame chain base ← camera ← board ← trocar.
//!
//! p_base = T_base_cam · T_cam_board · p_board, with T_base_cam from the hand-eye calibration and
//! p_board the trocar's offset in the (OpenCV 4.6) board frame, from configuration or from the
//! daemon's trocar registration ([`FrameChain::set_trocar_in_board`]). Covariances are rotated
//! along the chain; T_base_cam is taken as exact (its error is a bias, not noise, and is reported
//! by the calibration).

use nalgebra::{Isometry3, Matrix3, Point3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameChain {
    pub t_base_cam: Isometry3<f64>,
    pub trocar_in_board: Point3<f64>,
}

impl FrameChain {
    pub fn new(t_base_cam: Isometry3<f64>, trocar_in_board: Point3<f64>) -> Self {
        FrameChain {
            t_base_cam,
            trocar_in_board,
        }
    }

    /// Replaces the board → trocar offset (e.g. from the daemon's trocar registration, given in
    /// the base frame): p_board = (T_base_cam · T_cam_board)⁻¹ · p_base.
    pub fn set_trocar_from_base(&mut self, t_cam_board: &Isometry3<f64>, p_base: &Point3<f64>) {
        self.trocar_in_board = (self.t_base_cam * t_cam_board).inverse() * p_base;
    }

    pub fn set_trocar_in_board(&mut self, p_board: Point3<f64>) {
        self.trocar_in_board = p_board;
    }

    /// Trocar in the camera frame.
    pub fn trocar_in_cam(&self, t_cam_board: &Isometry3<f64>) -> Point3<f64> {
        t_cam_board * self.trocar_in_board
    }

    /// Trocar in the robot base frame.
    pub fn trocar_in_base(&self, t_cam_board: &Isometry3<f64>) -> Point3<f64> {
        self.t_base_cam * self.trocar_in_cam(t_cam_board)
    }

    /// A camera-frame covariance expressed in the base frame: R Σ Rᵀ.
    pub fn cov_cam_to_base(&self, cov_cam: &Matrix3<f64>) -> Matrix3<f64> {
        let r = self.t_base_cam.rotation.to_rotation_matrix();
        r.matrix() * cov_cam * r.matrix().transpose()
    }

    /// A base-frame point in the camera frame (for drawing telemetry).
    pub fn base_to_cam(&self, p_base: &Point3<f64>) -> Point3<f64> {
        self.t_base_cam.inverse() * p_base
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn chain_composes_and_registration_inverts_it() {
        let t_base_cam = Isometry3::from_parts(
            Translation3::new(0.6, -0.1, 0.9),
            UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.1, 0.3),
        );
        let t_cam_board = Isometry3::from_parts(
            Translation3::new(0.02, 0.01, 0.45),
            UnitQuaternion::from_euler_angles(0.4, -0.2, 0.1),
        );
        let mut chain = FrameChain::new(t_base_cam, Point3::new(0.05, 0.03, 0.0));
        let p = chain.trocar_in_base(&t_cam_board);
        let manual = t_base_cam.transform_point(&t_cam_board.transform_point(&Point3::new(0.05, 0.03, 0.0)));
        assert!((p - manual).norm() < 1e-12);
        let target = p + Vector3::new(0.01, 0.0, 0.0);
        chain.set_trocar_from_base(&t_cam_board, &target);
        assert!((chain.trocar_in_base(&t_cam_board) - target).norm() < 1e-12);
        assert!((chain.base_to_cam(&target) - chain.trocar_in_cam(&t_cam_board)).norm() < 1e-12);
    }
}
