//! Adaptive fuzzy compensator (002 eqs. 11–14; 001 eqs. 19–23) with the bounded projection
//! update law of 001 eq. 21.
//!
//! Fuzzy basis (002 eq. 12): 7 rules; rule j uses the j-th membership function of every input:
//!   μ¹(x) = 1/(1 + e^{5(x+0.6)}), μ²…μ⁶(x) = e^{−½(x − c)²} for c = −0.4, −0.2, 0, 0.2, 0.4,
//!   μ⁷(x) = 1/(1 + e^{−5(x−0.6)}),
//!   ξ_j = Π_l μʲ(x_l) / Σ_k Π_l μᵏ(x_l)   (computed in the log domain: 14 factors underflow).
//!
//! Output f = Θ ξ (one row θ_iᵀ per compensated axis), applied as a task force τ = Jᵀ f.
//!
//! Update (consistent version of 002 eq. 13 / 001 eq. 21; docs/controllers.md):
//!   s_i = γ_i (p₁ e_i + p₂ ė_i),  e = x_d − x,  ė = ẋ_d − ẋ,  g_i = s_i ξ,
//!   θ̇_i = g_i                              if ‖θ_i‖ < M_θi or θ_iᵀg_i < 0,
//!   θ̇_i = g_i − θ_i θ_iᵀ g_i / ‖θ_i‖²      otherwise (projection onto the ball's tangent).
//! 002 defines E with −ẋ and applies τ_F = −JᵀΘξ; with e = x_d − x a positive error must grow a
//! force along +e, so the signs are e = x_d − x, ė = ẋ_d − ẋ and τ = +JᵀΘξ. 001 eq. 21 divides
//! by ‖θ̇_i‖² where the projection needs ‖θ_i‖², and tests γEPξᵀ < 0 where the inward test is
//! θ_iᵀ g_i < 0. "P = diag[14, 2]" (Table I) is the 2-vector P = (14, 2)ᵀ of 001 eq. 21.

use nalgebra::{SMatrix, SVector};

/// Number of fuzzy rules (membership functions per input).
pub const RULES: usize = 7;

/// Membership grade of input value `x` in rule `j` (0-based), 002 eq. 12.
#[inline]
pub fn membership(j: usize, x: f64) -> f64 {
    match j {
        0 => 1.0 / (1.0 + (5.0 * (x + 0.6)).exp()),
        6 => 1.0 / (1.0 + (-5.0 * (x - 0.6)).exp()),
        _ => {
            let c = -0.6 + 0.2 * j as f64;
            (-0.5 * (x - c) * (x - c)).exp()
        }
    }
}

fn log_membership(j: usize, x: f64) -> f64 {
    match j {
        // ln(1/(1+e^a)) = −softplus(a), computed stably.
        0 => -softplus(5.0 * (x + 0.6)),
        6 => -softplus(-5.0 * (x - 0.6)),
        _ => {
            let c = -0.6 + 0.2 * j as f64;
            -0.5 * (x - c) * (x - c)
        }
    }
}

#[inline]
fn softplus(a: f64) -> f64 {
    if a > 30.0 {
        a
    } else {
        a.exp().ln_1p()
    }
}

/// Normalised fuzzy basis ξ(x) ∈ R⁷ (sums to 1) for `I` inputs.
pub fn fuzzy_basis<const I: usize>(inputs: &SVector<f64, I>) -> SVector<f64, RULES> {
    let mut log = SVector::<f64, RULES>::zeros();
    for j in 0..RULES {
        log[j] = inputs.iter().map(|&x| log_membership(j, x)).sum();
    }
    let top = log.max();
    let mut xi = log.map(|l| (l - top).exp());
    let sum = xi.sum();
    xi /= sum;
    xi
}

/// Tuning of an adaptive fuzzy compensator with `O` outputs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FuzzyGains<const O: usize> {
    /// γ: adaptation rate per output.
    pub rate: SVector<f64, O>,
    /// P = (p₁, p₂): weights of the error and its rate.
    pub p: (f64, f64),
    /// M_θ: bound on each row norm ‖θ_i‖ (∞ disables the projection, as in 002).
    pub bound: SVector<f64, O>,
}

