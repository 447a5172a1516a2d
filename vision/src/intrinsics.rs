//! Pinhole camera with OpenCV's distortion model, read from ROS `camera_info` YAML or OpenCV
//! FileStorage YAML.
//!
//! Model (OpenCV `calib3d` docs, the same one `projectPoints` uses): for a point (X, Y, Z) in the
//! camera frame, x = X/Z, y = Y/Z, r² = x² + y²,
//! x_d = x·(1 + k1 r² + k2 r⁴ + k3 r⁶)/(1 + k4 r² + k5 r⁴ + k6 r⁶) + 2 p1 x y + p2 (r² + 2x²),
//! y_d = y·(…)/(…) + p1 (r² + 2y²) + 2 p2 x y, u = fx x_d + cx, v = fy y_d + cy.
//! Pixel (u, v) = (0, 0) is the *centre* of the top-left pixel (OpenCV convention).

use std::path::Path;

use nalgebra::{Matrix3, Point2, SMatrix, Vector3};
use opencv::core::Mat;
use opencv::prelude::*;
use serde::Deserialize;

/// Why a camera file could not be used. Each variant names the file and, where known, the field.
#[derive(Debug, thiserror::Error)]
pub enum IntrinsicsError {
    #[error("intrinsics file {path}: cannot read: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("intrinsics file {path}: not a ROS camera_info or OpenCV FileStorage YAML: {reason}")]
    Format { path: String, reason: String },
    #[error("intrinsics file {path}: field `{field}`: {reason}")]
    Field {
        path: String,
        field: &'static str,
        reason: String,
    },
}

/// Camera intrinsics: image size, K and up to 8 distortion coefficients
/// (k1, k2, p1, p2, k3, k4, k5, k6; missing ones are 0).
#[derive(Debug, Clone, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub dist: [f64; 8],
}

impl Intrinsics {
    /// An ideal pinhole camera (no distortion) with the principal point at the image centre.
    pub fn pinhole(width: u32, height: u32, f_px: f64) -> Self {
        Intrinsics {
            width,
            height,
            fx: f_px,
            fy: f_px,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
            dist: [0.0; 8],
        }
    }

    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// K as a 3×3 CV_64F Mat for OpenCV calls.
    pub fn camera_matrix(&self) -> opencv::Result<Mat> {
        Mat::from_slice_2d(&[[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])
    }

    /// Distortion as a 1×8 CV_64F Mat (OpenCV accepts 4, 5, 8, 12 or 14 coefficients).
    pub fn dist_coeffs(&self) -> opencv::Result<Mat> {
        Mat::from_slice(&self.dist)?.try_clone()
    }

    /// x_d(x) of the module doc: distorts a normalised image point.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3, k4, k5, k6] = self.dist;
        let r2 = x * x + y * y;
        let radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Inverse of [`Self::distort`] by Newton iteration on the 2×2 Jacobian (numerical), run to
    /// 1e-13 — OpenCV's `undistortPoints` stops after 5 fixed-point iterations, not enough for a
    /// ground-truth renderer.
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        if self.dist.iter().all(|&d| d == 0.0) {
            return (xd, yd);
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() < 1e-14 && ey.abs() < 1e-14 {
                break;
            }
            let h = 1e-7;
            let (ax, ay) = self.distort(x + h, y);
            let (bx, by) = self.distort(x, y + h);
            let (j11, j21, j12, j22) = ((ax - fx) / h, (ay - fy) / h, (bx - fx) / h, (by - fy) / h);
            let det = j11 * j22 - j12 * j21;
            if det.abs() < 1e-12 {
                break;
            }
            x -= (j22 * ex - j12 * ey) / det;
            y -= (-j21 * ex + j11 * ey) / det;
        }
        (x, y)
    }

