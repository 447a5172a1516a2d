//! Augmented-reality task paths, defined in the board frame so they move with the patient.
//!
//! The three shapes of 002 Sec. IV (Fig. 8: half ellipse, sine, triangle; about 8 × 15 cm) are
//! generated in a 2-D path plane (u along the path's length, v across) placed in the board frame
//! by `origin_m` and the unit axes `u_axis`/`v_axis`; user polylines come from a text file with
//! one `x y z` (board frame, metres; commas or spaces) per line, `#` comments allowed.

use std::path::{Path, PathBuf};

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

/// A task path shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
pub enum PathShape {
    /// Upper half of an ellipse with the given full width (u) and height (v), m.
    HalfEllipse { width_m: f64, height_m: f64 },
    /// `periods` full sine periods over `length_m`, peak amplitude `amplitude_m`.
    Sine {
        length_m: f64,
        amplitude_m: f64,
        periods: f64,
    },
    /// Isosceles triangle outline (closed), base `base_m`, apex height `height_m`.
    Triangle { base_m: f64, height_m: f64 },
    /// Points from a file, board frame.
    Polyline { file: PathBuf },
}

/// One configured path: shape plus placement in the board frame.
// No `deny_unknown_fields`: serde does not support it together with `flatten`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskPathSpec {
    pub name: String,
    #[serde(flatten)]
    pub shape: PathShape,
    /// Start of the path plane's origin in the board frame, m.
    #[serde(default)]
    pub origin_m: [f64; 3],
    #[serde(default = "default_u")]
    pub u_axis: [f64; 3],
    #[serde(default = "default_v")]
    pub v_axis: [f64; 3],
    /// Points per generated shape (the wire message holds at most 48).
    #[serde(default = "default_samples")]
    pub samples: usize,
    /// BGR colour for the overlay.
    #[serde(default = "default_colour")]
    pub colour: [u8; 3],
}

fn default_u() -> [f64; 3] {
    [1.0, 0.0, 0.0]
}
// The 4.6 board frame has +y pointing down the image of a board facing the camera; −y makes
// "up" in the path plane look up on screen.
fn default_v() -> [f64; 3] {
    [0.0, -1.0, 0.0]
}
fn default_samples() -> usize {
    41
}
fn default_colour() -> [u8; 3] {
    [0, 200, 255]
}

#[derive(Debug, thiserror::Error)]
pub enum PathError {
    #[error("path `{name}`: field `{field}`: {reason}")]
    Field {
        name: String,
        field: &'static str,
        reason: String,
    },
    #[error("path `{name}`: polyline file {file}: {reason}")]
    File { name: String, file: String, reason: String },
}

impl TaskPathSpec {
    /// A path of `shape` with every other field at its config default.
    pub fn new(name: &str, shape: PathShape) -> Self {
        Self {
            name: name.into(),
            shape,
            origin_m: [0.0; 3],
            u_axis: default_u(),
            v_axis: default_v(),
            samples: default_samples(),
            colour: default_colour(),
        }
    }

    /// The path's points in the board frame.
    pub fn points_board(&self) -> Result<Vec<Point3<f64>>, PathError> {
        let field = |field, reason: &str| PathError::Field {
            name: self.name.clone(),
            field,
            reason: reason.into(),
        };
        let n = self.samples;
        if !(2..=10_000).contains(&n) {
            return Err(field("samples", "must be in 2..=10000"));
        }
        let u = Vector3::from(self.u_axis);
        let v = Vector3::from(self.v_axis);
        if (u.norm() - 1.0).abs() > 1e-6 || (v.norm() - 1.0).abs() > 1e-6 || u.dot(&v).abs() > 1e-6 {
            return Err(field("u_axis/v_axis", "must be orthonormal"));
        }
        let pos = |x: f64, name| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(field(name, "must be > 0"))
            }
        };
        let o = Point3::from(self.origin_m);
        let uv: Vec<(f64, f64)> = match &self.shape {
            PathShape::HalfEllipse { width_m, height_m } => {
                pos(*width_m, "width_m")?;
                pos(*height_m, "height_m")?;
                (0..n)
                    .map(|i| {
                        let th = std::f64::consts::PI * (1.0 - i as f64 / (n - 1) as f64);
                        (width_m / 2.0 * (1.0 + th.cos()), height_m * th.sin())
                    })
                    .collect()
            }
            PathShape::Sine {
                length_m,
                amplitude_m,
                periods,
            } => {
                pos(*length_m, "length_m")?;
                pos(*amplitude_m, "amplitude_m")?;
                pos(*periods, "periods")?;
                (0..n)
                    .map(|i| {
                        let s = i as f64 / (n - 1) as f64;
                        (s * length_m, amplitude_m * (std::f64::consts::TAU * periods * s).sin())
                    })
                    .collect()
            }
            PathShape::Triangle { base_m, height_m } => {
                pos(*base_m, "base_m")?;
                pos(*height_m, "height_m")?;
                let corners = [(0.0, 0.0), (base_m / 2.0, *height_m), (*base_m, 0.0), (0.0, 0.0)];
                resample(&corners, n)
            }
            PathShape::Polyline { file } => return self.read_polyline(file),
        };
        Ok(uv.into_iter().map(|(a, b)| o + u * a + v * b).collect())
    }

    fn read_polyline(&self, file: &Path) -> Result<Vec<Point3<f64>>, PathError> {
        let err = |reason: String| PathError::File {
            name: self.name.clone(),
            file: file.display().to_string(),
            reason,
        };
        let text = std::fs::read_to_string(file).map_err(|e| err(e.to_string()))?;
        let mut pts = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let vals: Result<Vec<f64>, _> = line
                .split(|c: char| c == ',' || c.is_whitespace())
                .filter(|s| !s.is_empty())
                .map(str::parse)
                .collect();
            match vals {
                Ok(v) if v.len() == 3 && v.iter().all(|x| x.is_finite()) => pts.push(Point3::new(v[0], v[1], v[2])),
                _ => return Err(err(format!("line {}: expected three numbers `x y z` in metres", i + 1))),
            }
        }
        if pts.len() < 2 {
            return Err(err("needs at least 2 points".into()));
        }
        Ok(pts)
    }
}

