//! The vision service: source → detect → pose → trocar chain → filter → publish + overlay.
//!
//! [`FrameProcessor`] is the per-frame core without I/O (tested directly); [`run`] wires it to the
//! configured source, the trocar-shared transport (publishes `TrocarEstimate` every frame and
//! `TaskPath`s when they change, subscribes to `ControlTelemetry`) and the overlay outputs
//! (video, PNGs, window, report strip), collects [`RunStats`], and stops cleanly on
//! SIGINT/SIGTERM. A frame that cannot be used (unreadable image, no board,
//! rejected pose) publishes status `Lost` (or `Predicted` while the filter coasts), never the
//! last pose as if it were new.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use nalgebra::{Isometry3, Point3};
use opencv::core::Mat;
use opencv::prelude::*;
use trocar_recording::RecordingInfo;
use trocar_shared::{ControlTelemetry, EstimateStatus, PathKind, TaskPath, TrocarEstimate};

use crate::board::Board;
use crate::clock_client::{ClockClient, ClockReport};
use crate::config::VisionConfig;
use crate::detect::{Detection, Detector};
use crate::filter::{FilterConfig, UpdateOutcome};
use crate::intrinsics::Intrinsics;
use crate::motion::TrocarMotion;
use crate::overlay::{DrawPath, Hud, Overlay};
use crate::paths::PathShape;
use crate::pose::{estimate_checked_pose, BoardPose, PoseConfig, PoseError};
use crate::recording::{FrameRecord, SceneSetup, VisionRecorder};
use crate::refine::{Refinement, Refiner};
use crate::source::Frame;
pub use crate::stats::RunStats;
use crate::stats::StatsRecorder;
use crate::strip::FrameStrip;
use crate::trocar::FrameChain;

/// Result of one frame.
pub struct FrameResult {
    pub detection: Option<Detection>,
    pub pose: Result<BoardPose, String>,
    pub outcome: Option<UpdateOutcome>,
    /// The message to publish (header is stamped by the publisher).
    pub estimate: TrocarEstimate,
}

/// Per-frame processing state.
pub struct FrameProcessor {
    pub detector: Detector,
    pub intrinsics: Intrinsics,
    pub pose_config: PoseConfig,
    pub chain: FrameChain,
    /// The trocar filter and the breathing cycle learned from what it accepted.
    pub motion: TrocarMotion,
    pub last_pose: Option<Isometry3<f64>>,
    /// The board's edge model and buffers for the refinement after PnP.
    pub refiner: Refiner,
    /// Poses refined, and poses whose refinement fell back to the corner pose.
    pub refined: u64,
    pub refine_fallbacks: u64,
}

impl FrameProcessor {
    pub fn new(
        detector: Detector,
        intrinsics: Intrinsics,
        pose: PoseConfig,
        chain: FrameChain,
        filter: FilterConfig,
    ) -> Self {
        let refiner = Refiner::new(detector.board()).expect("a built board has an edge model");
        FrameProcessor {
            refiner,
            refined: 0,
            refine_fallbacks: 0,
            detector,
            intrinsics,
            pose_config: pose,
            chain,
            motion: TrocarMotion::new(filter),
            last_pose: None,
        }
    }

    /// A frame that could not even be read: advance the filter's clock and report.
    pub fn missing_frame(&mut self, capture_ns: u64, frame_seq: u64) -> TrocarEstimate {
        self.motion.predict_to(capture_ns);
        self.last_pose = None;
        self.message(capture_ns, frame_seq, None, 0, 0.0)
    }