    /// Projects a camera-frame point to pixels (None behind the camera).
    pub fn project(&self, p: &Vector3<f64>) -> Option<Point2<f64>> {
        if p.z <= 1e-9 {
            return None;
        }
        let (xd, yd) = self.distort(p.x / p.z, p.y / p.z);
        Some(Point2::new(self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// [`Self::project`] and its Jacobian ∂(u, v)/∂(X, Y, Z) (2 × 3, px/m), analytic through the
    /// distortion model of the module doc: ∂u/∂p = diag(fx, fy) · ∂(x_d, y_d)/∂(x, y) ·
    /// [[1/Z, 0, −X/Z²], [0, 1/Z, −Y/Z²]], with ∂x_d/∂x = ρ + 2x²ρ' + 2p1 y + 6p2 x,
    /// ∂x_d/∂y = 2xyρ' + 2p1 x + 2p2 y, ∂y_d/∂x = 2xyρ' + 2p1 x + 2p2 y,
    /// ∂y_d/∂y = ρ + 2y²ρ' + 6p1 y + 2p2 x, where ρ(r²) is the radial factor and ρ' = dρ/dr².
    /// None behind the camera.
    pub fn project_with_jacobian(&self, p: &Vector3<f64>) -> Option<(Point2<f64>, SMatrix<f64, 2, 3>)> {
        if p.z <= 1e-9 {
            return None;
        }
        let [k1, k2, p1, p2, k3, k4, k5, k6] = self.dist;
        let iz = 1.0 / p.z;
        let (x, y) = (p.x * iz, p.y * iz);
        let r2 = x * x + y * y;
        let a = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let b = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6));
        let da = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3);
        let db = k4 + r2 * (2.0 * k5 + 3.0 * r2 * k6);
        let rho = a / b;
        let drho = (da * b - a * db) / (b * b);
        let xd = x * rho + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * rho + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let dxx = rho + 2.0 * x * x * drho + 2.0 * p1 * y + 6.0 * p2 * x;
        let dxy = 2.0 * x * y * drho + 2.0 * p1 * x + 2.0 * p2 * y;
        let dyx = dxy;
        let dyy = rho + 2.0 * y * y * drho + 6.0 * p1 * y + 2.0 * p2 * x;
        // ∂(x_d, y_d)/∂(x, y) scaled by f, then the perspective division.
        let (m11, m12, m21, m22) = (self.fx * dxx, self.fx * dxy, self.fy * dyx, self.fy * dyy);
        let jac = SMatrix::<f64, 2, 3>::new(
            m11 * iz,
            m12 * iz,
            -(m11 * x + m12 * y) * iz,
            m21 * iz,
            m22 * iz,
            -(m21 * x + m22 * y) * iz,
        );
        Some((Point2::new(self.fx * xd + self.cx, self.fy * yd + self.cy), jac))
    }

    /// Pixel → undistorted normalised coordinates (the ray direction (x, y, 1)).
    pub fn pixel_to_normalized(&self, u: f64, v: f64) -> (f64, f64) {
        self.undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy)
    }

    fn check(&self, path: &str) -> Result<(), IntrinsicsError> {
        let field = |field, reason: &str| IntrinsicsError::Field {
            path: path.into(),
            field,
            reason: reason.into(),
        };
        if self.width == 0 || self.height == 0 {
            return Err(field("image_width/image_height", "must be > 0"));
        }
        if !(self.fx.is_finite() && self.fx > 0.0 && self.fy.is_finite() && self.fy > 0.0) {
            return Err(field("camera_matrix", "fx and fy must be finite and > 0"));
        }
        if !(self.cx.is_finite() && self.cy.is_finite()) {
            return Err(field("camera_matrix", "cx and cy must be finite"));
        }
        if self.dist.iter().any(|d| !d.is_finite()) {
            return Err(field("distortion_coefficients", "must be finite"));
        }
        Ok(())
    }

    /// Reads a ROS `camera_info` YAML (`image_width`, `image_height`, `camera_matrix.data`,
    /// `distortion_coefficients.data`) or an OpenCV FileStorage YAML (`%YAML:1.0`,
    /// `camera_matrix`/`distortion_coefficients` as `!!opencv-matrix`, `image_width`,
    /// `image_height`).
    pub fn load(path: &Path) -> Result<Self, IntrinsicsError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| IntrinsicsError::Io {
            path: p.clone(),
            source,
        })?;
        Self::parse(&text, &p)
    }

    /// [`Self::load`] on text; `origin` names the source in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, IntrinsicsError> {
        let intr = if text.trim_start().starts_with("%YAML:") || text.contains("!!opencv-matrix") {
            parse_opencv(text, origin)?
        } else {
            parse_ros(text, origin)?
        };
        intr.check(origin)?;
        Ok(intr)
    }

    /// ROS camera_info YAML (what `camera_calibration` writes).
    pub fn to_ros_yaml(&self, camera_name: &str) -> String {
        let d = &self.dist;
        let (model, n) = if d[5..].iter().any(|&v| v != 0.0) {
            ("rational_polynomial", 8)
        } else {
            ("plumb_bob", 5)
        };
        let list = |v: &[f64]| v.iter().map(|&x| yaml_float(x)).collect::<Vec<_>>().join(", ");
        format!(
            "image_width: {w}\nimage_height: {h}\ncamera_name: {camera_name}\ncamera_matrix:\n  rows: 3\n  cols: 3\n  \
             data: [{k}]\ndistortion_model: {model}\ndistortion_coefficients:\n  rows: 1\n  cols: {n}\n  data: [{dd}]\n\
             rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [{r}]\nprojection_matrix:\n  \
             rows: 3\n  cols: 4\n  data: [{p}]\n",
            w = self.width,
            h = self.height,
            k = list(&[self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]),
            dd = list(&d[..n]),
            r = list(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
            p = list(&[self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0]),
        )
    }
}

