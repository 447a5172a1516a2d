//! Tool pivot calibration: the tool tip offset in the flange frame and the fixed pivot (divot)
//! in the base frame, from flange poses recorded while the tip rests in a divot.
//!
//! With the tip fixed, every pose i satisfies R_i p_tip + t_i = p_pivot, i.e. the linear system
//!
//! ```text
//! [R_i  −I] [p_tip; p_pivot] = −t_i          (3n × 6, stacked over the poses)
//! ```
//!
//! solved in the least-squares sense by SVD (the algebraic one-step method; vision-ipc §2.3).
//!
//! **Observability.** Eliminating p_pivot (= mean of R_i p_tip + t_i) leaves
//! C = (1/n) Σ (R_i − R̄)ᵀ(R_i − R̄) acting on p_tip. Rotations that all share one axis u leave
//! (R_i − R̄)u = 0: the tip is unobservable along u, and any answer would be arbitrary along it.
//! `√λ_min(C)` is, for small angles, the RMS rotation (rad) perpendicular to the worst
//! direction; below `min_rotation_spread_deg` the solver refuses instead of guessing.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, SymmetricEigen, Vector3};
use serde::Serialize;

/// Acceptance rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PivotConfig {
    pub min_poses: usize,
    /// Smallest rotation spread `√λ_min(C)` accepted, degrees.
    pub min_rotation_spread_deg: f64,
    /// Largest RMS residual accepted, mm (a slipping tip shows here).
    pub max_residual_mm: f64,
}

impl Default for PivotConfig {
    fn default() -> Self {
        PivotConfig {
            min_poses: 10,
            min_rotation_spread_deg: 5.0,
            max_residual_mm: 2.0,
        }
    }
}

/// A successful pivot calibration.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pivot {
    /// Tip in the flange frame, m.
    pub tip_in_flange_m: [f64; 3],
    /// Divot in the base frame, m.
    pub pivot_in_base_m: [f64; 3],
    pub residual_rms_mm: f64,
    pub residual_max_mm: f64,
    /// ‖R_i p_tip + t_i − p_pivot‖ per pose, mm.
    pub residual_per_pose_mm: Vec<f64>,
    pub rotation_spread_deg: f64,
    /// σ_max / σ_min of the stacked 3n × 6 system.
    pub condition_number: f64,
    pub poses: usize,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PivotError {
    #[error("{found} poses, at least {required} needed")]
    TooFewPoses { found: usize, required: usize },
    #[error("pose {index} is not finite")]
    InvalidPose { index: usize },
    #[error(
        "the flange rotations spread only {spread_deg:.2}° about the least-rotated axis (need ≥ {required_deg:.2}°): \
         the tip offset is unobservable along that axis; tilt the tool in two directions (±20° or more) around the divot"
    )]
    TooLittleRotation { spread_deg: f64, required_deg: f64 },
    #[error("residual {rms_mm:.2} mm RMS exceeds {limit_mm:.2} mm: the tip moved in the divot or the poses are wrong")]
    ResidualTooLarge { rms_mm: f64, limit_mm: f64 },
}

/// Rotation spread `√λ_min(C)` of the module doc, degrees.
pub fn rotation_spread_deg(poses: &[Isometry3<f64>]) -> f64 {
    let n = poses.len().max(1) as f64;
    let mean: Matrix3<f64> = poses
        .iter()
        .map(|p| p.rotation.to_rotation_matrix().into_inner())
        .sum::<Matrix3<f64>>()
        / n;
    let c: Matrix3<f64> = poses
        .iter()
        .map(|p| {
            let d = p.rotation.to_rotation_matrix().into_inner() - mean;
            d.transpose() * d
        })
        .sum::<Matrix3<f64>>()
        / n;
    SymmetricEigen::new(c).eigenvalues.min().max(0.0).sqrt().to_degrees()
}

