//! Vision's recording and live view (docs/observability.md): the camera frame as JPEG at a
//! configurable rate with its calibration and annotations (detected marker outlines and ids,
//! the board axes, the trocar, the AR task paths, the tool-tip path from control telemetry),
//! the trocar estimate with its covariance (a JSON record, a pose, an uncertainty ellipsoid in
//! the 3D scene) and the camera and board frames. Written through `trocar_recording` (the
//! daemon's outlets: MCAP file, Foxglove WebSocket server) by a writer thread: the frame loop
//! only hands over a [`FrameRecord`] and never waits (a full queue drops the record and counts
//! it). JPEG encoding, projection and protobuf encoding all happen on the writer thread.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;

use foxglove::messages::{
    CameraCalibration, CircleAnnotation, CompressedImage, FrameTransform, FrameTransforms, ImageAnnotations, Point2,
    PointsAnnotation, PoseInFrame, SceneEntity, SceneUpdate, SpherePrimitive, TextAnnotation, Timestamp,
};
use nalgebra::{Isometry3, Matrix3, Point3, UnitQuaternion, Vector3};
use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use trocar_recording::convert::{pose, quaternion, rgba, vector};
use trocar_recording::records::Time;
use trocar_recording::{ErrorSink, Recording, RecordingInfo, RunClock};
use trocar_shared::field_error::fail;
use trocar_shared::{FieldError, TrocarEstimate};

use crate::detect::Detection;
use crate::intrinsics::Intrinsics;
use crate::overlay::DrawPath;
use crate::trocar::FrameChain;

/// `foxglove.CompressedImage` (JPEG), frame `camera`, every `1 / image_hz`.
pub const IMAGE: &str = "/camera/image";
/// `foxglove.CameraCalibration`, with every image.
pub const CALIBRATION: &str = "/camera/calibration";
/// `foxglove.ImageAnnotations`, with every image (same timestamp).
pub const ANNOTATIONS: &str = "/camera/annotations";
/// [`TrocarEstimateRecord`] every frame: the published estimate with its covariance.
pub const TROCAR_ESTIMATE: &str = "/vision/trocar_estimate";
/// `foxglove.PoseInFrame` every tracked frame: the trocar in the base frame, oriented as the
/// board.
pub const TROCAR: &str = "/vision/trocar";
/// `foxglove.SceneUpdate` every frame: the trocar's uncertainty ellipsoid.
pub const SCENE: &str = "/vision/scene";
/// `foxglove.FrameTransforms` every frame: base → camera (the hand-eye result) and, while
/// tracked, camera → board.
pub const TF: &str = "/tf";

/// Frame id of the camera (optical frame: x right, y down, z forward).
pub const CAMERA_FRAME: &str = "camera";
/// Frame id of the calibration board.
pub const BOARD_FRAME: &str = "board";
/// The ellipsoid drawn around the trocar spans ± this many standard deviations.
pub const ELLIPSOID_SIGMAS: f64 = 3.0;
/// Records waiting for the writer before the frame loop drops new ones.
const QUEUE: usize = 8;

/// `[recording]` of the vision config: where the recording goes and what it holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordingConfig {
    /// Write an MCAP recording here (relative: to the config's folder). Default: none.
    pub mcap: Option<PathBuf>,
    /// Serve the recording's channels live (Foxglove WebSocket) on this address. Default off;
    /// `trocar-vision run --live` without a value: 127.0.0.1:8766.
    pub live: Option<SocketAddr>,
    /// Camera images per second in the recording (the estimate is recorded every frame).
    pub image_hz: f64,
    /// JPEG quality of the recorded images, 1..=100.
    pub jpeg_quality: i32,
    /// The robot's base frame (the frame of the trocar pose, parent of the camera): the
    /// daemon's recording uses the scenario's base link, so the two recordings open together.
    pub base_frame: String,
}

impl Default for RecordingConfig {
    fn default() -> Self {
        Self {
            mcap: None,
            live: None,
            image_hz: 10.0,
            jpeg_quality: 85,
            base_frame: "lwr_base".into(),
        }
    }
}

impl RecordingConfig {
    /// Whether anything is recorded or served.
    pub fn enabled(&self) -> bool {
        self.mcap.is_some() || self.live.is_some()
    }