/// A float as YAML 1.1 reads it (PyYAML, so ROS's Python camera tools): a plain decimal with a
/// point. Rust's `{}` never writes an exponent and is the shortest text that reads back to the
/// same f64; `1e3` or `0e0` would be strings to PyYAML, `0` an int.
fn yaml_float(x: f64) -> String {
    let s = format!("{x}");
    if s.contains('.') || !x.is_finite() {
        s
    } else {
        s + ".0"
    }
}

#[derive(Deserialize)]
struct RosMatrix {
    data: Vec<f64>,
}

#[derive(Deserialize)]
struct RosCameraInfo {
    image_width: Option<u32>,
    image_height: Option<u32>,
    camera_matrix: Option<RosMatrix>,
    distortion_model: Option<String>,
    distortion_coefficients: Option<RosMatrix>,
}

fn parse_ros(text: &str, path: &str) -> Result<Intrinsics, IntrinsicsError> {
    let info: RosCameraInfo = serde_yaml::from_str(text).map_err(|e| IntrinsicsError::Format {
        path: path.into(),
        reason: e.to_string(),
    })?;
    let missing = |field| IntrinsicsError::Field {
        path: path.into(),
        field,
        reason: "missing".into(),
    };
    let width = info.image_width.ok_or_else(|| missing("image_width"))?;
    let height = info.image_height.ok_or_else(|| missing("image_height"))?;
    let k = info.camera_matrix.ok_or_else(|| missing("camera_matrix"))?.data;
    if let Some(model) = &info.distortion_model {
        if !matches!(model.as_str(), "plumb_bob" | "rational_polynomial" | "") {
            return Err(IntrinsicsError::Field {
                path: path.into(),
                field: "distortion_model",
                reason: format!("`{model}` is not supported (plumb_bob or rational_polynomial)"),
            });
        }
    }
    let d = info.distortion_coefficients.map(|m| m.data).unwrap_or_default();
    build(path, width, height, &k, &d)
}

fn build(path: &str, width: u32, height: u32, k: &[f64], d: &[f64]) -> Result<Intrinsics, IntrinsicsError> {
    if k.len() != 9 {
        return Err(IntrinsicsError::Field {
            path: path.into(),
            field: "camera_matrix",
            reason: format!("needs 9 values (3×3), found {}", k.len()),
        });
    }
    if !matches!(d.len(), 0 | 4 | 5 | 8) {
        return Err(IntrinsicsError::Field {
            path: path.into(),
            field: "distortion_coefficients",
            reason: format!("needs 0, 4, 5 or 8 values, found {}", d.len()),
        });
    }
    let mut dist = [0.0; 8];
    dist[..d.len()].copy_from_slice(d);
    Ok(Intrinsics {
        width,
        height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        dist,
    })
}