/// About `n` samples along a 2-D polyline, spaced by arc length, always including every corner
/// (so a triangle keeps its exact extent).
fn resample(corners: &[(f64, f64)], n: usize) -> Vec<(f64, f64)> {
    let seg: Vec<f64> = corners
        .windows(2)
        .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
        .collect();
    let total: f64 = seg.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    let mut out = Vec::with_capacity(n + corners.len());
    for (w, l) in corners.windows(2).zip(&seg) {
        let k = (((n - 1) as f64 * l / total).round() as usize).max(1);
        for i in 0..k {
            let a = i as f64 / k as f64;
            out.push((w[0].0 + a * (w[1].0 - w[0].0), w[0].1 + a * (w[1].1 - w[0].1)));
        }
    }
    out.push(*corners.last().unwrap_or(&(0.0, 0.0)));
    out
}

/// The three task paths of 002 (8 cm tall, 15 cm long), placed on the board's plane starting at
/// `origin_m` (board frame).
pub fn paper_paths(origin_m: [f64; 3]) -> Vec<TaskPathSpec> {
    let spec = |name: &str, shape, colour| TaskPathSpec {
        name: name.into(),
        shape,
        origin_m,
        u_axis: default_u(),
        v_axis: default_v(),
        samples: 41,
        colour,
    };
    vec![
        spec(
            "half_ellipse",
            PathShape::HalfEllipse {
                width_m: 0.15,
                height_m: 0.08,
            },
            [0, 200, 255],
        ),
        spec(
            "sine",
            PathShape::Sine {
                length_m: 0.15,
                amplitude_m: 0.04,
                periods: 1.0,
            },
            [255, 160, 0],
        ),
        spec(
            "triangle",
            PathShape::Triangle {
                base_m: 0.15,
                height_m: 0.08,
            },
            [80, 255, 80],
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_shapes_have_8_by_15_cm_extent() {
        for p in paper_paths([0.0; 3]) {
            let pts = p.points_board().unwrap();
            let (minx, maxx) = pts
                .iter()
                .fold((f64::MAX, f64::MIN), |(a, b), q| (a.min(q.x), b.max(q.x)));
            let (miny, maxy) = pts
                .iter()
                .fold((f64::MAX, f64::MIN), |(a, b), q| (a.min(q.y), b.max(q.y)));
            assert!((maxx - minx - 0.15).abs() < 1e-9, "{} width {}", p.name, maxx - minx);
            assert!((maxy - miny - 0.08).abs() < 2e-3, "{} height {}", p.name, maxy - miny);
            assert!(pts.iter().all(|q| q.z == 0.0));
        }
    }

    #[test]
    fn polyline_file_parses_and_bad_lines_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("p.txt");
        std::fs::write(&f, "# x y z\n0 0 0\n0.01, 0.02, 0.0\n").unwrap();
        let spec = TaskPathSpec {
            shape: PathShape::Polyline { file: f.clone() },
            ..paper_paths([0.0; 3])[0].clone()
        };
        assert_eq!(spec.points_board().unwrap()[1], Point3::new(0.01, 0.02, 0.0));
        std::fs::write(&f, "0 0 0\n0.01 zz 0\n").unwrap();
        let e = spec.points_board().unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("p.txt"), "{e}");
    }
}