    /// Every rule; the error names the field (under `recording.`).
    pub fn validate(&self) -> Result<(), FieldError> {
        if !(self.image_hz > 0.0 && self.image_hz <= 1000.0) {
            return fail(
                "recording.image_hz",
                format!("must be in (0, 1000] (got {})", self.image_hz),
            );
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return fail(
                "recording.jpeg_quality",
                format!("must be in 1..=100 (got {})", self.jpeg_quality),
            );
        }
        if self.base_frame.trim().is_empty() {
            return fail("recording.base_frame", "must name the robot's base frame");
        }
        Ok(())
    }
}

/// The published estimate with its full position covariance (base frame), as recorded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TrocarEstimateRecord {
    pub timestamp: Time,
    /// CLOCK_MONOTONIC of the capture on the vision host (ns).
    pub capture_ns: u64,
    pub frame_seq: u64,
    /// `Tracking`, `Predicted` or `Lost`.
    pub status: String,
    /// Robot base frame, m.
    pub position_m: [f64; 3],
    pub velocity_mps: [f64; 3],
    /// 1-σ per axis, m (what the wire message carries).
    pub position_std_m: [f64; 3],
    /// The filter's position covariance, row-major, m² (`null` while lost).
    pub covariance_m2: Option<[f64; 9]>,
    pub markers_used: u32,
    pub reprojection_error_px: f64,
}

/// What one processed frame hands to the writer.
pub struct FrameRecord {
    pub capture_ns: u64,
    /// The camera frame, when an image is due.
    pub image: Option<Mat>,
    pub detection: Option<Detection>,
    /// The board pose the filter accepted this frame.
    pub t_cam_board: Option<Isometry3<f64>>,
    pub estimate: TrocarEstimate,
    /// The filter's position covariance (base frame), if it has an estimate.
    pub position_cov: Option<Matrix3<f64>>,
    /// The newest tool tip from control telemetry (base frame), if one arrived.
    pub tip_base: Option<Point3<f64>>,
}

/// What the writer did, at the end.
#[derive(Debug, Default, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RecordingReport {
    /// Frames whose estimate was recorded.
    pub frames: u64,
    /// Images recorded.
    pub images: u64,
    /// Records the frame loop dropped because the writer was behind.
    pub dropped_in_queue: u64,
    /// Messages the recording dropped (not encodable, or no file open).
    pub dropped_messages: u64,
    /// Write errors.
    pub write_errors: u64,
    /// MCAP segments written (0 without a file).
    pub mcap_segments: u32,
}

/// What the writer thread needs to draw: the camera, the paths, the frame chain.
#[derive(Clone)]
pub struct SceneSetup {
    pub intrinsics: Intrinsics,
    pub paths: Vec<DrawPath>,
    pub chain: FrameChain,
    /// Length of the board axes drawn in the image (m).
    pub axis_length_m: f64,
    /// Tip positions kept for the tip path.
    pub tip_history: usize,
}

/// The frame loop's end: hands records to the writer thread.
pub struct VisionRecorder {
    tx: Option<SyncSender<FrameRecord>>,
    writer: Option<JoinHandle<RecordingReport>>,
    image_period_ns: u64,
    next_image_ns: u64,
    dropped_in_queue: u64,
    live_url: Option<String>,
}

impl VisionRecorder {
    /// Opens the outlets `config` names (an error names the file or the address) and starts
    /// the writer thread.
    pub fn start(config: &RecordingConfig, setup: SceneSetup, info: RecordingInfo) -> anyhow::Result<Self> {
        let recording = Recording::create(config.mcap.as_deref(), config.live, "trocar-vision", info)?;
        let live_url = recording.live_url();
        let (tx, rx) = sync_channel(QUEUE);
        let writer = Writer {
            recording,
            clock: RunClock::starting_now(),
            setup,
            base_frame: config.base_frame.clone(),
            jpeg_quality: config.jpeg_quality,
            tip: VecDeque::new(),
            errors: Errors::default(),
            report: RecordingReport::default(),
        };
        let writer = std::thread::Builder::new()
            .name("vision-recording".into())
            .spawn(move || writer.run(rx))?;
        Ok(Self {
            tx: Some(tx),
            writer: Some(writer),
            image_period_ns: (1e9 / config.image_hz) as u64,
            next_image_ns: 0,
            dropped_in_queue: 0,
            live_url,
        })
    }

