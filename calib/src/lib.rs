//! trocar calibration: everything between unboxing a camera and a trusted trocar position in the
//! robot base frame (the "Calibration" issue; procedure in `docs/calibration.md`).
//!
//! One concept per module, in the order a lab uses them:
//! [`board_image`] (printable boards) → [`intrinsics`] (camera model from ChArUco/chessboard
//! views) → [`handeye`] (camera pose in the robot base frame, eye-to-hand) → [`pivot`] (tool tip
//! offset in the flange frame) → [`trocar`] (trocar from shaft lines; the daemon's solver).
//! Around them: [`target`] (board files incl. plain chessboards), [`poses`] (flange pose CSV), [`daemon_log`] (flange poses from a daemon run log),
//! [`table`] (CSV with line/column errors), [`cli`].

pub mod board_image;
pub mod cli;
pub mod daemon_log;
pub mod handeye;
pub mod intrinsics;
pub mod pivot;
pub mod poses;
pub mod table;
pub mod target;
pub mod trocar;
