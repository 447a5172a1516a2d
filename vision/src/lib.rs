//! trocar vision: finds the marker board on the patient, turns it into the trocar position in
//! the robot base frame (moving with breathing), and draws the AR task paths and the actual
//! tool path over the camera image. Runs on the camera PC; links OpenCV 4.6 (contrib `aruco`).
//!
//! One concept per module, in pipeline order:
//! [`source`] (camera, video, folder, synthetic) → [`detect`] (markers) → [`pose`] (T_cam_board)
//! → [`refine`] (edge alignment after PnP) → [`trocar`] (base ← cam ← board ← trocar) → [`filter`] (CV Kalman, gating) → [`respiration`]
//! (the breathing cycle learned online, published for the daemon's prediction; [`motion`], the two fed together) → [`overlay`]
//! (AR drawing; [`strip`], the frame strip for reports) and [`service`] (publishing; [`stats`],
//! the run statistics; [`recording`], the MCAP recording and live Foxglove view; [`clock_client`],
//! the clock exchange with a daemon on another host). Around them: [`board`] (board definitions and the 4.6 frame
//! convention), [`intrinsics`] (camera model, camera_info / FileStorage YAML), [`paths`] (task
//! paths in the board frame), [`render`] (exact supersampled synthetic camera), [`phantom`]
//! (breathing motion), [`occlusion`] and [`robustness`] (occluder shapes and the robustness sweep's conditions), [`world`] (the synthetic camera following a simulated world),
//! [`dataset`] (rendered image sets with ground truth), [`config`] (TOML), [`cli`].

pub mod board;
pub mod cli;
pub mod clock_client;
pub mod config;
pub mod dataset;
pub mod detect;
pub mod filter;
pub mod intrinsics;
pub mod motion;
pub mod occlusion;
pub mod overlay;
pub mod paths;
pub mod phantom;
pub mod pose;
pub mod recording;
pub mod refine;
pub mod render;
pub mod respiration;
pub mod robustness;
pub mod service;
pub mod source;
pub mod stats;
pub mod strip;
pub mod trocar;
pub mod world;

pub use board::{Board, BoardSpec};
pub use detect::{Detection, Detector, DetectorConfig};
pub use filter::{FilterConfig, TrocarFilter};
pub use intrinsics::Intrinsics;
pub use pose::{estimate_pose, BoardPose, PoseConfig, PoseError};
pub use render::{Effects, Renderer};
