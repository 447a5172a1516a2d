//! Optional tissue contact at the tool tip: a plane `n̂·(x − x₀) = 0` (n̂ pointing out of the
//! tissue, toward the tool) with a one-sided spring-damper on the penetration
//! `δ = n̂·(x₀ − x_tip) > 0`: `F = (K δ − D n̂·ẋ_tip)⁺ n̂`, for admittance tests (000 eq. 14).

use super::plant::JointLoad;
use nalgebra::{Matrix3, SVector, Vector3};
use trocar_model::{Data, Model};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tissue {
    pub point: Vector3<f64>,
    pub normal: Vector3<f64>,
    pub stiffness: f64,
    pub damping: f64,
    /// Force on the tip of the last sub-step (N).
    pub force: Vector3<f64>,
}

impl Tissue {
    pub fn new(point: Vector3<f64>, normal: Vector3<f64>, stiffness: f64, damping: f64) -> Self {
        Self {
            point,
            normal: normal.normalize(),
            stiffness,
            damping,
            force: Vector3::zeros(),
        }
    }

    /// Contact force at the tip; adds it (and its damping while in contact) to `load`.
    pub fn apply(
        &mut self,
        model: &Model<7>,
        data: &Data<7>,
        qd: &SVector<f64, 7>,
        tool_body: usize,
        load: &mut JointLoad,
    ) -> Vector3<f64> {
        self.force = Vector3::zeros();
        let tip = model.tip_placement(data).trans;
        let depth = self.normal.dot(&(self.point - tip));
        if depth > 0.0 {
            let jac = model.point_position_jacobian(data, Some(tool_body), &tip);
            let vn = self.normal.dot(&(jac * qd));
            let magnitude = (self.stiffness * depth - self.damping * vn).max(0.0);
            self.force = self.normal * magnitude;
            let d = self.normal * self.normal.transpose() * self.damping;
            let damping: Option<&Matrix3<f64>> = if magnitude > 0.0 { Some(&d) } else { None };
            load.add_point_force(&jac, &self.force, damping);
        }
        self.force
    }
}