/// Adaptive weights Θ (O × 7): the compensator's explicit state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveFuzzy<const O: usize> {
    /// Θ: row θ_iᵀ gives compensated axis i's force f_i = θ_iᵀ ξ (N, or Nm for an orientation row).
    pub theta: SMatrix<f64, O, RULES>,
}

impl<const O: usize> Default for AdaptiveFuzzy<O> {
    fn default() -> Self {
        Self {
            theta: SMatrix::zeros(),
        }
    }
}

impl<const O: usize> AdaptiveFuzzy<O> {
    /// Forget what was learnt: Θ = 0.
    pub fn reset(&mut self) {
        self.theta = SMatrix::zeros();
    }

    /// Compensation f = Θ ξ.
    #[inline]
    pub fn output(&self, xi: &SVector<f64, RULES>) -> SVector<f64, O> {
        self.theta * xi
    }

    /// One Euler step of the bounded update law; `error` = x_d − x, `error_rate` = ẋ_d − ẋ.
    pub fn update(
        &mut self,
        gains: &FuzzyGains<O>,
        xi: &SVector<f64, RULES>,
        error: &SVector<f64, O>,
        error_rate: &SVector<f64, O>,
        dt: f64,
    ) {
        for i in 0..O {
            let s = gains.rate[i] * (gains.p.0 * error[i] + gains.p.1 * error_rate[i]);
            let mut row: SVector<f64, RULES> = self.theta.row(i).transpose();
            let g = xi * s;
            let norm2 = row.norm_squared();
            let bound = gains.bound[i];
            let inward = row.dot(&g) < 0.0;
            let rate = if norm2.sqrt() < bound || inward {
                g
            } else {
                g - row * (row.dot(&g) / norm2)
            };
            row += rate * dt;
            // The continuous law keeps ‖θ_i‖ ≤ M_θ; the Euler step may overshoot by O(dt²).
            let n = row.norm();
            if n > bound {
                row *= bound / n;
            }
            self.theta.set_row(i, &row.transpose());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_is_normalised_and_matches_the_direct_product() {
        let x = SVector::<f64, 3>::new(0.1, -0.3, 0.7);
        let xi = fuzzy_basis(&x);
        assert!((xi.sum() - 1.0).abs() < 1e-12);
        let direct: Vec<f64> = (0..RULES)
            .map(|j| x.iter().map(|&v| membership(j, v)).product())
            .collect();
        let total: f64 = direct.iter().sum();
        for j in 0..RULES {
            assert!((xi[j] - direct[j] / total).abs() < 1e-12);
        }
        // 14 inputs far out do not underflow to NaN.
        let far = SVector::<f64, 14>::repeat(40.0);
        assert!(fuzzy_basis(&far).iter().all(|v| v.is_finite()));
    }

    #[test]
    fn weights_grow_along_a_persistent_error_and_stay_bounded() {
        let gains = FuzzyGains {
            rate: SVector::<f64, 2>::repeat(0.3),
            p: (14.0, 2.0),
            bound: SVector::<f64, 2>::repeat(0.5),
        };
        let mut f = AdaptiveFuzzy::<2>::default();
        let xi = fuzzy_basis(&SVector::<f64, 3>::new(0.0, 0.1, 0.2));
        let e = SVector::<f64, 2>::new(0.01, -0.02);
        f.update(&gains, &xi, &e, &SVector::zeros(), 1e-3);
        let out = f.output(&xi);
        assert!(out[0] > 0.0 && out[1] < 0.0, "compensation along the error");
        for _ in 0..200_000 {
            f.update(&gains, &xi, &e, &SVector::zeros(), 1e-3);
        }
        for i in 0..2 {
            assert!(f.theta.row(i).norm() <= 0.5 + 1e-12, "row {i} bounded by M_θ");
        }
        assert!(
            f.theta.row(1).norm() > 0.49,
            "saturates at the bound under a persistent error"
        );
        // An error of the opposite sign moves the weights back inward.
        let before = f.theta.row(0).norm();
        f.update(&gains, &xi, &(-e), &SVector::zeros(), 1e-2);
        assert!(f.theta.row(0).norm() < before);
    }
}
