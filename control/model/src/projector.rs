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

use nalgebra::SMatrix;

/// Task directions whose J M⁻¹ Jᵀ eigenvalue is below this fraction of the largest are treated
/// as lost (the task Jacobian is rank-deficient there) and left to the null space.
pub const RANK_TOLERANCE: f64 = 1e-9;

/// Task-space quantities of one task at one configuration.
#[derive(Clone, Copy, Debug)]
pub struct TaskProjection<const M: usize, const N: usize> {
    /// Λ = (J M⁻¹ Jᵀ)⁻¹ (pseudo-inverse where the task is rank-deficient).
    pub task_inertia: SMatrix<f64, M, M>,
    /// J̄ = M⁻¹ Jᵀ Λ.
    pub jbar: SMatrix<f64, N, M>,
    /// Nᵀ = I − Jᵀ J̄ᵀ.
    pub nullspace_transpose: SMatrix<f64, N, N>,
}

/// Λ, J̄ and Nᵀ for `jac` given M⁻¹. A rank-deficient task (a singular arm, or a stacked task
/// whose rows are dependent, like tip + wrist of a straight tool: with the tip held, the wrist
/// can only move on a sphere about it) gets the pseudo-inverse Λ = (J M⁻¹ Jᵀ)⁺, so that
/// J M⁻¹ Nᵀ = 0 and Nᵀ Nᵀ = Nᵀ still hold exactly. `None` only for a zero or non-finite task.
pub fn task_projection<const M: usize, const N: usize>(
    jac: &SMatrix<f64, M, N>,
    m_inv: &SMatrix<f64, N, N>,
) -> Option<TaskProjection<M, N>> {
    let m_inv_jt = m_inv * jac.transpose();
    let lambda_inv = jac * m_inv_jt;
    // Fast path: a well-conditioned task inverts by Cholesky; only a (nearly) rank-deficient one
    // pays for the eigendecomposition.
    let task_inertia = match cholesky_inverse(&lambda_inv) {
        Some(inv) => inv,
        None => symmetric_pseudo_inverse(&lambda_inv)?,
    };
    let jbar = m_inv_jt * task_inertia;
    let mut nullspace_transpose = -(jac.transpose() * jbar.transpose());
    for i in 0..N {
        nullspace_transpose[(i, i)] += 1.0;
    }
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
) -> Option<SMatrix<f64, N, M>> {
    task_projection(jac, m_inv).map(|p| p.jbar)
}

