//! Trocar registration: where do the tool-shaft lines, recorded while the nurse pivots the tool
//! through the incision, intersect? (Hands-on registration, 002 Fig. 6; shared with the
//! calibration crate.)
//!
//! Each shaft line i is a point `aᵢ` (e.g. the flange) and a unit direction `dᵢ`. The point `p`
//! closest to all lines in the least-squares sense minimises `Σ ‖(I − dᵢdᵢᵀ)(p − aᵢ)‖²`, whose
//! normal equations are
//!
//! ```text
//! [Σ (I − dᵢdᵢᵀ)] p = Σ (I − dᵢdᵢᵀ) aᵢ          (3×3, symmetric ⪰ 0)
//! ```
//!
//! **Conditioning.** `M = (1/n) Σ (I − dᵢdᵢᵀ)` has eigenvalues in `[0, 1]`; its smallest one is
//! the mean `sin²` of the angle between the lines and the direction they agree on most. Parallel
//! lines give `λ_min = 0` (every point along them fits equally well), so the solver refuses sets
//! whose angular spread `asin(√λ_min)` is below the configured minimum instead of returning a
//! point anywhere along the shaft.
//!
//! **Outliers** (a shaft sample taken while the tool slipped out, a bad encoder read) are removed
//! by iterative 3-σ rejection: solve, measure each line's distance to `p`, keep lines within
//! `max(3σ, floor)`, solve again, until the inlier set stops changing. No allocation: the inlier
//! set is recomputed from the previous threshold instead of stored, so the solver can run inside
//! the control tick.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// One recorded tool-shaft line (robot base frame, m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShaftLine {
    /// A point on the shaft (e.g. the flange).
    pub point: Vector3<f64>,
    /// Shaft direction (normalised by the solver; need not be unit).
    pub direction: Vector3<f64>,
}

impl ShaftLine {
    /// Distance from `p` to this line (m). `direction` must be unit.
    fn distance(&self, p: &Vector3<f64>) -> f64 {
        let v = p - self.point;
        (v - self.direction * self.direction.dot(&v)).norm()
    }
}

/// Acceptance rules of a registration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RegistrationConfig {
    /// Fewest inlier lines accepted.
    pub min_lines: usize,
    /// Smallest angular spread of the lines (rad): below it the intersection is ill-conditioned.
    pub min_spread_rad: f64,
    /// Outlier threshold in standard deviations of the inlier residuals.
    pub outlier_sigma: f64,
    /// The threshold never drops below this (m), so exact data does not reject its own noise.
    pub outlier_floor_m: f64,
    /// Largest RMS residual of the inliers accepted (m).
    pub max_residual_m: f64,
    /// Rejection rounds.
    pub max_iterations: usize,
}

impl Default for RegistrationConfig {
    fn default() -> Self {
        Self {
            min_lines: 10,
            min_spread_rad: 5f64.to_radians(),
            outlier_sigma: 3.0,
            outlier_floor_m: 0.5e-3,
            max_residual_m: 2e-3,
            max_iterations: 10,
        }
    }
}

/// A successful registration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Registration {
    /// The trocar (least-squares intersection of the inlier lines), m, base frame.
    pub trocar: Vector3<f64>,
    /// RMS and largest distance of the inlier lines to `trocar`, mm.
    pub residual_rms_mm: f64,
    /// Largest distance of an inlier line to `trocar` (mm).
    pub residual_max_mm: f64,
    /// Lines within the final outlier threshold of `trocar`, used for the solution.
    pub inliers: usize,
    /// Lines rejected as outliers (the input lines minus `inliers`).
    pub rejected: usize,
    /// Angular spread `asin(√λ_min)` of the inliers, degrees.
    pub spread_deg: f64,
}

