//! The daemon recording's channels (docs/observability.md): their topics, and the JSON message
//! types that have no Foxglove standard schema. These structs are what the writer writes and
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

/// A message timestamp as Foxglove's JSON messages write one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl From<foxglove::messages::Timestamp> for Time {
    fn from(t: foxglove::messages::Timestamp) -> Self {
        Self {
            sec: t.sec(),
            nsec: t.nsec(),
        }
    }
}

/// The URDF, as ROS's `std_msgs/String` carries it (Foxglove's URDF layer reads a topic of
/// this shape).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "std_msgs/String")]
pub struct RobotDescription {
    pub data: String,
}

/// Joint states with names, in the shape of ROS's `sensor_msgs/JointState`, plus the torques
/// the controller commanded and the daemon sent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct JointStates {
    pub timestamp: Time,
    /// Tick time since the run's start (s): what `trocar-calib` selects samples by.
    pub time_s: f64,
    /// Joint names, base to tip (the URDF's).
    pub name: Vec<String>,
    /// rad.
    pub position: Vec<f64>,
    /// rad/s.
    pub velocity: Vec<f64>,
    /// Measured joint torque (Nm).
    pub effort: Vec<f64>,
    /// The controller's torque before shaping (Nm).
    pub effort_commanded: Vec<f64>,
    /// The torque sent to the robot (Nm).
    pub effort_sent: Vec<f64>,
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
    /// `writer::mode_name`.
    pub mode: String,
    /// `writer::safety_name`.
    pub safety: String,
}