/// Projectors of the two-level hierarchy: `first` = N_Tᵀ for the RCM torque (001 eq. 17),
/// `second` = N_{T,W}ᵀ for the swivel torque (001 eq. 18, with the stacked Jacobian).
#[derive(Clone, Copy, Debug)]
pub struct HierarchicalProjectors<const N: usize> {
    /// N_Tᵀ = I − J_Tᵀ J̄_Tᵀ: joint torques through it leave the tip acceleration unchanged.
    pub first: SMatrix<f64, N, N>,
    /// N_{T,W}ᵀ = I − Jᵀ J̄ᵀ with J = [J_T; J_W]: leaves both tip and wrist accelerations unchanged.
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

/// Inverse of a symmetric positive definite matrix by Cholesky, `None` when a pivot falls below
/// [`RANK_TOLERANCE`] times the largest diagonal entry (then the caller takes the pseudo-inverse).
pub fn cholesky_inverse<const M: usize>(a: &SMatrix<f64, M, M>) -> Option<SMatrix<f64, M, M>> {
    let scale = (0..M).map(|i| a[(i, i)]).fold(0.0, f64::max);
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    let mut l = SMatrix::<f64, M, M>::zeros();
    for j in 0..M {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        // Written so that a NaN pivot also refuses.
        if d.is_nan() || d <= RANK_TOLERANCE * scale {
            return None;
        }
        let ljj = d.sqrt();
        l[(j, j)] = ljj;
        for i in (j + 1)..M {
            let mut v = a[(i, j)];
            for k in 0..j {
                v -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = v / ljj;
        }
    }
    // A⁻¹ = L⁻ᵀ L⁻¹: invert the triangle, then multiply.
    let mut linv = SMatrix::<f64, M, M>::zeros();
    for j in 0..M {
        linv[(j, j)] = 1.0 / l[(j, j)];
        for i in (j + 1)..M {
            let mut v = 0.0;
            for k in j..i {
                v -= l[(i, k)] * linv[(k, j)];
            }
            linv[(i, j)] = v / l[(i, i)];
        }
    }
    Some(linv.transpose() * linv)
}

/// Pseudo-inverse of a symmetric positive semi-definite matrix, by a cyclic Jacobi
/// eigendecomposition (fixed size, no allocation; M ≤ 6 converges in a handful of sweeps).
pub fn symmetric_pseudo_inverse<const M: usize>(a: &SMatrix<f64, M, M>) -> Option<SMatrix<f64, M, M>> {
    if !a.iter().all(|x| x.is_finite()) {
        return None;
    }
    let mut d = *a;
    let mut v = SMatrix::<f64, M, M>::zeros();
    for i in 0..M {
        v[(i, i)] = 1.0;
    }
    let scale = d.abs().max();
    if scale == 0.0 {
        return None;
    }
    for _sweep in 0..50 {
        let mut off = 0.0;
        for p in 0..M {
            for q in (p + 1)..M {
                off += d[(p, q)] * d[(p, q)];
            }
        }
        if off <= (1e-30 * scale) * scale {
            break;
        }
        for p in 0..M {
            for q in (p + 1)..M {
                let apq = d[(p, q)];
                if apq.abs() <= 1e-300 {
                    continue;
                }
                // Rotation that zeroes d[p][q] (Golub & Van Loan, Algorithm 8.4.1).
                let tau = (d[(q, q)] - d[(p, p)]) / (2.0 * apq);
                let t = tau.signum() / (tau.abs() + (1.0 + tau * tau).sqrt());
                let t = if tau == 0.0 { 1.0 } else { t };
                let c = 1.0 / (1.0 + t * t).sqrt();
                let s = t * c;
                for k in 0..M {
                    let (dkp, dkq) = (d[(k, p)], d[(k, q)]);
                    d[(k, p)] = c * dkp - s * dkq;
                    d[(k, q)] = s * dkp + c * dkq;
                }
                for k in 0..M {
                    let (dpk, dqk) = (d[(p, k)], d[(q, k)]);
                    d[(p, k)] = c * dpk - s * dqk;
                    d[(q, k)] = s * dpk + c * dqk;
                }
                for k in 0..M {
                    let (vkp, vkq) = (v[(k, p)], v[(k, q)]);
                    v[(k, p)] = c * vkp - s * vkq;
                    v[(k, q)] = s * vkp + c * vkq;
                }
            }
        }
    }
    let largest = (0..M).map(|i| d[(i, i)]).fold(f64::NEG_INFINITY, f64::max);
    if largest <= 0.0 {
        return None;
    }
    let mut out = SMatrix::<f64, M, M>::zeros();
    for k in 0..M {
        let lambda = d[(k, k)];
        if lambda > RANK_TOLERANCE * largest {
            let col = v.column(k);
            out += col * col.transpose() / lambda;
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    #[test]
    fn cholesky_inverse_inverts_and_refuses_singular() {
        let a = Matrix3::new(4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0);
        assert!((cholesky_inverse(&a).unwrap() * a - Matrix3::identity()).abs().max() < 1e-12);
        let u = nalgebra::Vector3::new(1.0, 2.0, -1.0);
        assert!(cholesky_inverse(&(u * u.transpose())).is_none());
    }

    #[test]
    fn pseudo_inverse_of_full_rank_is_the_inverse() {
        let a = Matrix3::new(4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0);
        let p = symmetric_pseudo_inverse(&a).unwrap();
        assert!((p * a - Matrix3::identity()).abs().max() < 1e-12);
    }

    #[test]
    fn pseudo_inverse_of_rank_deficient_satisfies_penrose_identities() {
        let u = nalgebra::Vector3::new(1.0, 2.0, -1.0);
        let w = nalgebra::Vector3::new(0.5, -1.0, 3.0);
        let a = u * u.transpose() * 2.0 + w * w.transpose(); // rank 2
        let p = symmetric_pseudo_inverse(&a).unwrap();
        assert!((a * p * a - a).abs().max() < 1e-10);
        assert!((p * a * p - p).abs().max() < 1e-10);
    }
}
