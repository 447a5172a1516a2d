//! Recorded robot flange poses T_base_flange (maps flange-frame points into the robot base
//! frame), read from CSV.
//!
//! Columns (by header name, any order, metres):
//! `x_m,y_m,z_m` and the rotation either as a unit quaternion `qw,qx,qy,qz` or as KUKA
//! `a_deg,b_deg,c_deg` (R = Rz(A)·Ry(B)·Rx(C), the KRC's ABC convention). An optional `label`
//! (or `image`) column names the pose; the hand-eye command matches it to an image file name.

use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::table::{Table, TableError};

/// One recorded flange pose.
#[derive(Debug, Clone, PartialEq)]
pub struct FlangePose {
    /// `label`/`image` column, or the 1-based row number.
    pub label: String,
    /// Line in the file (for messages).
    pub line: usize,
    pub t_base_flange: Isometry3<f64>,
}

const EXPECTED: &str = "[label|image,] x_m,y_m,z_m, then qw,qx,qy,qz or a_deg,b_deg,c_deg";

/// KUKA ABC (degrees): R = Rz(A)·Ry(B)·Rx(C).
pub fn kuka_abc(a_deg: f64, b_deg: f64, c_deg: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a_deg.to_radians())
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), b_deg.to_radians())
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), c_deg.to_radians())
}

pub fn load_flange_poses(path: &Path) -> Result<Vec<FlangePose>, TableError> {
    parse_flange_poses(&Table::load(path)?)
}

pub fn parse_flange_poses(t: &Table) -> Result<Vec<FlangePose>, TableError> {
    let xyz = [
        t.column("x_m", EXPECTED)?,
        t.column("y_m", EXPECTED)?,
        t.column("z_m", EXPECTED)?,
    ];
    let quaternion = t.has("qw");
    let rot: Vec<usize> = if quaternion {
        ["qw", "qx", "qy", "qz"]
            .iter()
            .map(|c| t.column(c, EXPECTED))
            .collect::<Result<_, _>>()?
    } else {
        ["a_deg", "b_deg", "c_deg"]
            .iter()
            .map(|c| t.column(c, EXPECTED))
            .collect::<Result<_, _>>()?
    };
    let label = t.header.iter().position(|h| h == "label" || h == "image");
    let mut out = Vec::with_capacity(t.rows.len());
    for (k, row) in t.rows.iter().enumerate() {
        let p = Vector3::new(t.number(row, xyz[0])?, t.number(row, xyz[1])?, t.number(row, xyz[2])?);
        let r = if quaternion {
            let q = Quaternion::new(
                t.number(row, rot[0])?,
                t.number(row, rot[1])?,
                t.number(row, rot[2])?,
                t.number(row, rot[3])?,
            );
            // A quaternion far from unit length is a units or column-order mistake, not noise.
            let n = q.norm();
            if (n - 1.0).abs() > 1e-3 {
                return Err(t.row_error(
                    row.0,
                    format!("quaternion (qw,qx,qy,qz) has norm {n:.6}, expected 1 (column order or units?)"),
                ));
            }
            UnitQuaternion::from_quaternion(q)
        } else {
            kuka_abc(t.number(row, rot[0])?, t.number(row, rot[1])?, t.number(row, rot[2])?)
        };
        out.push(FlangePose {
            label: label.map_or_else(|| (k + 1).to_string(), |c| row.1[c].clone()),
            line: row.0,
            t_base_flange: Isometry3::from_parts(Translation3::from(p), r),
        });
    }
    Ok(out)
}

/// Writes poses in the quaternion format (for synthetic data sets and round trips).
pub fn to_csv(poses: &[FlangePose]) -> String {
    let mut s = String::from("label,x_m,y_m,z_m,qw,qx,qy,qz\n");
    for p in poses {
        let t = p.t_base_flange.translation.vector;
        let q = p.t_base_flange.rotation;
        s += &format!(
            "{},{:.9},{:.9},{:.9},{:.12},{:.12},{:.12},{:.12}\n",
            p.label, t.x, t.y, t.z, q.w, q.i, q.j, q.k
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_and_kuka_abc_rows_parse_and_bad_rows_are_named() {
        let t = Table::parse("label,x_m,y_m,z_m,qw,qx,qy,qz\nimg1.png,0.1,0.2,0.3,1,0,0,0\n", "p.csv").unwrap();
        let p = parse_flange_poses(&t).unwrap();
        assert_eq!(p[0].label, "img1.png");
        assert_eq!(p[0].t_base_flange.translation.vector, Vector3::new(0.1, 0.2, 0.3));
        let t = Table::parse("x_m,y_m,z_m,a_deg,b_deg,c_deg\n0,0,0,90,0,0\n", "k.csv").unwrap();
        let p = parse_flange_poses(&t).unwrap();
        let x = p[0].t_base_flange.rotation * Vector3::x();
        assert!((x - Vector3::y()).norm() < 1e-12, "A rotates about z: {x}");
        let t = Table::parse("x_m,y_m,z_m,qw,qx,qy,qz\n0,0,0,2,0,0,0\n", "n.csv").unwrap();
        let e = parse_flange_poses(&t).unwrap_err().to_string();
        assert!(e.contains("n.csv line 2") && e.contains("norm"), "{e}");
        let t = Table::parse("x_m,y_m,qw\n0,0,1\n", "m.csv").unwrap();
        assert!(parse_flange_poses(&t).unwrap_err().to_string().contains("`z_m`"));
    }
}
