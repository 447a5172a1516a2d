//! Frame sources: V4L2 camera and video files (VideoCapture), image folders, and the synthetic
//! camera (renderer + breathing phantom, or following a simulated world: [`crate::world`]).
//! Each frame carries its capture timestamp (`CLOCK_MONOTONIC`, the clock of trocar-shared)
//! taken right after the grab.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3};
use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};

use crate::board::Board;
use crate::config::SourceConfig;
use crate::intrinsics::Intrinsics;
use crate::phantom::Breathing;
use crate::render::{Effects, Renderer};
use crate::trocar::FrameChain;
use crate::world::World;

/// One image and when it was taken.
pub struct Frame {
    pub image: Mat,
    pub capture_ns: u64,
    pub index: u64,
    /// Synthetic frames: the true T_cam_board.
    pub truth: Option<Isometry3<f64>>,
    /// Synthetic frames: the true trocar, robot base frame (for the run statistics).
    pub truth_trocar_base: Option<Point3<f64>>,
}

#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("cannot open {what}")]
    Open { what: String },
    /// One unusable image; the source can go on with the next.
    #[error("image {path}: unreadable or empty")]
    Unreadable { path: String },
    #[error("source: {0}")]
    Other(String),
    #[error("source.world: {0}")]
    World(String),
    #[error("source: OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// Where frames come from. `Ok(None)` is the end of the stream.
pub trait FrameSource {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError>;
}

/// Reads an image file; empty or unreadable files are an error naming the file.
pub fn read_image(path: &Path) -> Result<Mat, SourceError> {
    let p = path.display().to_string();
    if !path.is_file() {
        return Err(SourceError::Unreadable { path: p });
    }
    let img = opencv::imgcodecs::imread(path, opencv::imgcodecs::IMREAD_UNCHANGED)
        .map_err(|_| SourceError::Unreadable { path: p.clone() })?;
    if img.empty() {
        return Err(SourceError::Unreadable { path: p });
    }
    Ok(img)
}

/// VideoCapture on a V4L2 device or a video file.
pub struct CaptureSource {
    cap: VideoCapture,
    index: u64,
}

impl CaptureSource {
    pub fn camera(device: i32, width: Option<u32>, height: Option<u32>) -> Result<Self, SourceError> {
        let mut cap = VideoCapture::new(device, videoio::CAP_V4L2)?;
        if !cap.is_opened()? {
            return Err(SourceError::Open {
                what: format!("V4L2 camera /dev/video{device}"),
            });
        }
        if let Some(w) = width {
            cap.set(videoio::CAP_PROP_FRAME_WIDTH, w as f64)?;
        }
        if let Some(h) = height {
            cap.set(videoio::CAP_PROP_FRAME_HEIGHT, h as f64)?;
        }
        Ok(CaptureSource { cap, index: 0 })
    }

    pub fn video(path: &Path) -> Result<Self, SourceError> {
        let what = format!("video file {}", path.display());
        if !path.is_file() {
            return Err(SourceError::Open { what });
        }
        let cap = VideoCapture::from_file(path, videoio::CAP_ANY)?;
        if !cap.is_opened()? {
            return Err(SourceError::Open { what });
        }
        Ok(CaptureSource { cap, index: 0 })
    }
}

impl FrameSource for CaptureSource {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let mut image = Mat::default();
        if !self.cap.read(&mut image)? || image.empty() {
            return Ok(None);
        }
        let f = Frame {
            image,
            capture_ns: trocar_shared::clock::monotonic_ns(),
            index: self.index,
            truth: None,
            truth_trocar_base: None,
        };
        self.index += 1;
        Ok(Some(f))
    }
}

/// Images of a folder in file-name order.
pub struct FolderSource {
    files: Vec<PathBuf>,
    next: usize,
}

impl FolderSource {
    pub fn new(dir: &Path) -> Result<Self, SourceError> {
        let rd = std::fs::read_dir(dir).map_err(|e| SourceError::Open {
            what: format!("folder {}: {e}", dir.display()),
        })?;
        let mut files: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                    matches!(
                        e.to_ascii_lowercase().as_str(),
                        "png" | "jpg" | "jpeg" | "bmp" | "tif" | "tiff" | "pgm"
                    )
                })
            })
            .collect();
        files.sort();
        Ok(FolderSource { files, next: 0 })
    }

    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
}