/// Why a line set was refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum RegistrationError {
    /// Fewer lines than `max(min_lines, 2)` to solve with, before or after outlier rejection.
    #[error("{found} shaft lines (after outlier rejection), at least {required} needed")]
    TooFewLines {
        /// Lines available (inliers, after rejection).
        found: usize,
        /// `max(min_lines, 2)`.
        required: usize,
    },
    /// A line has a non-finite point or direction, or a direction of norm below 1e-12.
    #[error("shaft line {index} is not finite or has zero direction")]
    InvalidLine {
        /// Index of the line in the input slice.
        index: usize,
    },
    /// The lines are too close to parallel: their angular spread `asin(√λ_min)` is below
    /// `min_spread_rad` (or the normal equations are singular), so the intersection is not
    /// located along the shaft.
    #[error(
        "ill-conditioned: the shaft lines spread only {spread_deg:.2}° (need ≥ {required_deg:.2}°); \
         pivot the tool further through the incision"
    )]
    IllConditioned {
        /// Angular spread of the lines (degrees; 0 when the normal equations are singular).
        spread_deg: f64,
        /// `min_spread_rad` in degrees.
        required_deg: f64,
    },
    /// The inliers' RMS distance to the solution exceeds `max_residual_m`: the lines do not
    /// pass through one point (the trocar moved, or the tool slipped during recording).
    #[error("residual {rms_mm:.2} mm RMS exceeds {limit_mm:.2} mm: the lines do not meet in one point")]
    ResidualTooLarge {
        /// RMS distance of the inlier lines to the solution (mm).
        rms_mm: f64,
        /// `max_residual_m` in mm.
        limit_mm: f64,
    },
}

/// Normal equations over the lines accepted by `keep`; returns (Σ(I − ddᵀ), Σ(I − ddᵀ)a, n).
fn accumulate(lines: &[ShaftLine], keep: impl Fn(&ShaftLine) -> bool) -> (Matrix3<f64>, Vector3<f64>, usize) {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    let mut n = 0;
    for line in lines.iter().filter(|l| keep(l)) {
        let proj = Matrix3::identity() - line.direction * line.direction.transpose();
        a += proj;
        b += proj * line.point;
        n += 1;
    }
    (a, b, n)
}

/// Solve with the conditioning check; `(p, spread_rad)`.
fn intersect(
    a: &Matrix3<f64>,
    b: &Vector3<f64>,
    n: usize,
    cfg: &RegistrationConfig,
) -> Result<(Vector3<f64>, f64), RegistrationError> {
    if n < cfg.min_lines.max(2) {
        return Err(RegistrationError::TooFewLines {
            found: n,
            required: cfg.min_lines.max(2),
        });
    }
    let m = a / n as f64;
    let lambda_min = SymmetricEigen::new(m).eigenvalues.min().clamp(0.0, 1.0);
    let spread = lambda_min.sqrt().asin();
    if spread < cfg.min_spread_rad {
        return Err(RegistrationError::IllConditioned {
            spread_deg: spread.to_degrees(),
            required_deg: cfg.min_spread_rad.to_degrees(),
        });
    }
    let p = m
        .try_inverse()
        .map(|inv| inv * (b / n as f64))
        .ok_or(RegistrationError::IllConditioned {
            spread_deg: 0.0,
            required_deg: cfg.min_spread_rad.to_degrees(),
        })?;
    Ok((p, spread))
}

/// RMS and max distance of the lines within `threshold` of `p`, and their number.
fn residuals(lines: &[ShaftLine], p: &Vector3<f64>, threshold: f64) -> (f64, f64, usize) {
    let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0);
    for d in lines.iter().map(|l| l.distance(p)).filter(|d| *d <= threshold) {
        sum += d * d;
        max = max.max(d);
        n += 1;
    }
    ((sum / n.max(1) as f64).sqrt(), max, n)
}