/// Solves the stacked system of the module doc; `poses` are T_base_flange.
pub fn calibrate_pivot(poses: &[Isometry3<f64>], cfg: &PivotConfig) -> Result<Pivot, PivotError> {
    let required = cfg.min_poses.max(3);
    if poses.len() < required {
        return Err(PivotError::TooFewPoses {
            found: poses.len(),
            required,
        });
    }
    if let Some(index) = poses.iter().position(|p| {
        !(p.translation.vector.iter().all(|v| v.is_finite()) && p.rotation.coords.iter().all(|v| v.is_finite()))
    }) {
        return Err(PivotError::InvalidPose { index });
    }
    let spread = rotation_spread_deg(poses);
    if spread < cfg.min_rotation_spread_deg {
        return Err(PivotError::TooLittleRotation {
            spread_deg: spread,
            required_deg: cfg.min_rotation_spread_deg,
        });
    }
    let n = poses.len();
    let mut a = DMatrix::<f64>::zeros(3 * n, 6);
    let mut b = DVector::<f64>::zeros(3 * n);
    for (i, p) in poses.iter().enumerate() {
        let r = p.rotation.to_rotation_matrix().into_inner();
        a.fixed_view_mut::<3, 3>(3 * i, 0).copy_from(&r);
        a.fixed_view_mut::<3, 3>(3 * i, 3).copy_from(&(-Matrix3::identity()));
        b.fixed_rows_mut::<3>(3 * i).copy_from(&(-p.translation.vector));
    }
    let svd = a.clone().svd(true, true);
    let sv = &svd.singular_values;
    let condition_number = sv.max() / sv.min().max(f64::MIN_POSITIVE);
    // The spread check above guarantees full rank; eps only guards round-off.
    let x = svd.solve(&b, 1e-12).expect("SVD with U and Vᵀ computed");
    let tip = Vector3::new(x[0], x[1], x[2]);
    let pivot = Vector3::new(x[3], x[4], x[5]);
    let per_pose: Vec<f64> = poses
        .iter()
        .map(|p| (p * nalgebra::Point3::from(tip) - nalgebra::Point3::from(pivot)).norm() * 1e3)
        .collect();
    let rms = (per_pose.iter().map(|d| d * d).sum::<f64>() / n as f64).sqrt();
    let max = per_pose.iter().copied().fold(0.0, f64::max);
    if rms > cfg.max_residual_mm {
        return Err(PivotError::ResidualTooLarge {
            rms_mm: rms,
            limit_mm: cfg.max_residual_mm,
        });
    }
    Ok(Pivot {
        tip_in_flange_m: tip.into(),
        pivot_in_base_m: pivot.into(),
        residual_rms_mm: rms,
        residual_max_mm: max,
        residual_per_pose_mm: per_pose,
        rotation_spread_deg: spread,
        condition_number,
        poses: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Flange poses with the tip `tip` (flange frame) resting at `pivot` (base frame): the tool
    /// points down (−z base) and is tilted up to `tilt_deg` in any direction and spun about its
    /// axis; each flange position gets uniform noise of `noise_m` RMS per axis.
    fn pivot_poses(
        tip: Vector3<f64>,
        pivot: Vector3<f64>,
        n: usize,
        tilt_deg: f64,
        noise_m: f64,
        seed: u64,
    ) -> Vec<Isometry3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        (0..n)
            .map(|_| {
                let az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let tilt = rng.random_range(0.0..tilt_deg).to_radians();
                let spin = rng.random_range(-30.0f64..30.0).to_radians();
                let axis = nalgebra::Unit::new_normalize(Vector3::new(az.cos(), az.sin(), 0.0));
                let r = UnitQuaternion::from_axis_angle(&axis, tilt)
                    * down
                    * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), spin);
                let noise = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0) * noise_m * 3f64.sqrt());
                // R p_tip + t = pivot  ⇒  t = pivot − R p_tip.
                Isometry3::from_parts(Translation3::from(pivot - r * tip + noise), r)
            })
            .collect()
    }

    #[test]
    fn recovers_a_known_tool_offset_within_half_a_millimetre_under_noise() {
        let tip = Vector3::new(0.004, -0.012, 0.231);
        let pivot = Vector3::new(0.42, -0.18, 0.11);
        let poses = pivot_poses(tip, pivot, 60, 30.0, 0.2e-3, 11);
        let r = calibrate_pivot(&poses, &PivotConfig::default()).expect("well-conditioned pivot");
        let tip_err = (Vector3::from(r.tip_in_flange_m) - tip).norm() * 1e3;
        let pivot_err = (Vector3::from(r.pivot_in_base_m) - pivot).norm() * 1e3;
        assert!(
            tip_err < 0.5 && pivot_err < 0.5,
            "tip {tip_err:.3} mm, pivot {pivot_err:.3} mm: {r:?}"
        );
        // The residual sees the injected noise (≈ 0.35 mm 3-D RMS), not zero and not more.
        assert!(
            r.residual_rms_mm > 0.1 && r.residual_rms_mm < 0.6,
            "{}",
            r.residual_rms_mm
        );
        assert_eq!(r.residual_per_pose_mm.len(), 60);
        // Exact data is exact.
        let exact = calibrate_pivot(&pivot_poses(tip, pivot, 20, 30.0, 0.0, 3), &PivotConfig::default()).unwrap();
        assert!((Vector3::from(exact.tip_in_flange_m) - tip).norm() < 1e-9);
    }

    #[test]
    fn refuses_rotations_about_one_axis_and_too_few_poses() {
        let tip = Vector3::new(0.0, 0.0, 0.2);
        let pivot = Vector3::new(0.5, 0.0, 0.1);
        // Spinning the tool about its own axis only: the tip is unobservable along that axis.
        let spin: Vec<Isometry3<f64>> = (0..30)
            .map(|i| {
                let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), f64::from(i) * 0.2);
                Isometry3::from_parts(Translation3::from(pivot - r * tip), r)
            })
            .collect();
        let e = calibrate_pivot(&spin, &PivotConfig::default()).unwrap_err();
        assert!(matches!(e, PivotError::TooLittleRotation { .. }), "{e}");
        assert!(e.to_string().contains("tilt the tool in two directions"));
        let few = pivot_poses(tip, pivot, 4, 30.0, 0.0, 5);
        assert_eq!(
            calibrate_pivot(&few, &PivotConfig::default()),
            Err(PivotError::TooFewPoses { found: 4, required: 10 })
        );
    }

    #[test]
    fn refuses_a_tip_that_slipped() {
        let tip = Vector3::new(0.0, 0.0, 0.2);
        let mut poses = pivot_poses(tip, Vector3::new(0.5, 0.0, 0.1), 20, 30.0, 0.0, 6);
        poses.extend(pivot_poses(tip, Vector3::new(0.52, 0.0, 0.1), 20, 30.0, 0.0, 7));
        assert!(matches!(
            calibrate_pivot(&poses, &PivotConfig::default()),
            Err(PivotError::ResidualTooLarge { .. })
        ));
    }
}
