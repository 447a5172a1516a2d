//! Augmented-reality overlay: task paths (board frame, so they ride on the breathing patient),
//! the trocar point, the actual tool-tip path from control telemetry, detected markers and a
//! HUD (tracking error, RCM error, state, latency). Drawing goes through the distorted camera
//! model (points are projected with [`Intrinsics::project`], long segments subdivided so lens
//! curvature shows).

use std::collections::VecDeque;

use nalgebra::{Isometry3, Point3};
use opencv::core::{Mat, Point, Scalar};
use opencv::imgproc;
use opencv::prelude::*;

use crate::detect::Detection;
use crate::intrinsics::Intrinsics;
use crate::paths::TaskPathSpec;
use crate::trocar::FrameChain;

/// A path ready to draw: board-frame points and a BGR colour.
#[derive(Debug, Clone)]
pub struct DrawPath {
    pub name: String,
    pub points_board: Vec<Point3<f64>>,
    pub colour: [u8; 3],
}

impl DrawPath {
    pub fn from_spec(spec: &TaskPathSpec) -> Result<Self, crate::paths::PathError> {
        Ok(DrawPath {
            name: spec.name.clone(),
            points_board: spec.points_board()?,
            colour: spec.colour,
        })
    }
}

/// HUD values (None = not known, shown as "–").
#[derive(Debug, Clone, Default)]
pub struct Hud {
    pub status: String,
    pub tracking_error_m: Option<f64>,
    pub rcm_error_m: Option<f64>,
    pub controller_state: String,
    pub latency_ms: Option<f64>,
    pub reprojection_px: Option<f64>,
    pub markers: u32,
}

fn bgr(c: [u8; 3]) -> Scalar {
    Scalar::new(c[0] as f64, c[1] as f64, c[2] as f64, 0.0)
}

fn px(intr: &Intrinsics, p_cam: &Point3<f64>) -> Option<Point> {
    let q = intr.project(&p_cam.coords)?;
    (q.x.abs() < 1e5 && q.y.abs() < 1e5).then(|| Point::new(q.x.round() as i32, q.y.round() as i32))
}

/// The overlay state: the paths and the recent tool-tip positions (base frame).
pub struct Overlay {
    intr: Intrinsics,
    paths: Vec<DrawPath>,
    tip: VecDeque<Point3<f64>>,
    tip_capacity: usize,
}

impl Overlay {
    pub fn new(intr: Intrinsics, paths: Vec<DrawPath>, tip_capacity: usize) -> Self {
        Overlay {
            intr,
            paths,
            tip: VecDeque::with_capacity(tip_capacity),
            tip_capacity: tip_capacity.max(2),
        }
    }

    pub fn paths(&self) -> &[DrawPath] {
        &self.paths
    }

    /// Adds a tool-tip position (robot base frame) from telemetry.
    pub fn push_tip(&mut self, p_base: Point3<f64>) {
        if self.tip.len() == self.tip_capacity {
            self.tip.pop_front();
        }
        self.tip.push_back(p_base);
    }

    /// Polyline through camera-frame points, subdivided 8× per segment for lens curvature.
    fn polyline(&self, img: &mut Mat, pts_cam: &[Point3<f64>], colour: Scalar, thickness: i32) -> opencv::Result<()> {
        let mut prev: Option<Point> = None;
        for w in pts_cam.windows(2) {
            for k in 0..=8 {
                let p = w[0] + (w[1] - w[0]) * (k as f64 / 8.0);
                let q = px(&self.intr, &p);
                if let (Some(a), Some(b)) = (prev, q) {
                    imgproc::line(img, a, b, colour, thickness, imgproc::LINE_AA, 0)?;
                }
                prev = q;
            }
        }
        Ok(())
    }

