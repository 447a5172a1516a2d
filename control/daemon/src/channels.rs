//! The daemon recording's channels (docs/observability.md): their topics, and the JSON message
//! types that have no Foxglove standard schema ([`JointStates`] lives in `trocar_recording::records`:
//! `trocar-calib` reads it). These structs are what the writer writes and
//! what a reader decodes (their JSON schema is derived from them, `schemars`).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// `foxglove.FrameTransforms`: every link of the URDF relative to its parent, from the daemon's
/// forward kinematics.
pub const TF: &str = "/tf";
/// [`RobotDescription`]: the URDF, published once at the start (and kept by the live server).
pub const ROBOT_DESCRIPTION: &str = "/robot_description";
/// [`JointStates`] at the log rate.
pub const JOINT_STATES: &str = "/joint_states";
/// `foxglove.PoseInFrame`: the tool tip (its orientation from the kinematics).
pub const TIP: &str = "/tip";
/// `foxglove.PoseInFrame`: the desired tip (z towards it from the trocar).
pub const TIP_DESIRED: &str = "/tip_desired";
/// `foxglove.PoseInFrame`: the trocar the controller uses (z along the shaft).
pub const TROCAR: &str = "/trocar";
/// `foxglove.PoseInFrame`: the shaft's point closest to the trocar (z along the shaft).
pub const RCM: &str = "/rcm";
/// `foxglove.SceneUpdate`: tool shaft, trocar port and RCM point, abdominal wall, error text.
pub const SCENE: &str = "/scene";
/// [`CycleErrors`] at the log rate: what the plots show.
pub const ERRORS: &str = "/errors";
/// `foxglove.Log`: mode changes, safety events with their reaction, registrations.
pub const LOG: &str = "/log";
/// [`crate::metrics::LoggedEvent`]: each supervisor event as a record.
pub const SAFETY_EVENTS: &str = "/safety_events";
/// [`JointStates`] of the black box dumped at a stop.
pub const BLACKBOX: &str = "/blackbox";
/// [`crate::log::StatsRecord`]: the loop's statistics, every `run.stats_every_s`.
pub const STATS: &str = "/stats";

pub use trocar_recording::records::{JointStates, Time};

/// The URDF, as ROS's `std_msgs/String` carries it (Foxglove's URDF layer reads a topic of
/// this shape).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "std_msgs/String")]
pub struct RobotDescription {
    pub data: String,
}

/// What one logged cycle's errors were (m, rad), and the mode and safety state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CycleErrors {
    pub timestamp: Time,
    pub time_s: f64,
    pub tip_error_m: f64,
    pub rcm_error_m: f64,
    /// NaN (JSON `null`) without a followed vision path.
    pub path_deviation_m: Option<f64>,
    pub swivel_rad: f64,
    /// The force the abdominal wall applies to the shaft at the RCM point, estimated from the
    /// robot's external joint torques (least squares through the point's Jacobian, N; `null`
    /// without the robot's model).
    pub wall_force_estimate_n: Option<f64>,
    /// `writer::mode_name`.
    pub mode: String,
    /// `writer::safety_name`.
    pub safety: String,
}