    /// The live server's address (with the port bound, when port 0 was asked for).
    pub fn live_url(&self) -> Option<&str> {
        self.live_url.as_deref()
    }

    /// Whether the frame captured at `capture_ns` should carry its image (the configured rate).
    pub fn image_due(&mut self, capture_ns: u64) -> bool {
        if capture_ns < self.next_image_ns {
            return false;
        }
        // Keep the phase; after a gap start again from this frame.
        self.next_image_ns = (self.next_image_ns + self.image_period_ns).max(capture_ns + self.image_period_ns / 2);
        true
    }

    /// Hands a record to the writer; never blocks (a full queue drops it and counts).
    pub fn offer(&mut self, record: FrameRecord) {
        if let Some(tx) = &self.tx {
            match tx.try_send(record) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => self.dropped_in_queue += 1,
            }
        }
    }

    /// Lets the writer finish what is queued, closes the recording, and reports.
    pub fn finish(mut self) -> RecordingReport {
        drop(self.tx.take());
        let mut report = self.writer.take().and_then(|w| w.join().ok()).unwrap_or_default();
        report.dropped_in_queue = self.dropped_in_queue;
        report
    }
}

/// Counts what went wrong and says so (at most once per second per kind).
#[derive(Default)]
struct Errors {
    write_errors: u64,
    dropped: u64,
    last_note: Option<std::time::Instant>,
}

impl ErrorSink for Errors {
    fn failed(&mut self, path: &std::path::Path, error: &dyn std::fmt::Display) {
        self.write_errors += 1;
        if self.last_note.is_none_or(|t| t.elapsed().as_secs_f64() >= 1.0) {
            self.last_note = Some(std::time::Instant::now());
            tracing::warn!(
                "recording: write {}: {error} ({} write errors so far; later writes are retried)",
                path.display(),
                self.write_errors
            );
        }
    }
    fn dropped(&mut self) {
        self.dropped += 1;
    }
}

struct Writer {
    recording: Recording,
    clock: RunClock,
    setup: SceneSetup,
    base_frame: String,
    jpeg_quality: i32,
    tip: VecDeque<Point3<f64>>,
    errors: Errors,
    report: RecordingReport,
}

impl Writer {
    fn run(mut self, rx: Receiver<FrameRecord>) -> RecordingReport {
        let mut next_sync = std::time::Instant::now();
        for record in rx {
            self.record(record);
            if std::time::Instant::now() >= next_sync {
                self.recording.sync(&mut self.errors);
                next_sync = std::time::Instant::now() + std::time::Duration::from_secs(1);
            }
        }
        self.report.mcap_segments = self.recording.finish(&mut self.errors);
        self.report.dropped_messages = self.errors.dropped;
        self.report.write_errors = self.errors.write_errors;
        self.report
    }

    fn publish<M: foxglove::Encode>(&mut self, topic: &'static str, message: &M, log_time: u64) {
        self.recording.publish(topic, message, log_time, &mut self.errors);
    }

    fn record(&mut self, r: FrameRecord) {
        let ns = self.clock.ns_at_monotonic(r.capture_ns);
        let stamp = trocar_recording::clock::timestamp(ns);
        if let Some(tip) = r.tip_base {
            if self.tip.len() >= self.setup.tip_history.max(2) {
                self.tip.pop_front();
            }
            self.tip.push_back(tip);
        }
        self.report.frames += 1;
        let estimate = estimate_record(&r, stamp);
        self.publish(TROCAR_ESTIMATE, &estimate, ns);
        let transforms = self.transforms(&r, stamp);
        self.publish(TF, &transforms, ns);
        if estimate.status != "Lost" {
            let rotation = r.t_cam_board.map_or(UnitQuaternion::identity(), |t| {
                self.setup.chain.t_base_cam.rotation * t.rotation
            });
            let pose = PoseInFrame {
                timestamp: Some(stamp),
                frame_id: self.base_frame.clone(),
                pose: Some(pose(&Vector3::from(estimate.position_m), &rotation)),
            };
            self.publish(TROCAR, &pose, ns);
        }
        let scene = self.scene(&r, &estimate, stamp);
        self.publish(SCENE, &scene, ns);
        if let Some(image) = &r.image {
            match jpeg(image, self.jpeg_quality) {
                Ok(data) => {
                    let message = CompressedImage {
                        timestamp: Some(stamp),
                        frame_id: CAMERA_FRAME.into(),
                        data: data.into(),
                        format: "jpeg".into(),
                    };
                    self.publish(IMAGE, &message, ns);
                    self.report.images += 1;
                    let calibration = calibration(&self.setup.intrinsics, stamp);
                    self.publish(CALIBRATION, &calibration, ns);
                    let tip: Vec<Point3<f64>> = self.tip.iter().copied().collect();
                    let annotations = annotations(&self.setup, &r, &tip, stamp);
                    self.publish(ANNOTATIONS, &annotations, ns);
                }
                Err(e) => {
                    self.errors.dropped();
                    tracing::debug!("recording: JPEG encoding failed: {e}");
                }
            }
        }
    }

