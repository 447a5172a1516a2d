//! The Coriolis matrix C(q, q̇) with Ṁ − 2C skew-symmetric (needed by the generalised-momentum
//! observer, which uses Cᵀq̇).
//!
//! Derivation (Echeandia & Wensing, "A numerical method for computing the Coriolis matrix",
//! 2021), with base-frame spatial quantities: M = Σᵢ Jᵢᵀ Iᵢ Jᵢ and
//!   C = Σᵢ Jᵢᵀ (Iᵢ J̇ᵢ + Bᵢ Jᵢ),  Bᵢ = ½[(vᵢ×*) Iᵢ − Iᵢ (vᵢ×) + (Iᵢvᵢ)×̄*],
//! where Jᵢ stacks the joint subspaces S₀..Sᵢ, J̇ᵢ stacks Ṡₖ = vₖ × Sₖ, and (f ×̄*) x = x ×* f.
//! Then Bᵢvᵢ = vᵢ ×* Iᵢvᵢ (so C q̇ equals the RNEA velocity terms) and İᵢ − 2Bᵢ = −(Iᵢvᵢ)×̄* is
//! skew, which makes Ṁ − 2C skew. For a chain, C_kj = S_kᵀ (I^c_m Ṡ_j + B^c_m S_j) with
//! m = max(k, j) and the composites I^c_m = Σ_{i≥m} Iᵢ, B^c_m = Σ_{i≥m} Bᵢ.

use super::multibody::{Data, Model};
use super::spatial::{force_bar_cross_matrix, motion_cross_force_matrix, skew, Force, Inertia, Motion};
use nalgebra::{Matrix6, SMatrix, SVector};

impl<const N: usize> Model<N> {
    /// Coriolis matrix C(q, q̇) (N×N) with C q̇ = Coriolis/centrifugal torques and Ṁ − 2C skew.
    pub fn coriolis_matrix(&self, data: &mut Data<N>, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        self.kinematics_and_inertias(data, q);
        self.body_velocities(data, qd);
        // Ṡ_j = v_j × S_j, kept in `accelerations` as scratch.
        for j in 0..N {
            data.accelerations[j] = data.velocities[j].cross(&data.subspaces[j]);
        }
        let mut c = SMatrix::<f64, N, N>::zeros();
        let mut composite = Inertia::ZERO;
        let mut b_composite = Matrix6::<f64>::zeros();
        for m in (0..N).rev() {
            let inertia = &data.inertias[m];
            let v = &data.velocities[m];
            composite = composite.add(inertia);
            b_composite += body_coriolis_operator(inertia, v);
            let s_m = data.subspaces[m];
            for j in 0..=m {
                let s_j = data.subspaces[j].to_vector();
                let f = composite
                    .apply(&data.accelerations[j])
                    .add(&Force::from_vector(&(b_composite * s_j)));
                // Row m, column j (j ≤ m) and column m, rows k ≤ m (using F_mm).
                c[(m, j)] = s_m.dot(&f);
                if j == m {
                    for k in 0..m {
                        c[(k, m)] = data.subspaces[k].dot(&f);
                    }
                }
            }
        }
        c
    }
}

/// Bᵢ = ½[(v×*) I − I (v×) + (I v)×̄*] as a 6×6 operator on (w, v) motion vectors.
fn body_coriolis_operator(inertia: &Inertia, v: &Motion) -> Matrix6<f64> {
    let i6 = inertia.to_matrix();
    let vx_star = motion_cross_force_matrix(v);
    // (v×) on motions = [[w×, 0], [v×, w×]]; I (v×) = I6 · that.
    let mut vx = Matrix6::<f64>::zeros();
    let wx = skew(&v.w);
    vx.fixed_view_mut::<3, 3>(0, 0).copy_from(&wx);
    vx.fixed_view_mut::<3, 3>(3, 0).copy_from(&skew(&v.v));
    vx.fixed_view_mut::<3, 3>(3, 3).copy_from(&wx);
    let momentum = inertia.apply(v);
    (vx_star * i6 - i6 * vx + force_bar_cross_matrix(&momentum)) * 0.5
}