    pub fn process(&mut self, image: &Mat, capture_ns: u64, frame_seq: u64) -> FrameResult {
        let detection = match self.detector.detect(image, Some(&self.intrinsics)) {
            Ok(d) => d,
            Err(e) => {
                let estimate = self.missing_frame(capture_ns, frame_seq);
                return FrameResult {
                    detection: None,
                    pose: Err(e.to_string()),
                    outcome: None,
                    estimate,
                };
            }
        };
        let pose = estimate_checked_pose(
            self.detector.grey(image),
            &detection,
            self.detector.board(),
            &self.intrinsics,
            &self.pose_config,
            &mut self.refiner,
            &self.chain.trocar_in_board,
        );
        match pose.as_ref().map(|(p, _)| p.refinement) {
            Ok(Refinement::Refined { .. }) => self.refined += 1,
            Ok(Refinement::FellBack(why)) => {
                self.refine_fallbacks += 1;
                tracing::debug!(frame = frame_seq, "refinement kept the corner pose: {why}");
            }
            _ => {}
        }
        let (outcome, markers, reproj) = match &pose {
            Ok((p, cov_cam)) => {
                let z = self.chain.trocar_in_base(&p.t_cam_board).coords;
                let r = self.chain.cov_cam_to_base(cov_cam);
                let outcome = self.motion.measure(capture_ns, &z, &r);
                (Some(outcome), p.markers_used, p.reprojection_rms_px)
            }
            Err(PoseError::HighReprojectionError { rms_px, .. }) => {
                self.motion.predict_to(capture_ns);
                (None, 0, *rms_px)
            }
            Err(_) => {
                self.motion.predict_to(capture_ns);
                (None, 0, 0.0)
            }
        };
        let accepted = matches!(
            outcome,
            Some(UpdateOutcome::Accepted { .. } | UpdateOutcome::Initialized)
        );
        self.last_pose = pose.as_ref().ok().filter(|_| accepted).map(|(p, _)| p.t_cam_board);
        let pose = pose.map(|(p, _)| p);
        let estimate = self.message(capture_ns, frame_seq, outcome, markers, reproj);
        FrameResult {
            detection: Some(detection),
            pose: pose.map_err(|e| e.to_string()),
            outcome,
            estimate,
        }
    }

    fn message(
        &self,
        capture_ns: u64,
        frame_seq: u64,
        outcome: Option<UpdateOutcome>,
        markers: u32,
        reproj: f64,
    ) -> TrocarEstimate {
        let mut m = TrocarEstimate {
            capture_ns: capture_ns.max(1),
            frame_seq,
            markers_used: markers.min(trocar_shared::messages::MAX_MARKERS),
            reprojection_error_px: reproj.clamp(0.0, 100.0),
            status: EstimateStatus::Lost.code(),
            ..TrocarEstimate::default()
        };
        if let Some((e, breathing)) = self.motion.estimate(capture_ns) {
            let measured = matches!(
                outcome,
                Some(UpdateOutcome::Accepted { .. } | UpdateOutcome::Initialized)
            );
            m.status = if measured {
                EstimateStatus::Tracking
            } else {
                EstimateStatus::Predicted
            }
            .code();
            m.position_m = e.position_m.into();
            m.velocity_mps = e.velocity_mps.into();
            m.position_std_m = e.position_std_m().map(|s| s.min(1.0)).into();
            // The model learned up to this capture (time origin: this capture); a frame
            // without a measurement re-bases the last one on its own capture time.
            m.breathing = breathing;
        }
        m
    }
}

/// Builds the pipeline and the overlay paths from a config.
pub fn build(cfg: &VisionConfig) -> anyhow::Result<(FrameProcessor, Board, Vec<DrawPath>)> {
    let intr = Intrinsics::load(&cfg.intrinsics)?;
    let board = Board::new(&cfg.board)?;
    let chain = FrameChain::new(cfg.camera_pose.isometry()?, cfg.trocar_in_board(&board));
    let detector = Detector::new(board.clone(), cfg.detector)?;
    let paths = cfg
        .paths
        .iter()
        .map(DrawPath::from_spec)
        .collect::<Result<Vec<_>, _>>()?;
    let pipeline = FrameProcessor::new(detector, intr, cfg.pose, chain, cfg.filter);
    Ok((pipeline, board, paths))
}

/// Where estimates and paths go (the transport in production, a Vec in tests).
pub trait Outputs {
    fn estimate(&mut self, msg: &TrocarEstimate) -> anyhow::Result<()>;
    fn task_path(&mut self, msg: &TaskPath) -> anyhow::Result<()>;
    /// Newest telemetry, if any arrived.
    fn telemetry(&mut self) -> anyhow::Result<Option<ControlTelemetry>>;
    /// The clock exchange's statistics (None: one host, no exchange).
    fn clock_report(&self) -> Option<ClockReport> {
        None
    }
}

/// The trocar-shared transport.
pub struct TransportOutputs {
    estimates: trocar_shared::Publisher<TrocarEstimate>,
    paths: trocar_shared::Publisher<TaskPath>,
    telemetry: trocar_shared::Subscriber<ControlTelemetry>,
    /// Over UDP: the clock exchange with the daemon, which says how each estimate's capture
    /// reads on the daemon's clock (over iceoryx2 the clock is shared).
    clock: Option<ClockClient>,
    _transport: trocar_shared::Transport,
}