    fn transforms(&self, r: &FrameRecord, stamp: Timestamp) -> FrameTransforms {
        let edge = |parent: &str, child: &str, t: &Isometry3<f64>| FrameTransform {
            timestamp: Some(stamp),
            parent_frame_id: parent.into(),
            child_frame_id: child.into(),
            translation: Some(vector(&t.translation.vector)),
            rotation: Some(quaternion(&t.rotation)),
        };
        let mut transforms = vec![edge(&self.base_frame, CAMERA_FRAME, &self.setup.chain.t_base_cam)];
        if let Some(t) = &r.t_cam_board {
            transforms.push(edge(CAMERA_FRAME, BOARD_FRAME, t));
        }
        FrameTransforms { transforms }
    }

    fn scene(&self, r: &FrameRecord, e: &TrocarEstimateRecord, stamp: Timestamp) -> SceneUpdate {
        let mut entities = Vec::new();
        if let (Some(cov), true) = (r.position_cov, e.status != "Lost") {
            let (axes, rotation) = ellipsoid(&cov);
            entities.push(SceneEntity {
                timestamp: Some(stamp),
                frame_id: self.base_frame.clone(),
                id: "trocar_uncertainty".into(),
                spheres: vec![SpherePrimitive {
                    pose: Some(pose(&Vector3::from(e.position_m), &rotation)),
                    size: Some(vector(&(axes * 2.0 * ELLIPSOID_SIGMAS))),
                    color: Some(rgba(0.2, 0.6, 1.0, 0.35)),
                }],
                ..Default::default()
            });
        }
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }
}

fn estimate_record(r: &FrameRecord, stamp: Timestamp) -> TrocarEstimateRecord {
    let e = &r.estimate;
    let status = e.status().map_or("Lost".to_string(), |s| format!("{s:?}"));
    TrocarEstimateRecord {
        timestamp: stamp.into(),
        capture_ns: e.capture_ns,
        frame_seq: e.frame_seq,
        covariance_m2: r
            .position_cov
            .filter(|_| status != "Lost")
            .map(|c| std::array::from_fn(|k| c[(k / 3, k % 3)])),
        status,
        position_m: e.position_m,
        velocity_mps: e.velocity_mps,
        position_std_m: e.position_std_m,
        markers_used: e.markers_used,
        reprojection_error_px: e.reprojection_error_px,
    }
}

/// Semi-axes (1 σ, m) and orientation of a covariance's ellipsoid: the square roots of its
/// eigenvalues along its eigenvectors (a right-handed frame).
pub fn ellipsoid(cov: &Matrix3<f64>) -> (Vector3<f64>, UnitQuaternion<f64>) {
    let sym = (cov + cov.transpose()) * 0.5;
    let eig = sym.symmetric_eigen();
    let mut axes = eig.eigenvectors;
    if axes.determinant() < 0.0 {
        axes.column_mut(2).neg_mut();
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(axes));
    (eig.eigenvalues.map(|v| v.max(0.0).sqrt()), rotation)
}

