//! `trocar-vision` command line: `run`, `detect`, `render`.

use std::path::{Path, PathBuf};

use clap::{Parser, Subcommand};
use nalgebra::Point3;
use serde::Serialize;

use crate::board::{Board, BoardSpec};
use crate::dataset::{self, Sequence, View};
use crate::detect::{Detector, DetectorConfig};
use crate::intrinsics::Intrinsics;
use crate::phantom::Breathing;
use crate::pose::{estimate_refined_pose, PoseConfig};
use crate::refine::Refiner;
use crate::render::Effects;

#[derive(Parser, Debug)]
#[command(
    name = "trocar-vision",
    about = "ArUco trocar tracking, AR overlay and synthetic camera"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run the vision service (publishes TrocarEstimate and TaskPath, until SIGINT/SIGTERM).
    Run {
        #[arg(long)]
        config: PathBuf,
        /// Write the run statistics (JSON) here at exit.
        #[arg(long)]
        stats: Option<PathBuf>,
        /// Serve the camera, its annotations and the trocar estimate live to Foxglove
        /// (WebSocket) on ADDR; without a value 127.0.0.1:8766 (the daemon's default is 8765).
        /// Overrides `recording.live`; another interface only if told (`--live 0.0.0.0:8766`).
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8766")]
        live: Option<std::net::SocketAddr>,
        /// Write an MCAP recording (images, calibration, annotations, estimates) to FILE;
        /// overrides `recording.mcap`.
        #[arg(long, value_name = "FILE")]
        record: Option<PathBuf>,
    },
    /// Detect the board in images and print ids, T_cam_board, reprojection error, trocar.
    Detect {
        #[arg(long)]
        board: PathBuf,
        #[arg(long)]
        intrinsics: PathBuf,
        /// Trocar offset in the board frame, m: `--trocar x,y,z`, e.g. `--trocar 0,0,-0.04`
        /// (default: 4 cm below the board).
        #[arg(long, value_parser = parse_xyz, allow_hyphen_values = true, value_name = "X,Y,Z")]
        trocar: Option<[f64; 3]>,
        #[arg(long)]
        json: bool,
        /// Use the ArUco3 fast path.
        #[arg(long)]
        aruco3: bool,
        #[arg(required = true)]
        images: Vec<PathBuf>,
    },
    /// Render a synthetic data set with ground truth.
    Render {
        #[arg(long)]
        out: PathBuf,
        /// Board file (TOML); default: the 5 × 7 DICT_5X5_100 GridBoard.
        #[arg(long)]
        board: Option<PathBuf>,
        /// Intrinsics file; default: the built-in 1280 × 720 camera.
        #[arg(long)]
        intrinsics: Option<PathBuf>,
        #[arg(long, value_delimiter = ',', default_value = "0.4")]
        distances: Vec<f64>,
        #[arg(long, value_delimiter = ',', default_value = "0,30")]
        tilts: Vec<f64>,
        #[arg(long, value_delimiter = ',', default_value = "0,90")]
        axes: Vec<f64>,
        /// Render a breathing sequence of this many frames at the first distance/tilt instead.
        #[arg(long)]
        breathing_frames: Option<usize>,
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        #[arg(long, default_value_t = 0.25)]
        breathing_hz: f64,
        #[arg(long, default_value_t = 0.005)]
        breathing_amplitude: f64,
        #[arg(long, default_value_t = 2.0)]
        noise: f64,
        #[arg(long, default_value_t = 0.6)]
        blur: f64,
        #[arg(long, default_value_t = 4)]
        supersample: usize,
    },
}

/// One image's result in `detect --json`.
#[derive(Debug, Serialize)]
pub struct DetectReport {
    pub image: String,
    pub ok: bool,
    pub error: Option<String>,
    pub ids: Vec<i32>,
    pub t_cam_board: Option<[[f64; 4]; 4]>,
    pub reprojection_error_px: Option<f64>,
    pub markers_used: u32,
    pub trocar_cam_m: Option<[f64; 3]>,
}

pub fn detect_images(
    board_file: &Path,
    intr_file: &Path,
    trocar: Option<Point3<f64>>,
    aruco3: bool,
    images: &[PathBuf],
) -> anyhow::Result<Vec<DetectReport>> {
    let spec = BoardSpec::load(board_file)?;
    let intr = Intrinsics::load(intr_file)?;
    let board = Board::new(&spec)?;
    let trocar = trocar.unwrap_or_else(|| dataset::default_trocar_in_board(&board));
    let mut det = Detector::new(
        board.clone(),
        DetectorConfig {
            aruco3,
            ..DetectorConfig::default()
        },
    )?;
    let mut refiner = Refiner::new(&board)?;
    let mut out = Vec::new();
    for path in images {
        let mut r = DetectReport {
            image: path.display().to_string(),
            ok: false,
            error: None,
            ids: vec![],
            t_cam_board: None,
            reprojection_error_px: None,
            markers_used: 0,
            trocar_cam_m: None,
        };
        match crate::source::read_image(path) {
            Err(e) => r.error = Some(e.to_string()),
            Ok(img) => match det.detect(&img, Some(&intr)) {
                Err(e) => r.error = Some(format!("{}: {e}", path.display())),
                Ok(d) => {
                    r.ids = d.sorted_ids();
                    match estimate_refined_pose(&img, &d, &board, &intr, &PoseConfig::default(), &mut refiner) {
                        Err(e) => r.error = Some(format!("{}: {e}", path.display())),
                        Ok(p) => {
                            r.ok = true;
                            r.t_cam_board = Some(dataset::matrix_rows(&p.t_cam_board));
                            r.reprojection_error_px = Some(p.reprojection_rms_px);
                            r.markers_used = p.markers_used;
                            r.trocar_cam_m = Some((p.t_cam_board * trocar).coords.into());
                        }
                    }
                }
            },
        }
        out.push(r);
    }
    Ok(out)
}

