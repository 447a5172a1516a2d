//! JSON records that one program writes and another reads: the writer serialises these
//! structs, the reader deserialises the same structs (their JSON schema in the recording is
//! derived from them, `schemars`), so a renamed field breaks the build, not the reader.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A message timestamp as Foxglove's JSON messages write one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Time {
    /// Seconds since the Unix epoch.
    pub sec: u32,
    /// Nanoseconds within the second.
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

/// Joint states with names, in the shape of ROS's `sensor_msgs/JointState`, plus the torques
/// the controller commanded and the daemon sent. Written by the daemon on `/joint_states`,
/// read by `trocar-calib`'s daemon-log reader.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct JointStates {
    /// When the cycle ran, on the recording's clock.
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
    /// The robot's estimate of the external joint torque: what the environment (the abdominal
    /// wall, a hand) applies (Nm).
    pub effort_external: Vec<f64>,
}
