//! RBF neural compensator (000 eqs. 19–21, 30–31): a Cartesian position offset r_nn = Ω ξ(Z)
//! added to the admittance reference so the tip reaches r_1c despite the shaft disturbance.
//!
//! Settings of 000 Sec. 3.0.2: centres c = (−3, −1.5, 0, 1.5, 3, 3.5), widths b = 2, learning
//! rate γ = 0.2, momentum/leakage ς = 0.05. "6 nodes for each input dimension" is read
//! literally: every input dimension d has its own 6 one-dimensional nodes
//! ξ_{d,i} = exp(−(Z_d − c_i)² / b_i²) ([`rbf_basis_per_input`], 6 × 6 = 36 nodes for
//! Z = (r₁, ṙ₁)); a full 6⁶ grid would be 46 656 nodes, and 6 nodes on the diagonal c_i·1 of
//! the 6-D input space ([`rbf_basis`]) cover one line of it only. The centres are in units of
//! Z, so the caller scales r₁, ṙ₁ until ±3 spans the workspace (docs/controllers.md).
//!
//! Update (000 eq. 31 with the leakage sign fixed): Ω̇ = γ (e ξᵀ − ς Ω). The paper's `+ς Ω`
//! makes Ω grow exponentially without any error (unstable); σ-modification needs −ς Ω.

use nalgebra::{SMatrix, SVector};

/// Shape and learning law of an RBF network with `L` nodes (000 eqs. 21, 31).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RbfSettings<const L: usize> {
    /// c_i: centre of node i, the same in every input dimension (000 Sec. 3.0.2: −3 … 3.5).
    pub centres: SVector<f64, L>,
    /// b_i: width of node i (000: 2), in the units of the input Z.
    pub widths: SVector<f64, L>,
    /// γ: learning rate of the weight update.
    pub rate: f64,
    /// ς: leakage (σ-modification) of Ω̇ = γ (e ξᵀ − ς Ω), dimensionless.
    pub leakage: f64,
}

impl RbfSettings<6> {
    /// The settings of 000 Sec. 3.0.2.
    pub fn paper() -> Self {
        Self {
            centres: SVector::<f64, 6>::from_row_slice(&[-3.0, -1.5, 0.0, 1.5, 3.0, 3.5]),
            widths: SVector::<f64, 6>::repeat(2.0),
            rate: 0.2,
            leakage: 0.05,
        }
    }
}

/// Gaussian activations ξ_i(Z) = exp(−‖Z − c_i·1‖² / b_i²) (000 eq. 21).
pub fn rbf_basis<const I: usize, const L: usize>(settings: &RbfSettings<L>, z: &SVector<f64, I>) -> SVector<f64, L> {
    SVector::from_fn(|i, _| {
        let c = settings.centres[i];
        let d2: f64 = z.iter().map(|&x| (x - c) * (x - c)).sum();
        (-d2 / (settings.widths[i] * settings.widths[i])).exp()
    })
}

/// Per-input Gaussian activations (000 eq. 21 on each input dimension, "6 nodes for each input
/// dimension", 000 Sec. 3.0.2): ξ_{N·d + i}(Z) = exp(−(Z_d − c_i)² / b_i²) for input d < I and
/// node i < N; `L` must be I · N (checked at compile time).
pub fn rbf_basis_per_input<const I: usize, const N: usize, const L: usize>(
    settings: &RbfSettings<N>,
    z: &SVector<f64, I>,
) -> SVector<f64, L> {
    const { assert!(L == I * N, "L must be I * N") };
    SVector::from_fn(|k, _| {
        let (d, i) = (k / N, k % N);
        let x = z[d] - settings.centres[i];
        (-x * x / (settings.widths[i] * settings.widths[i])).exp()
    })
}

/// Weights Ω (3 × L): the network's explicit state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RbfNetwork<const L: usize> {
    /// Ω: one row per Cartesian axis, so r_nn = Ω ξ is a base-frame offset (m).
    pub weights: SMatrix<f64, 3, L>,
}

impl<const L: usize> Default for RbfNetwork<L> {
    fn default() -> Self {
        Self {
            weights: SMatrix::zeros(),
        }
    }
}

impl<const L: usize> RbfNetwork<L> {
    /// Forget what was learnt: Ω = 0.
    pub fn reset(&mut self) {
        self.weights = SMatrix::zeros();
    }

    /// r_nn = Ω ξ (000 eq. 30).
    #[inline]
    pub fn output(&self, xi: &SVector<f64, L>) -> SVector<f64, 3> {
        self.weights * xi
    }

    /// Ω += dt · γ (e ξᵀ − ς Ω), e = r_1c − r_1 (000 eq. 31, leakage sign fixed); only γ and ς
    /// of `settings` are used, so per-input networks (L = I · N) take their N-node settings.
    pub fn update<const N: usize>(
        &mut self,
        settings: &RbfSettings<N>,
        xi: &SVector<f64, L>,
        error: &SVector<f64, 3>,
        dt: f64,
    ) {
        self.weights += (error * xi.transpose() - self.weights * settings.leakage) * (settings.rate * dt);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_learn_a_persistent_error_and_leak_back_without_one() {
        let s = RbfSettings::paper();
        let mut net = RbfNetwork::<6>::default();
        let xi = rbf_basis(&s, &SVector::<f64, 3>::new(0.1, 0.4, 0.2));
        let e = SVector::<f64, 3>::new(0.002, 0.0, -0.001);
        for _ in 0..10_000 {
            net.update(&s, &xi, &e, 1e-3);
        }
        let out = net.output(&xi);
        assert!(out[0] > 0.0 && out[2] < 0.0, "offset along the error");
        let learned = net.weights.norm();
        for _ in 0..100_000 {
            net.update(&s, &xi, &SVector::zeros(), 1e-3);
        }
        assert!(net.weights.norm() < learned, "leakage with −ς Ω decays the weights");
    }

    #[test]
    fn per_input_nodes_approximate_a_function_of_position_that_diagonal_nodes_cannot() {
        // Two points that differ only in which input is 1.5: the diagonal nodes c_i·1 depend on
        // Σ_d (Z_d − c_i)², the same at both, so they can learn only the mean of the two targets;
        // the per-input nodes tell them apart and learn each.
        let s = RbfSettings {
            leakage: 0.0,
            ..RbfSettings::paper()
        };
        let points = [
            (
                SVector::<f64, 3>::new(1.5, 0.0, 0.0),
                SVector::<f64, 3>::new(0.004, 0.0, 0.0),
            ),
            (
                SVector::<f64, 3>::new(0.0, 1.5, 0.0),
                SVector::<f64, 3>::new(-0.002, 0.0, 0.0),
            ),
        ];
        let mut per_input = RbfNetwork::<18>::default();
        let mut diagonal = RbfNetwork::<6>::default();
        for k in 0..200_000 {
            let (z, target) = &points[(k / 500) % 2];
            let xi = rbf_basis_per_input::<3, 6, 18>(&s, z);
            let xd = rbf_basis(&s, z);
            per_input.update(&s, &xi, &(target - per_input.output(&xi)), 1e-3);
            diagonal.update(&s, &xd, &(target - diagonal.output(&xd)), 1e-3);
        }
        for (z, target) in &points {
            let e_per = (per_input.output(&rbf_basis_per_input::<3, 6, 18>(&s, z)) - target).norm();
            let e_diag = (diagonal.output(&rbf_basis(&s, z)) - target).norm();
            assert!(e_per < 2e-4, "per-input error {e_per} at {z:?}");
            assert!(e_diag > 2.5e-3, "diagonal error {e_diag} at {z:?}");
        }
    }
}