impl TransportOutputs {
    pub fn new(cfg: &trocar_shared::Config) -> anyhow::Result<Self> {
        let t = trocar_shared::Transport::new(cfg)?;
        let clock = match cfg.transport {
            trocar_shared::TransportKind::Udp => Some(ClockClient::start(&t, cfg.udp.clock_sync)?),
            trocar_shared::TransportKind::Iceoryx2 => None,
        };
        Ok(TransportOutputs {
            estimates: t.publisher()?,
            paths: t.publisher()?,
            telemetry: t.subscriber()?,
            clock,
            _transport: t,
        })
    }
}

impl Outputs for TransportOutputs {
    fn estimate(&mut self, msg: &TrocarEstimate) -> anyhow::Result<()> {
        match self.clock.as_mut() {
            Some(clock) => {
                let mut msg = *msg;
                clock.stamp(&mut msg);
                self.estimates.publish(&msg)?;
            }
            None => {
                self.estimates.publish(msg)?;
            }
        }
        Ok(())
    }
    fn clock_report(&self) -> Option<ClockReport> {
        self.clock.as_ref().map(ClockClient::report)
    }
    fn task_path(&mut self, msg: &TaskPath) -> anyhow::Result<()> {
        self.paths.publish(msg)?;
        Ok(())
    }
    fn telemetry(&mut self) -> anyhow::Result<Option<ControlTelemetry>> {
        Ok(self.telemetry.receive()?.copied())
    }
}

fn path_kind(shape: &PathShape) -> PathKind {
    match shape {
        PathShape::HalfEllipse { .. } => PathKind::HalfEllipse,
        PathShape::Sine { .. } => PathKind::Sine,
        PathShape::Triangle { .. } => PathKind::Triangle,
        PathShape::Polyline { .. } => PathKind::Custom,
    }
}

/// Task paths in the base frame, resampled to the wire limit.
fn task_paths(
    cfg: &VisionConfig,
    paths: &[DrawPath],
    chain: &FrameChain,
    t_cam_board: &Isometry3<f64>,
    ns: u64,
) -> Vec<TaskPath> {
    let max = trocar_shared::messages::MAX_PATH_POINTS;
    paths
        .iter()
        .zip(&cfg.paths)
        .enumerate()
        .map(|(i, (p, spec))| {
            let n = p.points_board.len();
            let pts: Vec<[f64; 3]> = (0..n.min(max))
                .map(|k| {
                    let idx = if n <= max { k } else { k * (n - 1) / (max - 1) };
                    (chain.t_base_cam * (t_cam_board * p.points_board[idx])).coords.into()
                })
                .collect();
            TaskPath::new(i as u32 + 1, path_kind(&spec.shape), ns.max(1), &pts)
        })
        .collect()
}

/// Installs SIGINT/SIGTERM handlers that set the returned flag.
pub fn shutdown_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;
    Ok(stop)
}