/// `foxglove.CameraCalibration` of the intrinsics: OpenCV's model, `plumb_bob` (k1 k2 p1 p2
/// k3) or `rational_polynomial` when k4..k6 are used.
pub fn calibration(i: &Intrinsics, stamp: Timestamp) -> CameraCalibration {
    let rational = i.dist[5..].iter().any(|k| *k != 0.0);
    CameraCalibration {
        timestamp: Some(stamp),
        frame_id: CAMERA_FRAME.into(),
        width: i.width,
        height: i.height,
        distortion_model: if rational { "rational_polynomial" } else { "plumb_bob" }.into(),
        d: if rational {
            i.dist.to_vec()
        } else {
            i.dist[..5].to_vec()
        },
        k: vec![i.fx, 0.0, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![i.fx, 0.0, i.cx, 0.0, 0.0, i.fy, i.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
}

/// The image's annotations, in pixels of the raw (distorted) image — the same projection the
/// burnt-in overlay uses ([`Intrinsics::project`]): marker outlines (green) and ids, the board
/// axes (x red, y green, z blue), the trocar (red circle), the AR task paths (their colours),
/// the tool-tip path (magenta).
pub fn annotations(
    setup: &SceneSetup,
    r: &FrameRecord,
    tip_base: &[Point3<f64>],
    stamp: Timestamp,
) -> ImageAnnotations {
    let intr = &setup.intrinsics;
    let px = |p: &Point3<f64>| {
        intr.project(&p.coords)
            .filter(|q| q.x.abs() < 1e5 && q.y.abs() < 1e5)
            .map(|q| Point2 { x: q.x, y: q.y })
    };
    let mut points = Vec::new();
    let mut texts = Vec::new();
    let mut circles = Vec::new();
    let green = rgba(0.0, 1.0, 0.0, 1.0);
    if let Some(d) = &r.detection {
        for (id, c) in d.ids.iter().zip(&d.corners) {
            points.push(PointsAnnotation {
                timestamp: Some(stamp),
                r#type: foxglove::messages::points_annotation::Type::LineLoop as i32,
                points: c
                    .iter()
                    .map(|p| Point2 {
                        x: p.x as f64,
                        y: p.y as f64,
                    })
                    .collect(),
                outline_color: Some(green),
                thickness: 1.5,
                ..Default::default()
            });
            texts.push(TextAnnotation {
                timestamp: Some(stamp),
                position: Some(Point2 {
                    x: c[0].x as f64,
                    y: c[0].y as f64 - 3.0,
                }),
                text: id.to_string(),
                font_size: 12.0,
                text_color: Some(green),
                background_color: Some(rgba(0.0, 0.0, 0.0, 0.5)),
                ..Default::default()
            });
        }
    }
    if let Some(t) = &r.t_cam_board {
        let origin = t * Point3::origin();
        let mut axis_points = Vec::new();
        let mut axis_colours = Vec::new();
        for (k, colour) in [rgba(1.0, 0.0, 0.0, 1.0), green, rgba(0.0, 0.4, 1.0, 1.0)]
            .into_iter()
            .enumerate()
        {
            let mut end = Point3::origin();
            end[k] = setup.axis_length_m;
            if let (Some(a), Some(b)) = (px(&origin), px(&(t * end))) {
                axis_points.extend([a, b]);
                axis_colours.push(colour);
            }
        }
        if !axis_points.is_empty() {
            points.push(PointsAnnotation {
                timestamp: Some(stamp),
                r#type: foxglove::messages::points_annotation::Type::LineList as i32,
                points: axis_points,
                outline_colors: axis_colours,
                thickness: 3.0,
                ..Default::default()
            });
        }
        for path in &setup.paths {
            let pts: Vec<Point2> = path.points_board.iter().filter_map(|p| px(&(t * p))).collect();
            let [b, g, rr] = path.colour;
            if pts.len() >= 2 {
                points.push(PointsAnnotation {
                    timestamp: Some(stamp),
                    r#type: foxglove::messages::points_annotation::Type::LineStrip as i32,
                    points: pts,
                    outline_color: Some(rgba(rr as f64 / 255.0, g as f64 / 255.0, b as f64 / 255.0, 1.0)),
                    thickness: 2.0,
                    ..Default::default()
                });
            }
        }
        if let Some(p) = px(&setup.chain.trocar_in_cam(t)) {
            circles.push(CircleAnnotation {
                timestamp: Some(stamp),
                position: Some(p),
                diameter: 18.0,
                thickness: 2.0,
                outline_color: Some(rgba(1.0, 0.0, 0.0, 1.0)),
                fill_color: Some(rgba(1.0, 0.0, 0.0, 0.15)),
                ..Default::default()
            });
        }
    }
    let tip: Vec<Point2> = tip_base
        .iter()
        .filter_map(|p| px(&setup.chain.base_to_cam(p)))
        .collect();
    if tip.len() >= 2 {
        points.push(PointsAnnotation {
            timestamp: Some(stamp),
            r#type: foxglove::messages::points_annotation::Type::LineStrip as i32,
            points: tip,
            outline_color: Some(rgba(1.0, 0.0, 1.0, 1.0)),
            thickness: 2.0,
            ..Default::default()
        });
    }
    ImageAnnotations {
        timestamp: Some(stamp),
        circles,
        points,
        texts,
        metadata: Vec::new(),
    }
}

fn jpeg(image: &Mat, quality: i32) -> opencv::Result<Vec<u8>> {
    let mut out = Vector::<u8>::new();
    let params = Vector::<i32>::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, quality]);
    opencv::imgcodecs::imencode(".jpg", image, &mut out, &params)?;
    Ok(out.to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ellipsoid_has_the_covariances_principal_axes() {
        // σ = 1, 2, 3 mm along axes rotated 30° about z.
        let r = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), 30f64.to_radians());
        let d = Matrix3::from_diagonal(&Vector3::new(1e-6, 4e-6, 9e-6));
        let cov = r * d * r.transpose();
        let (axes, q) = ellipsoid(&cov);
        // Each semi-axis direction (q's columns) carries its σ: q diag(σ²) qᵀ is the covariance.
        let m = q.to_rotation_matrix().into_inner();
        let back = m * Matrix3::from_diagonal(&axes.map(|s| s * s)) * m.transpose();
        assert!((back - cov).norm() < 1e-15, "{back} vs {cov}");
        let mut sorted: Vec<f64> = axes.iter().map(|s| s * 1e3).collect();
        sorted.sort_by(f64::total_cmp);
        assert!(
            (sorted[0] - 1.0).abs() < 1e-9 && (sorted[2] - 3.0).abs() < 1e-9,
            "{sorted:?}"
        );
        assert!(m.determinant() > 0.0);
    }

    #[test]
    fn the_trocar_circle_and_board_axes_sit_at_the_projected_pixels() {
        let intr = crate::dataset::camera_720p();
        let chain = FrameChain::new(Isometry3::identity(), Point3::new(0.075, 0.12, -0.04));
        let setup = SceneSetup {
            intrinsics: intr.clone(),
            paths: Vec::new(),
            chain,
            axis_length_m: 0.05,
            tip_history: 10,
        };
        let t = Isometry3::translation(-0.07, -0.05, 0.45);
        let record = FrameRecord {
            capture_ns: 1,
            image: None,
            detection: None,
            t_cam_board: Some(t),
            estimate: TrocarEstimate::default(),
            position_cov: None,
            tip_base: None,
        };
        let tip = [Point3::new(0.0, 0.0, 0.5), Point3::new(0.01, 0.0, 0.5)];
        let a = annotations(&setup, &record, &tip, Timestamp::new(0, 0));
        let c = a.circles[0].position.unwrap();
        let expected = intr.project(&chain.trocar_in_cam(&t).coords).unwrap();
        assert!((c.x - expected.x).abs() < 1e-9 && (c.y - expected.y).abs() < 1e-9);
        // The axes: origin → x end, in red first.
        let axes = &a.points[0];
        let x_end = intr.project(&(t * Point3::new(0.05, 0.0, 0.0)).coords).unwrap();
        assert!((axes.points[1].x - x_end.x).abs() < 1e-9);
        assert_eq!(axes.outline_colors[0].r, 1.0);
        // The tip path: both points projected through base → camera.
        let tip_path = a.points.last().unwrap();
        let p = intr.project(&tip[1].coords).unwrap();
        assert!((tip_path.points[1].x - p.x).abs() < 1e-9);
    }

    #[test]
    fn images_are_due_at_the_configured_rate() {
        let config = RecordingConfig {
            image_hz: 10.0,
            ..Default::default()
        };
        let setup = SceneSetup {
            intrinsics: crate::dataset::camera_720p(),
            paths: Vec::new(),
            chain: FrameChain::new(Isometry3::identity(), Point3::origin()),
            axis_length_m: 0.05,
            tip_history: 10,
        };
        let mut recorder = VisionRecorder::start(&config, setup, RecordingInfo::default()).unwrap();
        // 30 fps for 3 s: 30 images at 10 Hz.
        let due = (0..90u64)
            .filter(|k| recorder.image_due(1_000 + k * 33_333_333))
            .count();
        assert_eq!(due, 30);
        recorder.finish();
    }
}
