//! Small pieces every composed controller uses.

use super::arm::{ArmState, Joints};
use super::swivel_force::SwivelSpring;
use crate::interface::SwivelBand;
use nalgebra::SMatrix;
use trocar_model::projector::task_projection;

/// Joint damping −D q̇ and the soft joint limits (`soft_limits.rs`) passed through `projector`
/// (the lowest-priority null space), so they damp the redundant motions (tool roll, leftover
/// swivel) and keep them off the end stops without touching the tasks. `soft_limits` false: the
/// damping alone (the ablation).
pub fn null_space_joint_terms(
    projector: &SMatrix<f64, 7, 7>,
    damping: &[f64; 7],
    soft_limits: bool,
    arm: &ArmState,
    qd: &Joints,
) -> Joints {
    let limits = if soft_limits {
        super::soft_limits::torque(&arm.limit_depth, qd)
    } else {
        Joints::zeros()
    };
    projector * (-Joints::from_row_slice(damping).component_mul(qd) + limits)
}

/// A spring whose stiffness ramps from 0 to `stiffness` over the first `width` of `depth` ≥ 0
/// (C¹ where it starts): k δ²/2w inside the ramp, k (δ − w/2) beyond; `width` 0 is the plain
/// spring k δ. Returns the spring force and the share of the full damping to apply at that
/// depth (δ/w inside the ramp, 1 beyond). The swivel onset and the soft joint limits use it.
pub fn ramped_spring(stiffness: f64, width: f64, depth: f64) -> (f64, f64) {
    if depth >= width {
        (stiffness * (depth - width / 2.0), 1.0)
    } else {
        (stiffness * depth * depth / (2.0 * width), depth / width)
    }
}

/// Ĉ(q, q̇) q̇ from the controller's model when enabled (000 eq. 27; the KRC adds ĝ).
pub fn coriolis_feedforward(enabled: bool, arm: &ArmState) -> Joints {
    if enabled {
        arm.coriolis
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
pub fn swivel_spring(band: &SwivelBand, gains: &super::gains::SwivelGains) -> SwivelSpring {
    SwivelSpring {
        min: band.min,
        max: band.max,
        margin: gains.rho,
        stiffness: gains.k_psi,
        damping: gains.d_psi,
        onset: gains.onset,
    }
}

/// The two rows of the wrist Jacobian perpendicular to the tool axis `u`: the RCM task only
/// constrains the shaft's lateral position (the wrist may slide along the shaft), so the stacked
/// tip + RCM task is 5 × 7 and full rank, where the 6-row stack is rank 5 for a straight tool.
pub fn lateral_rows(j_wrist: &SMatrix<f64, 3, 7>, u: &nalgebra::Vector3<f64>) -> SMatrix<f64, 2, 7> {
    let helper = if u.x.abs() < 0.9 {
        nalgebra::Vector3::x()
    } else {
        nalgebra::Vector3::y()
    };
    let b1 = u.cross(&helper).normalize();
    let b2 = u.cross(&b1);
    let mut out = SMatrix::<f64, 2, 7>::zeros();
    out.set_row(0, &(b1.transpose() * j_wrist));
    out.set_row(1, &(b2.transpose() * j_wrist));
    out
}

/// Stack the tip Jacobian (3 rows) and the lateral wrist rows (2 rows).
pub fn stack_lateral(top: &SMatrix<f64, 3, 7>, lateral: &SMatrix<f64, 2, 7>) -> SMatrix<f64, 5, 7> {
    let mut s = SMatrix::<f64, 5, 7>::zeros();
    s.fixed_view_mut::<3, 7>(0, 0).copy_from(top);
    s.fixed_view_mut::<2, 7>(3, 0).copy_from(lateral);
    s
}

/// Millimetres per metre: the papers' adaptation gains are tuned for errors in mm.
pub const MM: f64 = 1000.0;
