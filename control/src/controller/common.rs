//! Small pieces every composed controller uses.

use super::arm::Joints;
use super::swivel_force::SwivelBand;
use crate::model::projector::task_projection;
use crate::model::{Data, Model};
use crate::sim::interface::SwivelBand as SafeBand;
use nalgebra::SMatrix;

/// Joint damping −D q̇ passed through `projector` (the lowest-priority null space), so it damps
/// the redundant motions (tool roll, leftover swivel) without touching the tasks.
pub fn null_space_damping(projector: &SMatrix<f64, 7, 7>, damping: &[f64; 7], qd: &Joints) -> Joints {
    projector * (-Joints::from_row_slice(damping).component_mul(qd))
}

/// Ĉ(q, q̇) q̇ from the controller's model when enabled (000 eq. 27; the KRC adds ĝ).
pub fn coriolis_feedforward(enabled: bool, model: &Model<7>, data: &mut Data<7>, q: &Joints, qd: &Joints) -> Joints {
    if enabled {
        model.coriolis_torque(data, q, qd)
    } else {
        Joints::zeros()
    }
}

/// Nᵀ of a task, identity if the task is degenerate (then nothing is projected away, and the
/// supervisor's limits are what protects the patient).
pub fn nullspace_or_identity<const M: usize>(
    jac: &SMatrix<f64, M, 7>,
    m_inv: &SMatrix<f64, 7, 7>,
) -> SMatrix<f64, 7, 7> {
    task_projection(jac, m_inv)
        .map(|p| p.nullspace_transpose)
        .unwrap_or_else(SMatrix::identity)
}

/// The swivel band of the inputs with the controller's spring-damper.
pub fn swivel_band(band: &SafeBand, gains: &super::gains::SwivelGains) -> SwivelBand {
    SwivelBand {
        min: band.min,
        max: band.max,
        margin: gains.rho,
        stiffness: gains.k_psi,
        damping: gains.d_psi,
    }
}

/// Stack a 3-row tip Jacobian and a 3-row wrist Jacobian.
pub fn stack(top: &SMatrix<f64, 3, 7>, bottom: &SMatrix<f64, 3, 7>) -> SMatrix<f64, 6, 7> {
    let mut s = SMatrix::<f64, 6, 7>::zeros();
    s.fixed_view_mut::<3, 7>(0, 0).copy_from(top);
    s.fixed_view_mut::<3, 7>(3, 0).copy_from(bottom);
    s
}

/// Millimetres per metre: the papers' adaptation gains are tuned for errors in mm.
pub const MM: f64 = 1000.0;