fn parse_opencv(text: &str, path: &str) -> Result<Intrinsics, IntrinsicsError> {
    use opencv::core::{FileStorage, FileStorage_Mode};
    let fmt = |reason: String| IntrinsicsError::Format {
        path: path.into(),
        reason,
    };
    let mode = FileStorage_Mode::READ as i32 | FileStorage_Mode::MEMORY as i32 | FileStorage_Mode::FORMAT_YAML as i32;
    let fs = FileStorage::new(text, mode, "").map_err(|e| fmt(e.message))?;
    if !fs.is_opened().unwrap_or(false) {
        return Err(fmt("OpenCV FileStorage could not parse it".into()));
    }
    let read_mat = |name: &'static str| -> Result<Vec<f64>, IntrinsicsError> {
        let node = fs.get(name).map_err(|e| fmt(e.message))?;
        if node.empty().unwrap_or(true) {
            return Ok(Vec::new());
        }
        let m = node.mat().map_err(|e| IntrinsicsError::Field {
            path: path.into(),
            field: name,
            reason: e.message,
        })?;
        let mut m64 = Mat::default();
        m.convert_to(&mut m64, opencv::core::CV_64F, 1.0, 0.0)
            .map_err(|e| fmt(e.message))?;
        let m64 = if m64.is_continuous() {
            m64
        } else {
            m64.try_clone().map_err(|e| fmt(e.message))?
        };
        Ok(m64.data_typed::<f64>().map_err(|e| fmt(e.message))?.to_vec())
    };
    let read_int = |name: &'static str| -> Result<u32, IntrinsicsError> {
        let node = fs.get(name).map_err(|e| fmt(e.message))?;
        if node.empty().unwrap_or(true) {
            return Err(IntrinsicsError::Field {
                path: path.into(),
                field: name,
                reason: "missing".into(),
            });
        }
        let v = node.to_i32().map_err(|e| fmt(e.message))?;
        u32::try_from(v).map_err(|_| IntrinsicsError::Field {
            path: path.into(),
            field: name,
            reason: format!("{v} < 0"),
        })
    };
    let k = read_mat("camera_matrix")?;
    if k.is_empty() {
        return Err(IntrinsicsError::Field {
            path: path.into(),
            field: "camera_matrix",
            reason: "missing".into(),
        });
    }
    let mut d = read_mat("distortion_coefficients")?;
    if d.is_empty() {
        d = read_mat("dist_coeffs")?;
    }
    build(path, read_int("image_width")?, read_int("image_height")?, &k, &d)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Intrinsics {
        Intrinsics {
            dist: [-0.12, 0.05, 0.001, -0.0008, -0.01, 0.0, 0.0, 0.0],
            ..Intrinsics::pinhole(1280, 720, 900.0)
        }
    }

    #[test]
    fn projection_jacobian_matches_central_differences_through_the_distortion() {
        let c = Intrinsics {
            dist: [-0.12, 0.05, 0.001, -0.0008, -0.01, 0.002, -0.001, 0.0005],
            ..camera()
        };
        for p in [
            Vector3::new(0.1, -0.07, 0.4),
            Vector3::new(-0.2, 0.15, 0.5),
            Vector3::new(0.0, 0.0, 0.3),
        ] {
            let (uv, jac) = c.project_with_jacobian(&p).unwrap();
            assert!((uv - c.project(&p).unwrap()).norm() < 1e-12);
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = 1e-6;
                let num = (c.project(&(p + d)).unwrap() - c.project(&(p - d)).unwrap()) / 2e-6;
                let err = (num - jac.column(k)).norm();
                assert!(err < 1e-4 * jac.column(k).norm().max(1.0), "column {k}: {err} at {p:?}");
            }
        }
    }

    #[test]
    fn undistort_inverts_distort_to_1e_12() {
        let c = camera();
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.7, 0.4), (0.69, 0.39)] {
            let (xd, yd) = c.distort(x, y);
            let (xu, yu) = c.undistort(xd, yd);
            assert!((xu - x).abs() < 1e-12 && (yu - y).abs() < 1e-12, "{x},{y} -> {xu},{yu}");
        }
    }

    #[test]
    fn project_matches_opencv_project_points() {
        let c = camera();
        let pts = [Vector3::new(0.1, -0.05, 0.4), Vector3::new(-0.2, 0.1, 0.5)];
        let obj = opencv::core::Vector::<opencv::core::Point3d>::from_iter(
            pts.iter().map(|p| opencv::core::Point3d::new(p.x, p.y, p.z)),
        );
        let mut out = opencv::core::Vector::<opencv::core::Point2d>::new();
        let zero = Mat::from_slice(&[0.0f64, 0.0, 0.0]).unwrap().try_clone().unwrap();
        opencv::calib3d::project_points_def(
            &obj,
            &zero,
            &zero,
            &c.camera_matrix().unwrap(),
            &c.dist_coeffs().unwrap(),
            &mut out,
        )
        .unwrap();
        for (p, q) in pts.iter().zip(out.iter()) {
            let mine = c.project(p).unwrap();
            assert!((mine.x - q.x).abs() < 1e-9 && (mine.y - q.y).abs() < 1e-9);
        }
    }

    #[test]
    fn ros_yaml_round_trips_and_opencv_yaml_parses() {
        let c = camera();
        let back = Intrinsics::parse(&c.to_ros_yaml("cam"), "mem").unwrap();
        assert_eq!(back.width, 1280);
        assert!((back.fx - c.fx).abs() < 1e-9 && (back.dist[0] - c.dist[0]).abs() < 1e-12);
        let cv = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   \
                  cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0., 510., 240., 0., 0., 1. ]\n\
                  distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   \
                  data: [ -0.1, 0.01, 0., 0., 0. ]\n";
        let i = Intrinsics::parse(cv, "cv.yaml").unwrap();
        assert_eq!((i.width, i.height), (640, 480));
        assert_eq!((i.fx, i.fy, i.cx, i.cy, i.dist[0]), (500.0, 510.0, 320.0, 240.0, -0.1));
    }

    #[test]
    fn wrong_intrinsics_files_name_the_field() {
        let e = Intrinsics::parse("image_width: 640\nimage_height: 480\n", "a.yaml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.yaml") && e.contains("camera_matrix"), "{e}");
        let e = Intrinsics::parse(
            "image_width: 640\nimage_height: 480\ncamera_matrix: {data: [1, 2]}\n",
            "b.yaml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("camera_matrix") && e.contains("9 values"), "{e}");
        let e = Intrinsics::parse("just some text: [", "c.yaml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("c.yaml"), "{e}");
        let e = Intrinsics::load(Path::new("/nonexistent/cam.yaml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/cam.yaml"), "{e}");
    }
}
