//! Trocar registration from recorded tool-shaft lines: a thin wrapper around the daemon's solver
//! ([`trocar_model::registration::register_trocar`]) — one solver for both, so the lab's
//! offline check and the daemon's hands-on registration cannot disagree.
//!
//! The wrapper adds what an offline report needs and the allocation-free solver does not
//! return: per-line distances and which lines were rejected. The solver's inliers are exactly
//! the lines within its final threshold of the trocar, so they are the `inliers` lines closest
//! to it; the wrapper recovers their indices by sorting the distances (ties at the threshold
//! are the only ambiguity, and they do not change the point).
//!
//! Lines CSV (metres, base frame): `px_m,py_m,pz_m` (a point on the shaft, e.g. the flange)
//! and `dx,dy,dz` (the shaft direction, any length); optional `label`.

use std::path::Path;

use nalgebra::Vector3;
use serde::Serialize;
use trocar_model::registration::{register_trocar, RegistrationConfig, RegistrationError, ShaftLine};

use crate::table::{Table, TableError};

const EXPECTED: &str = "[label,] px_m,py_m,pz_m,dx,dy,dz";

pub fn load_lines(path: &Path) -> Result<Vec<ShaftLine>, TableError> {
    parse_lines(&Table::load(path)?)
}

pub fn parse_lines(t: &Table) -> Result<Vec<ShaftLine>, TableError> {
    let cols: Vec<usize> = ["px_m", "py_m", "pz_m", "dx", "dy", "dz"]
        .iter()
        .map(|c| t.column(c, EXPECTED))
        .collect::<Result<_, _>>()?;
    t.rows
        .iter()
        .map(|row| {
            let v = cols
                .iter()
                .map(|&c| t.number(row, c))
                .collect::<Result<Vec<f64>, _>>()?;
            let direction = Vector3::new(v[3], v[4], v[5]);
            if direction.norm() < 1e-9 {
                return Err(t.row_error(row.0, "shaft direction (dx,dy,dz) is zero"));
            }
            Ok(ShaftLine {
                point: Vector3::new(v[0], v[1], v[2]),
                direction,
            })
        })
        .collect()
}

/// The registration with its per-line report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrocarReport {
    /// Base frame, m.
    pub trocar_m: [f64; 3],
    pub residual_rms_mm: f64,
    pub residual_max_mm: f64,
    pub spread_deg: f64,
    pub lines: usize,
    pub inliers: usize,
    /// 0-based indices (data rows) of the rejected lines.
    pub rejected: Vec<usize>,
    /// Distance of every line to the trocar, mm.
    pub distance_mm: Vec<f64>,
}

/// Registers the trocar with the daemon's solver and reports per-line distances and outliers.
pub fn register(lines: &[ShaftLine], cfg: &RegistrationConfig) -> Result<TrocarReport, RegistrationError> {
    let mut work = lines.to_vec();
    let r = register_trocar(&mut work, cfg)?;
    // `work` now holds unit directions, as the distances need.
    let distance_mm: Vec<f64> = work
        .iter()
        .map(|l| {
            let v = r.trocar - l.point;
            (v - l.direction * l.direction.dot(&v)).norm() * 1e3
        })
        .collect();
    let mut order: Vec<usize> = (0..work.len()).collect();
    order.sort_by(|&a, &b| distance_mm[a].total_cmp(&distance_mm[b]));
    let mut rejected: Vec<usize> = order[r.inliers..].to_vec();
    rejected.sort_unstable();
    Ok(TrocarReport {
        trocar_m: r.trocar.into(),
        residual_rms_mm: r.residual_rms_mm,
        residual_max_mm: r.residual_max_mm,
        spread_deg: r.spread_deg,
        lines: work.len(),
        inliers: r.inliers,
        rejected,
        distance_mm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Shaft lines through `trocar` within a 25° cone, shaft points jittered by `noise_m` RMS.
    fn lines(trocar: Vector3<f64>, n: usize, noise_m: f64, seed: u64) -> Vec<ShaftLine> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let tilt = rng.random_range(0.0f64..25.0).to_radians();
                let az = rng.random_range(0.0..std::f64::consts::TAU);
                let d = Vector3::new(tilt.sin() * az.cos(), tilt.sin() * az.sin(), -tilt.cos());
                let noise = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0) * noise_m * 3f64.sqrt());
                ShaftLine {
                    point: trocar - d * rng.random_range(0.1..0.3) + noise,
                    direction: d * 2.0,
                }
            })
            .collect()
    }

    #[test]
    fn recovers_a_known_trocar_within_half_a_millimetre_and_names_the_outliers() {
        let trocar = Vector3::new(0.35, -0.12, 0.08);
        let mut set = lines(trocar, 120, 0.3e-3, 21);
        let outliers = [3usize, 40, 77, 101];
        for &i in &outliers {
            set[i].point += Vector3::new(0.03, -0.02, 0.0);
        }
        let r = register(&set, &RegistrationConfig::default()).expect("well-conditioned");
        let err_mm = (Vector3::from(r.trocar_m) - trocar).norm() * 1e3;
        assert!(err_mm < 0.5, "trocar off by {err_mm:.3} mm");
        for i in outliers {
            assert!(r.rejected.contains(&i), "outlier {i} kept: {:?}", r.rejected);
        }
        assert_eq!(r.inliers + r.rejected.len(), 120);
        assert!(r.rejected.len() <= 8, "{:?}", r.rejected);
        assert!(r.distance_mm[3] > 10.0 && r.residual_rms_mm < 1.0);
    }

    #[test]
    fn refuses_parallel_shaft_lines() {
        let set: Vec<ShaftLine> = (0..40)
            .map(|i| ShaftLine {
                point: Vector3::new(0.3, 0.001 * f64::from(i), 0.1),
                direction: Vector3::new(0.0, 0.0, -1.0),
            })
            .collect();
        let e = register(&set, &RegistrationConfig::default()).unwrap_err();
        assert!(matches!(e, RegistrationError::IllConditioned { .. }), "{e}");
    }

    #[test]
    fn lines_csv_errors_name_line_and_column() {
        let t = Table::parse("px_m,py_m,pz_m,dx,dy,dz\n0,0,0,0,0,1\n0,0,0,0,x,1\n", "l.csv").unwrap();
        let e = parse_lines(&t).unwrap_err().to_string();
        assert!(e.contains("l.csv line 3, column `dy`"), "{e}");
        let t = Table::parse("px_m,py_m,pz_m,dx,dy,dz\n0,0,0,0,0,0\n", "z.csv").unwrap();
        assert!(parse_lines(&t).unwrap_err().to_string().contains("z.csv line 2"));
    }
}