impl FrameSource for FolderSource {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let Some(path) = self.files.get(self.next).cloned() else {
            return Ok(None);
        };
        self.next += 1;
        let image = read_image(&path)?;
        Ok(Some(Frame {
            image,
            capture_ns: trocar_shared::clock::monotonic_ns(),
            index: self.next as u64 - 1,
            truth: None,
            truth_trocar_base: None,
        }))
    }
}

/// What moves the synthetic board.
pub enum Motion {
    /// The breathing phantom around a rest pose (T_cam_board).
    Phantom { rest: Isometry3<f64>, breathing: Breathing },
    /// The newest sample of a simulated world (boxed: the subscriber holds a frame buffer).
    World(Box<World>),
}

/// The synthetic camera: renders the board, moved by [`Motion`], at `fps`.
pub struct SyntheticSource {
    renderer: Renderer,
    chain: FrameChain,
    motion: Motion,
    effects: Effects,
    fps: f64,
    frames: u64,
    index: u64,
    start_ns: u64,
    realtime: bool,
}

impl SyntheticSource {
    /// `chain` gives the true trocar of each frame (and the world mode's camera pose).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        intr: &Intrinsics,
        board: &Board,
        chain: FrameChain,
        motion: Motion,
        effects: Effects,
        fps: f64,
        frames: u64,
        supersample: usize,
        realtime: bool,
    ) -> Result<Self, SourceError> {
        let tex = board.texture(None).map_err(|e| SourceError::Other(e.to_string()))?;
        Ok(SyntheticSource {
            renderer: Renderer::new(intr.clone(), tex, supersample),
            chain,
            motion,
            effects,
            fps,
            frames,
            index: 0,
            start_ns: trocar_shared::clock::monotonic_ns(),
            realtime,
        })
    }
}

impl FrameSource for SyntheticSource {
    fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        if self.frames > 0 && self.index >= self.frames {
            return Ok(None);
        }
        let t = self.index as f64 / self.fps;
        let scheduled_ns = self.start_ns + (t * 1e9) as u64;
        if self.realtime {
            let now = trocar_shared::clock::monotonic_ns();
            if scheduled_ns > now {
                // Pacing a simulated camera, not synchronisation.
                std::thread::sleep(std::time::Duration::from_nanos(scheduled_ns - now));
            }
        }
        let (truth, capture_ns, trocar) = match &mut self.motion {
            Motion::Phantom { rest, breathing } => {
                let pose = breathing.pose_at(rest, t);
                (pose, scheduled_ns, self.chain.trocar_in_base(&pose))
            }
            // The world runs in real time: the frame shows it as it was when read.
            Motion::World(w) => {
                let s = w.sample()?;
                (s.t_cam_board, s.read_ns, s.trocar_base)
            }
        };
        let effects = Effects {
            seed: self.effects.seed.wrapping_add(self.index),
            ..self.effects.clone()
        };
        let image = self.renderer.render(&truth, &effects)?;
        let f = Frame {
            image,
            capture_ns,
            index: self.index,
            truth: Some(truth),
            truth_trocar_base: Some(trocar),
        };
        self.index += 1;
        Ok(Some(f))
    }
}

/// Opens the configured source; `chain` is the configured frame chain (synthetic truth).
pub fn open(
    cfg: &SourceConfig,
    intr: &Intrinsics,
    board: &Board,
    chain: &FrameChain,
) -> Result<Box<dyn FrameSource>, SourceError> {
    Ok(match cfg {
        SourceConfig::Camera { device, width, height } => Box::new(CaptureSource::camera(*device, *width, *height)?),
        SourceConfig::Video { path } => Box::new(CaptureSource::video(path)?),
        SourceConfig::Folder { path, .. } => Box::new(FolderSource::new(path)?),
        SourceConfig::Synthetic {
            fps,
            frames,
            rest,
            breathing,
            effects,
            supersample,
            realtime,
            world,
        } => Box::new(SyntheticSource::new(
            intr,
            board,
            *chain,
            match world {
                Some(w) => Motion::World(Box::new(World::connect(w, *chain)?)),
                None => Motion::Phantom {
                    rest: rest.pose(board),
                    breathing: *breathing,
                },
            },
            effects.clone(),
            *fps,
            *frames,
            *supersample,
            *realtime,
        )?),
    })
}