/// Least-squares intersection of `lines` with 3-σ outlier rejection and a conditioning check.
/// Directions are normalised here; `lines` is modified only in that. Allocation-free.
pub fn register_trocar(lines: &mut [ShaftLine], cfg: &RegistrationConfig) -> Result<Registration, RegistrationError> {
    for (index, line) in lines.iter_mut().enumerate() {
        let norm = line.direction.norm();
        let finite = line.point.iter().chain(line.direction.iter()).all(|x| x.is_finite());
        if !finite || norm < 1e-12 {
            return Err(RegistrationError::InvalidLine { index });
        }
        line.direction /= norm;
    }
    let lines: &[ShaftLine] = lines;
    let (a, b, n) = accumulate(lines, |_| true);
    let (mut p, mut spread) = intersect(&a, &b, n, cfg)?;
    let mut threshold = f64::INFINITY;
    let mut inliers = n;
    for _ in 0..cfg.max_iterations {
        let (rms, _, _) = residuals(lines, &p, threshold);
        let next = (cfg.outlier_sigma * rms).max(cfg.outlier_floor_m);
        let (a, b, count) = accumulate(lines, |l| l.distance(&p) <= next);
        let (p_next, spread_next) = intersect(&a, &b, count, cfg)?;
        let converged = count == inliers && (p_next - p).norm() < 1e-9;
        p = p_next;
        spread = spread_next;
        threshold = next;
        inliers = count;
        if converged {
            break;
        }
    }
    let (rms, max, inliers) = residuals(lines, &p, threshold);
    if rms > cfg.max_residual_m {
        return Err(RegistrationError::ResidualTooLarge {
            rms_mm: rms * 1e3,
            limit_mm: cfg.max_residual_m * 1e3,
        });
    }
    Ok(Registration {
        trocar: p,
        residual_rms_mm: rms * 1e3,
        residual_max_mm: max * 1e3,
        inliers,
        rejected: lines.len() - inliers,
        spread_deg: spread.to_degrees(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Lines through `trocar` pivoting within a `cone_deg` cone around −z, each shaft point moved
    /// by Gaussian-ish noise of `noise_m`.
    fn pivot_lines(trocar: Vector3<f64>, n: usize, cone_deg: f64, noise_m: f64, seed: u64) -> Vec<ShaftLine> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let tilt = rng.random_range(0.0..cone_deg).to_radians();
                let az = rng.random_range(0.0..std::f64::consts::TAU);
                let d = Vector3::new(tilt.sin() * az.cos(), tilt.sin() * az.sin(), -tilt.cos());
                let along = rng.random_range(-0.3..-0.1);
                let noise = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0) * noise_m * 3f64.sqrt());
                ShaftLine {
                    point: trocar + d * along + noise,
                    direction: d,
                }
            })
            .collect()
    }

    #[test]
    fn recovers_a_known_trocar_from_noisy_lines_with_outliers_within_half_a_millimetre() {
        let trocar = Vector3::new(-0.23, 0.48, 0.31);
        let mut lines = pivot_lines(trocar, 200, 20.0, 0.3e-3, 7);
        // 10 % gross outliers: the tool slipped, 2–5 cm off.
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        for line in lines.iter_mut().step_by(10) {
            line.point += Vector3::new(rng.random_range(0.02..0.05), rng.random_range(-0.05..-0.02), 0.0);
        }
        let r = register_trocar(&mut lines, &RegistrationConfig::default()).expect("well-conditioned set");
        let error_mm = (r.trocar - trocar).norm() * 1e3;
        assert!(error_mm < 0.5, "trocar off by {error_mm:.3} mm: {r:?}");
        assert!(r.rejected >= 20, "outliers kept: {r:?}");
        assert!(r.residual_rms_mm < 1.0, "{r:?}");
    }

    #[test]
    fn refuses_parallel_lines_as_ill_conditioned() {
        let mut lines: Vec<ShaftLine> = (0..50)
            .map(|i| ShaftLine {
                point: Vector3::new(0.1 + 1e-4 * f64::from(i), 0.2, 0.3),
                direction: Vector3::new(0.0, 0.0, 1.0),
            })
            .collect();
        let err = register_trocar(&mut lines, &RegistrationConfig::default()).unwrap_err();
        assert!(matches!(err, RegistrationError::IllConditioned { .. }), "{err}");
        assert!(err.to_string().contains("pivot the tool further"));
    }

    #[test]
    fn refuses_a_narrow_pivot_too_few_lines_and_non_finite_lines() {
        let trocar = Vector3::new(0.0, 0.5, 0.3);
        let mut narrow = pivot_lines(trocar, 100, 2.0, 0.0, 1);
        assert!(matches!(
            register_trocar(&mut narrow, &RegistrationConfig::default()),
            Err(RegistrationError::IllConditioned { .. })
        ));
        let mut few = pivot_lines(trocar, 5, 20.0, 0.0, 2);
        assert!(matches!(
            register_trocar(&mut few, &RegistrationConfig::default()),
            Err(RegistrationError::TooFewLines { found: 5, .. })
        ));
        let mut bad = pivot_lines(trocar, 30, 20.0, 0.0, 3);
        bad[4].direction = Vector3::new(f64::NAN, 0.0, 1.0);
        assert_eq!(
            register_trocar(&mut bad, &RegistrationConfig::default()),
            Err(RegistrationError::InvalidLine { index: 4 })
        );
    }

    #[test]
    fn refuses_lines_that_do_not_meet() {
        // Two bundles through points 3 cm apart: no single trocar.
        let mut lines = pivot_lines(Vector3::new(0.0, 0.5, 0.3), 40, 20.0, 0.0, 4);
        lines.extend(pivot_lines(Vector3::new(0.03, 0.5, 0.3), 40, 20.0, 0.0, 5));
        let cfg = RegistrationConfig {
            outlier_sigma: 100.0,
            ..RegistrationConfig::default()
        };
        assert!(matches!(
            register_trocar(&mut lines, &cfg),
            Err(RegistrationError::ResidualTooLarge { .. })
        ));
    }
}