/// `x,y,z`: three finite numbers separated by commas (no spaces needed, none refused).
fn parse_xyz(text: &str) -> Result<[f64; 3], String> {
    let values: Vec<&str> = text.split(',').map(str::trim).collect();
    let [x, y, z] = values[..] else {
        return Err(format!(
            "expected x,y,z (three numbers, m, separated by commas), got `{text}`"
        ));
    };
    let number = |v: &str| match v.parse::<f64>() {
        Ok(n) if n.is_finite() => Ok(n),
        _ => Err(format!("`{v}` in `{text}` is not a finite number (m)")),
    };
    Ok([number(x)?, number(y)?, number(z)?])
}

/// Runs the CLI; returns the process exit code.
pub fn main_with(cli: Cli) -> anyhow::Result<i32> {
    match cli.command {
        Command::Run {
            config,
            stats,
            live,
            record,
        } => {
            let mut cfg = crate::config::VisionConfig::load(&config)?;
            if live.is_some() {
                cfg.recording.live = live;
            }
            if record.is_some() {
                cfg.recording.mcap = record;
            }
            let tcfg = match &cfg.transport {
                Some(p) => trocar_shared::Config::load(p)?,
                None => trocar_shared::Config::default(),
            };
            if let crate::config::SourceConfig::Synthetic { world: Some(w), .. } = &cfg.source {
                w.check_distinct_from(&tcfg).map_err(|e| e.in_file(&config))?;
            }
            let mut outputs = crate::service::TransportOutputs::new(&tcfg)?;
            let stop = crate::service::shutdown_flag()?;
            let run_stats = crate::service::run(&cfg, &mut outputs, &stop)?;
            if let Some(p) = &stats {
                run_stats.write_json(p)?;
            }
            eprintln!("{}", run_stats.summary());
            Ok(0)
        }
        Command::Detect {
            board,
            intrinsics,
            trocar,
            json,
            aruco3,
            images,
        } => {
            let trocar = trocar.map(|[x, y, z]| Point3::new(x, y, z));
            let reports = detect_images(&board, &intrinsics, trocar, aruco3, &images)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&reports)?);
            } else {
                for r in &reports {
                    match (&r.error, r.t_cam_board, r.trocar_cam_m) {
                        (Some(e), _, _) => println!("{}: ERROR {e} (ids {:?})", r.image, r.ids),
                        (None, Some(t), Some(p)) => println!(
                            "{}: ids {:?}, reprojection {:.3} px, t = [{:.4} {:.4} {:.4}] m, trocar (cam) = [{:.4} {:.4} {:.4}] m",
                            r.image, r.ids, r.reprojection_error_px.unwrap_or(0.0), t[0][3], t[1][3], t[2][3], p[0], p[1], p[2]
                        ),
                        _ => {}
                    }
                }
            }
            Ok(if reports.iter().all(|r| r.ok) { 0 } else { 3 })
        }
        Command::Render {
            out,
            board,
            intrinsics,
            distances,
            tilts,
            axes,
            breathing_frames,
            fps,
            breathing_hz,
            breathing_amplitude,
            noise,
            blur,
            supersample,
        } => {
            let spec = match board {
                Some(b) => BoardSpec::load(&b)?,
                None => BoardSpec::default_grid(),
            };
            let intr = match intrinsics {
                Some(i) => Intrinsics::load(&i)?,
                None => dataset::camera_720p(),
            };
            let views = dataset::sweep_views(&distances, &tilts, &axes);
            let seq = match breathing_frames {
                Some(frames) => Sequence::Breathing {
                    rest: views.first().copied().unwrap_or(View::new(0.4, 20.0, 30.0)),
                    breathing: Breathing {
                        frequency_hz: breathing_hz,
                        amplitude_m: [0.0, 0.0, -breathing_amplitude],
                        ..Breathing::default()
                    },
                    fps,
                    frames,
                },
                None => Sequence::Views(&views),
            };
            let effects = |i: usize| Effects {
                noise_sigma: noise,
                blur_sigma_px: blur,
                seed: i as u64 + 1,
                ..Effects::default()
            };
            let gt = dataset::write_dataset(&out, &intr, &spec, None, seq, supersample, &effects)?;
            eprintln!("wrote {} frames to {}", gt.frames.len(), out.display());
            Ok(0)
        }
    }
}

/// The `trocar-vision` program: logs to stderr (`RUST_LOG`, default info), runs the command line,
/// exits with its status (1 on error). In the library so the cross-process tests can build it.
pub fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .init();
    let cli = <Cli as clap::Parser>::parse();
    match main_with(cli) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!(
                "trocar-vision: error: {}",
                trocar_shared::error_text::error_chain(e.as_ref())
            );
            std::process::exit(1);
        }
    }
}
