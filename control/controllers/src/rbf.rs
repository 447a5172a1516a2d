//! RBF neural compensator (000 eqs. 19–21, 30–31): a Cartesian position offset r_nn = Ω ξ(Z)
//! added to the admittance reference so the tip reaches r_1c despite the shaft disturbance.
//!
//! Settings of 000 Sec. 3.0.2: 6 nodes with centres c = (−3, −1.5, 0, 1.5, 3, 3.5) and widths
//! b = 2; "6 nodes for each input dimension" is read as 6 nodes whose centre is c_i in every
//! input dimension (a full 6⁶ grid over (r, ṙ) would be 46 656 nodes). Learning rate γ = 0.2,
//! momentum/leakage ς = 0.05.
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

    /// Ω += dt · γ (e ξᵀ − ς Ω), e = r_1c − r_1.
    pub fn update(&mut self, settings: &RbfSettings<L>, xi: &SVector<f64, L>, error: &SVector<f64, 3>, dt: f64) {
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
}
