//! Inertia-weighted pseudoinverse and dynamically consistent null-space projectors.
//!
//! For a task Jacobian J (M×N) and mass matrix M:
//! - Λ = (J M⁻¹ Jᵀ)⁻¹, the task-space inertia;
//! - J̄ = M⁻¹ Jᵀ Λ (N×M), the dynamically consistent (inertia-weighted) generalised inverse —
//!   000 eq. 18 writes it this way; 001 eq. 14 writes its transpose Λ J M⁻¹ and calls it J⁺_M;
//! - Nᵀ = I − Jᵀ J̄ᵀ (N×N, 001 eq. 13): torques Nᵀτ₀ produce no task acceleration,
//!   J M⁻¹ Nᵀ τ₀ = 0.
//!
//! Two-level hierarchy (001 eqs. 13, 17, 18): the tip task T, the RCM (wrist) task W in the
//! first null space, the swivel (elbow) task E in the second. 001 eq. 18 projects the elbow
//! force with I − J_Wᵀ J̄_Wᵀ alone, which keeps it off the wrist but not off the tip; we use
//! the stacked Jacobian [J_T; J_W] for the second level, so the elbow torque disturbs neither
//! higher-priority task (docs/controllers.md).

use nalgebra::{Cholesky, Const, DimMin, SMatrix};

/// Task-space quantities of one task at one configuration.
#[derive(Clone, Copy, Debug)]
pub struct TaskProjection<const M: usize, const N: usize> {
    /// Λ = (J M⁻¹ Jᵀ)⁻¹.
    pub task_inertia: SMatrix<f64, M, M>,
    /// J̄ = M⁻¹ Jᵀ Λ.
    pub jbar: SMatrix<f64, N, M>,
    /// Nᵀ = I − Jᵀ J̄ᵀ.
    pub nullspace_transpose: SMatrix<f64, N, N>,
}

/// Λ, J̄ and Nᵀ for `jac` given M⁻¹. `None` when J M⁻¹ Jᵀ is singular (J loses rank).
pub fn task_projection<const M: usize, const N: usize>(
    jac: &SMatrix<f64, M, N>,
    m_inv: &SMatrix<f64, N, N>,
) -> Option<TaskProjection<M, N>>
where
    Const<M>: DimMin<Const<M>, Output = Const<M>>,
{
    let m_inv_jt = m_inv * jac.transpose();
    let lambda_inv = jac * m_inv_jt;
    let chol = Cholesky::new(lambda_inv)?;
    let task_inertia = chol.inverse();
    let jbar = m_inv_jt * task_inertia;
    let nullspace_transpose = SMatrix::<f64, N, N>::identity() - jac.transpose() * jbar.transpose();
    Some(TaskProjection {
        task_inertia,
        jbar,
        nullspace_transpose,
    })
}

/// Inertia-weighted pseudoinverse J̄ = M⁻¹ Jᵀ (J M⁻¹ Jᵀ)⁻¹ (000 eq. 18).
pub fn inertia_weighted_pinv<const M: usize, const N: usize>(
    jac: &SMatrix<f64, M, N>,
    m_inv: &SMatrix<f64, N, N>,
) -> Option<SMatrix<f64, N, M>>
where
    Const<M>: DimMin<Const<M>, Output = Const<M>>,
{
    task_projection(jac, m_inv).map(|p| p.jbar)
}

/// Projectors of the two-level hierarchy: `first` = N_Tᵀ for the RCM torque (001 eq. 17),
/// `second` = N_{T,W}ᵀ for the swivel torque (001 eq. 18, with the stacked Jacobian).
#[derive(Clone, Copy, Debug)]
pub struct HierarchicalProjectors<const N: usize> {
    pub first: SMatrix<f64, N, N>,
    pub second: SMatrix<f64, N, N>,
}

/// Null-space projectors for a 3-D tip task `j_tip` and a 3-D wrist task `j_wrist`.
pub fn hierarchical_projectors<const N: usize>(
    j_tip: &SMatrix<f64, 3, N>,
    j_wrist: &SMatrix<f64, 3, N>,
    m_inv: &SMatrix<f64, N, N>,
) -> Option<HierarchicalProjectors<N>> {
    let first = task_projection(j_tip, m_inv)?.nullspace_transpose;
    let mut stacked = SMatrix::<f64, 6, N>::zeros();
    stacked.fixed_view_mut::<3, N>(0, 0).copy_from(j_tip);
    stacked.fixed_view_mut::<3, N>(3, 0).copy_from(j_wrist);
    let second = task_projection(&stacked, m_inv)?.nullspace_transpose;
    Some(HierarchicalProjectors { first, second })
}