/// Runs the service until the source ends or `stop` is set.
pub fn run(cfg: &VisionConfig, outputs: &mut dyn Outputs, stop: &AtomicBool) -> anyhow::Result<RunStats> {
    let (mut pipe, board, paths) = build(cfg)?;
    let mut source = crate::source::open(&cfg.source, &pipe.intrinsics, &board, &pipe.chain)?;
    let mut overlay = Overlay::new(pipe.intrinsics.clone(), paths.clone(), cfg.overlay.tip_history);
    let mut sink = OverlaySink::new(cfg, &pipe.intrinsics)?;
    let mut recorder = start_recording(cfg, &pipe, &board, &paths)?;
    let mut published_pose: Option<Isometry3<f64>> = None;
    let mut stats = StatsRecorder::new(trocar_shared::clock::monotonic_ns());
    let mut telemetry: Option<ControlTelemetry> = None;
    let mut seq = 0u64;
    let mut announced = false;
    while !stop.load(Ordering::Relaxed) {
        let frame: Frame = match source.next_frame() {
            Ok(Some(f)) => f,
            Ok(None) => break,
            Err(e @ crate::source::SourceError::Unreadable { .. }) => {
                tracing::warn!("{e}");
                stats.unreadable();
                seq += 1;
                let msg = pipe.missing_frame(trocar_shared::clock::monotonic_ns(), seq);
                outputs.estimate(&msg)?;
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        seq += 1;
        let res = pipe.process(&frame.image, frame.capture_ns, seq);
        if let Err(e) = &res.pose {
            tracing::debug!(frame = frame.index, "no pose: {e}");
        }
        outputs.estimate(&res.estimate)?;
        if !announced && res.estimate.status == EstimateStatus::Tracking.code() {
            // The line process supervisors (the pipeline demo, tests) wait for.
            announced = true;
            println!("ready vision tracking frame={seq}");
            let _ = std::io::Write::flush(&mut std::io::stdout());
        }
        stats.frame(
            &res.estimate,
            frame.truth_trocar_base.as_ref(),
            trocar_shared::clock::monotonic_ns(),
        );
        // Task paths move with the patient: republish when the board moved more than
        // `path_republish_mm` or 0.1°.
        if let Some(pose) = pipe.last_pose {
            let moved = published_pose.is_none_or(|p| {
                let (a, d) = crate::pose::pose_error(&p, &pose);
                d > cfg.path_republish_mm * 1e-3 || a > 0.1f64.to_radians()
            });
            if moved && !paths.is_empty() {
                for m in task_paths(cfg, &paths, &pipe.chain, &pose, frame.capture_ns) {
                    outputs.task_path(&m)?;
                }
                published_pose = Some(pose);
            }
        }
        let mut tip_base = None;
        if let Some(t) = outputs.telemetry()? {
            overlay.push_tip(Point3::from(t.tip_actual_m));
            tip_base = Some(Point3::from(t.tip_actual_m));
            telemetry = Some(t);
        }
        if let Some(r) = recorder.as_mut() {
            let image = r.image_due(frame.capture_ns).then(|| frame.image.clone());
            r.offer(FrameRecord {
                capture_ns: frame.capture_ns,
                image,
                detection: res.detection.clone(),
                t_cam_board: pipe.last_pose,
                estimate: res.estimate,
                position_cov: pipe.motion.filter().estimate(frame.capture_ns).map(|e| e.position_cov),
                tip_base,
            });
        }
        if sink.active() {
            let mut img = frame.image.clone();
            let hud = Hud {
                status: format!("{:?}", res.estimate.status().unwrap_or(EstimateStatus::Lost)),
                tracking_error_m: telemetry.map(|t| {
                    let (a, d) = (t.tip_actual_m, t.tip_desired_m);
                    ((a[0] - d[0]).powi(2) + (a[1] - d[1]).powi(2) + (a[2] - d[2]).powi(2)).sqrt()
                }),
                rcm_error_m: telemetry.map(|t| t.rcm_error_m),
                controller_state: telemetry
                    .and_then(|t| t.mode())
                    .map(|m| format!("{m:?}"))
                    .unwrap_or_default(),
                latency_ms: Some(trocar_shared::clock::monotonic_ns().saturating_sub(frame.capture_ns) as f64 * 1e-6),
                reprojection_px: res.pose.as_ref().ok().map(|p| p.reprojection_rms_px),
                markers: res.estimate.markers_used,
            };
            overlay.draw(
                &mut img,
                pipe.last_pose.as_ref(),
                &pipe.chain,
                res.detection.as_ref(),
                &hud,
            )?;
            sink.write(&img, frame.index, frame.capture_ns)?;
        }
    }
    sink.finish()?;
    let mut stats = stats.finish(trocar_shared::clock::monotonic_ns());
    stats.estimation = Some(crate::stats::EstimationReport {
        refined: pipe.refined,
        refine_fallbacks: pipe.refine_fallbacks,
        noise_scale: pipe.motion.filter().noise_scale().into(),
    });
    stats.recording = recorder.map(VisionRecorder::finish);
    stats.clock_sync = outputs.clock_report();
    tracing::info!(?stats, "vision service stopped");
    Ok(stats)
}

/// The recording and live view `[recording]` asks for (None: neither). The live address is
/// printed before the ready line, for the operator and for supervisors that wait for it.
fn start_recording(
    cfg: &VisionConfig,
    pipe: &FrameProcessor,
    board: &Board,
    paths: &[DrawPath],
) -> anyhow::Result<Option<VisionRecorder>> {
    if !cfg.recording.enabled() {
        return Ok(None);
    }
    let setup = SceneSetup {
        intrinsics: pipe.intrinsics.clone(),
        paths: paths.to_vec(),
        chain: pipe.chain,
        axis_length_m: 2.0 * board.marker_length_m(),
        tip_history: cfg.overlay.tip_history,
    };
    let mut metadata = std::collections::BTreeMap::new();
    metadata.insert(
        "software".into(),
        format!("trocar-vision {}", env!("CARGO_PKG_VERSION")),
    );
    metadata.insert("board".into(), board.spec().to_toml());
    metadata.insert("base_frame".into(), cfg.recording.base_frame.clone());
    let mut attachments = vec![(
        "vision.toml".to_string(),
        "application/toml".to_string(),
        toml::to_string(cfg).unwrap_or_default().into_bytes(),
    )];
    if let Ok(bytes) = std::fs::read(&cfg.intrinsics) {
        attachments.push(("camera_info.yaml".into(), "application/yaml".into(), bytes));
    }
    let recorder = VisionRecorder::start(&cfg.recording, setup, RecordingInfo { metadata, attachments })?;
    if let Some(url) = recorder.live_url() {
        println!("{}", trocar_recording::live_announcement(url));
        let _ = std::io::Write::flush(&mut std::io::stdout());
    }
    Ok(Some(recorder))
}

/// Overlay outputs: video file, PNG folder, window, report strip.
pub struct OverlaySink {
    strip: Option<FrameStrip>,
    video: Option<opencv::videoio::VideoWriter>,
    png_dir: Option<std::path::PathBuf>,
    window: bool,
    size: opencv::core::Size,
    fps: f64,
    video_path: Option<std::path::PathBuf>,
}

impl OverlaySink {
    pub fn new(cfg: &VisionConfig, intr: &Intrinsics) -> anyhow::Result<Self> {
        let window = match cfg.overlay.window.as_str() {
            "on" => true,
            "off" => false,
            _ => std::env::var_os("DISPLAY").is_some() || std::env::var_os("WAYLAND_DISPLAY").is_some(),
        };
        if let Some(d) = &cfg.overlay.png_dir {
            std::fs::create_dir_all(d).map_err(|e| anyhow::anyhow!("overlay.png_dir {}: {e}", d.display()))?;
        }
        let fps = match &cfg.source {
            crate::config::SourceConfig::Synthetic { fps, .. } | crate::config::SourceConfig::Folder { fps, .. } => {
                *fps
            }
            _ => 30.0,
        };
        Ok(OverlaySink {
            strip: cfg
                .overlay
                .strip
                .as_ref()
                .map(|p| FrameStrip::new(p, cfg.overlay.strip_frames, cfg.overlay.strip_every_s)),
            video: None,
            png_dir: cfg.overlay.png_dir.clone(),
            window,
            size: opencv::core::Size::new(intr.width as i32, intr.height as i32),
            fps,
            video_path: cfg.overlay.video.clone(),
        })
    }

    pub fn active(&self) -> bool {
        self.video_path.is_some() || self.png_dir.is_some() || self.window || self.strip.is_some()
    }

    pub fn write(&mut self, img: &Mat, index: u64, capture_ns: u64) -> anyhow::Result<()> {
        if let Some(s) = &mut self.strip {
            s.offer(img, capture_ns)?;
        }
        if let (Some(p), None) = (&self.video_path, &self.video) {
            let fourcc = opencv::videoio::VideoWriter::fourcc('M', 'J', 'P', 'G')?;
            let size = opencv::core::Size::new(img.cols(), img.rows());
            let w = opencv::videoio::VideoWriter::new(p, fourcc, self.fps, size, true)?;
            if !w.is_opened()? {
                anyhow::bail!("overlay.video: cannot open {} for writing", p.display());
            }
            let _ = self.size;
            self.video = Some(w);
        }
        if let Some(w) = &mut self.video {
            w.write(img)?;
        }
        if let Some(d) = &self.png_dir {
            let f = d.join(format!("overlay_{index:05}.png"));
            opencv::imgcodecs::imwrite_def(&f, img)?;
        }
        if self.window {
            opencv::highgui::imshow("trocar-vision", img)?;
            opencv::highgui::wait_key(1)?;
        }
        Ok(())
    }

    /// At exit: writes the strip.
    pub fn finish(&self) -> anyhow::Result<()> {
        match &self.strip {
            Some(s) => s.write(),
            None => Ok(()),
        }
    }
}