    /// Draws everything onto a BGR image (a grey image is converted first).
    pub fn draw(
        &self,
        img: &mut Mat,
        t_cam_board: Option<&Isometry3<f64>>,
        chain: &FrameChain,
        detection: Option<&Detection>,
        hud: &Hud,
    ) -> opencv::Result<()> {
        if img.channels() == 1 {
            let mut c = Mat::default();
            imgproc::cvt_color_def(img, &mut c, imgproc::COLOR_GRAY2BGR)?;
            *img = c;
        }
        if let Some(d) = detection {
            for c in &d.corners {
                let pts: opencv::core::Vector<Point> = c
                    .iter()
                    .map(|p| Point::new(p.x.round() as i32, p.y.round() as i32))
                    .collect();
                imgproc::polylines(
                    img,
                    &pts,
                    true,
                    Scalar::new(0.0, 255.0, 0.0, 0.0),
                    1,
                    imgproc::LINE_AA,
                    0,
                )?;
            }
        }
        if let Some(t) = t_cam_board {
            for path in &self.paths {
                let cam: Vec<Point3<f64>> = path.points_board.iter().map(|p| t * p).collect();
                self.polyline(img, &cam, bgr(path.colour), 2)?;
            }
            if let Some(p) = px(&self.intr, &chain.trocar_in_cam(t)) {
                imgproc::circle(img, p, 9, Scalar::new(0.0, 0.0, 255.0, 0.0), 2, imgproc::LINE_AA, 0)?;
                imgproc::draw_marker(
                    img,
                    p,
                    Scalar::new(0.0, 0.0, 255.0, 0.0),
                    imgproc::MARKER_CROSS,
                    14,
                    1,
                    8,
                )?;
            }
        }
        let tip_cam: Vec<Point3<f64>> = self.tip.iter().map(|p| chain.base_to_cam(p)).collect();
        if tip_cam.len() >= 2 {
            let pts: opencv::core::Vector<Point> = tip_cam.iter().filter_map(|p| px(&self.intr, p)).collect();
            imgproc::polylines(
                img,
                &pts,
                false,
                Scalar::new(255.0, 0.0, 255.0, 0.0),
                2,
                imgproc::LINE_AA,
                0,
            )?;
        }
        let mm = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{:.2} mm", x * 1e3));
        let lines = [
            format!(
                "trocar: {}  markers {}  reproj {}",
                hud.status,
                hud.markers,
                hud.reprojection_px.map_or("-".into(), |v| format!("{v:.2} px"))
            ),
            format!(
                "tracking err {}  RCM err {}",
                mm(hud.tracking_error_m),
                mm(hud.rcm_error_m)
            ),
            format!(
                "state {}  latency {}",
                if hud.controller_state.is_empty() {
                    "-"
                } else {
                    &hud.controller_state
                },
                hud.latency_ms.map_or("-".into(), |v| format!("{v:.1} ms"))
            ),
        ];
        let (w, _) = (img.cols(), img.rows());
        imgproc::rectangle(
            img,
            opencv::core::Rect::new(0, 0, w.min(560), 70),
            Scalar::new(0.0, 0.0, 0.0, 0.0),
            imgproc::FILLED,
            imgproc::LINE_8,
            0,
        )?;
        for (i, l) in lines.iter().enumerate() {
            imgproc::put_text(
                img,
                l,
                Point::new(8, 20 + 20 * i as i32),
                imgproc::FONT_HERSHEY_SIMPLEX,
                0.5,
                Scalar::new(255.0, 255.0, 255.0, 0.0),
                1,
                imgproc::LINE_AA,
                false,
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paths::paper_paths;

    #[test]
    fn task_paths_are_drawn_at_their_projected_pixels_and_move_with_the_board() {
        let intr = crate::dataset::camera_720p();
        let paths: Vec<DrawPath> = paper_paths([0.0, 0.10, 0.0])
            .iter()
            .map(|p| DrawPath::from_spec(p).unwrap())
            .collect();
        let chain = FrameChain::new(Isometry3::identity(), Point3::new(0.075, 0.12, 0.0));
        for dz in [0.0, 0.01] {
            let pose = Isometry3::translation(-0.07, -0.05, 0.45 - dz);
            for path in &paths {
                // One path per image: the three shapes share their start and end points.
                let ov = Overlay::new(intr.clone(), vec![path.clone()], 10);
                let mut img =
                    Mat::new_rows_cols_with_default(720, 1280, opencv::core::CV_8UC1, Scalar::all(128.0)).unwrap();
                ov.draw(&mut img, Some(&pose), &chain, None, &Hud::default()).unwrap();
                for p in &path.points_board {
                    let q = intr.project(&(pose * p).coords).unwrap();
                    let v = img
                        .at_2d::<opencv::core::Vec3b>(q.y.round() as i32, q.x.round() as i32)
                        .unwrap();
                    let c = path.colour;
                    let close = (0..3).all(|k| (v[k] as i32 - c[k] as i32).abs() < 60);
                    assert!(close, "{} at {q:?}: {v:?} vs {c:?}", path.name);
                }
            }
            let ov = Overlay::new(intr.clone(), paths.clone(), 10);
            let mut img =
                Mat::new_rows_cols_with_default(720, 1280, opencv::core::CV_8UC1, Scalar::all(128.0)).unwrap();
            ov.draw(&mut img, Some(&pose), &chain, None, &Hud::default()).unwrap();
            let t = intr.project(&chain.trocar_in_cam(&pose).coords).unwrap();
            // The trocar circle (radius 9 px) passes 9 px right of the centre.
            let v = img
                .at_2d::<opencv::core::Vec3b>(t.y.round() as i32, t.x.round() as i32 + 9)
                .unwrap();
            assert!(v[2] > 200 && v[0] < 80, "trocar ring {v:?}");
        }
    }
}
