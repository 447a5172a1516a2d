//! Generalised-momentum external-torque observer (De Luca et al.; used by 000 to estimate the
//! tip force for the admittance model):
//!   p = M(q) q̇,  ṗ = τ + Cᵀ(q, q̇) q̇ − g(q) + τ_ext,
//!   r(t) = K_O [ p(t) − p(0) − ∫₀ᵗ (τ + Cᵀq̇ − g + r) ds ]  →  ṙ = K_O (τ_ext − r),
//! so r is τ_ext through a first-order filter with bandwidth K_O, without joint accelerations.
//! τ is the total joint torque acting on the links (on the LWR4+: the measured joint torque).

use nalgebra::{SMatrix, SVector};

/// The observer's state: the residual r ≈ τ_ext (Nm) and the momentum integral behind it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MomentumObserver<const N: usize> {
    /// K_O (1/s) per joint.
    pub gain: SVector<f64, N>,
    integral: SVector<f64, N>,
    initial_momentum: SVector<f64, N>,
    residual: SVector<f64, N>,
    started: bool,
}

impl<const N: usize> MomentumObserver<N> {
    /// An observer with bandwidth K_O = `gain` (1/s per joint); p(0) is taken at the first step.
    pub fn new(gain: SVector<f64, N>) -> Self {
        Self {
            gain,
            integral: SVector::zeros(),
            initial_momentum: SVector::zeros(),
            residual: SVector::zeros(),
            started: false,
        }
    }

    /// Restart: r = 0, and p(0) is taken again at the next step.
    pub fn reset(&mut self) {
        *self = Self::new(self.gain);
    }

    /// The current estimate of τ_ext.
    pub fn estimate(&self) -> SVector<f64, N> {
        self.residual
    }

    /// One step with the model's M, C, g at the measured state and the total joint torque.
    pub fn step(
        &mut self,
        mass: &SMatrix<f64, N, N>,
        coriolis: &SMatrix<f64, N, N>,
        gravity: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        torque: &SVector<f64, N>,
        dt: f64,
    ) -> SVector<f64, N> {
        let p = mass * qd;
        if !self.started {
            self.initial_momentum = p;
            self.started = true;
        }
        self.integral += (torque + coriolis.transpose() * qd - gravity + self.residual) * dt;
        self.residual = self.gain.component_mul(&(p - self.initial_momentum - self.integral));
        self.residual
    }
}
