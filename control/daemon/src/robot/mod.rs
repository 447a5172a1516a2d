//! One trait for "wait for the robot's state / write the torque" — the swap point between the
//! real LWR4+ (FRI over UDP, clocked by the KRC's packets) and the in-process simulator (clocked
//! by absolute-deadline sleeps). The loop, the controllers and the supervisor never know which
//! one they drive (Drake's "same diagram, one block swapped").
//!
//! This module is robot-neutral; each backend is its own module (`fri.rs`, `sim.rs`) and maps its
//! protocol onto [`LinkStatus`].

mod fri;
mod sim;

pub use fri::FriRobot;
pub use sim::SimRobot;

use serde::{Deserialize, Serialize};
use std::io;
use trocar_controllers::interface::{Joints, RobotState, TrocarMotion};
pub use trocar_fri::remote::JointHold;

/// How good the robot controller says the link is, worst to best (FRI's four `intf.quality`
/// levels; the in-process simulator is always `Perfect`). Below `Ok` the daemon must not command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub enum LinkQuality {
    Unacceptable,
    Bad,
    Ok,
    Perfect,
}

impl LinkQuality {
    /// The level as a number, 0 (unacceptable) to 3 (perfect), for events and logs.
    pub fn level(self) -> u16 {
        self as u16
    }
}

/// The link as the robot reports it with one sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinkStatus {
    /// Our torque is applied (FRI: command mode, drives on, quality above UNACCEPTABLE).
    pub commanding: bool,
    pub quality: LinkQuality,
    pub drives_on: bool,
    /// Measurements missing right before this one (sequence gap).
    pub lost: u64,
    /// This measurement repeats the previous sequence number.
    pub duplicate: bool,
    /// Datagrams the backend refused (not its protocol) since the previous sample.
    pub rejected: u64,
    /// Datagrams from an address other than the KRC's since the previous sample (dropped).
    pub foreign: u64,
    /// Measurements whose sequence went backwards since the previous sample (dropped).
    pub regressed: u64,
    /// The robot's sample period is the configured control period (FRI: the KRC's
    /// `desiredMsrSampleTime`; else the daemon must not command: its q̇ and every rate would be
    /// wrong).
    pub sample_time_ok: bool,
    /// The sample period the robot reports (s).
    pub sample_time_s: f32,
    /// The quality as the backend codes it, for the log (FRI: `intf.quality` as on the wire; a
    /// value FRI does not define reads as `Unacceptable`).
    pub quality_code: u16,
    /// The robot controller's own link statistics (s, s, ratio; FRI: the KRC's `intf.stat`).
    pub robot_latency_s: f32,
    pub robot_jitter_s: f32,
    pub robot_miss_rate: f32,
}

impl Default for LinkStatus {
    fn default() -> Self {
        Self {
            commanding: true,
            quality: LinkQuality::Perfect,
            drives_on: true,
            lost: 0,
            duplicate: false,
            rejected: 0,
            foreign: 0,
            regressed: 0,
            sample_time_ok: true,
            sample_time_s: 0.001,
            quality_code: LinkQuality::Perfect.level(),
            robot_latency_s: 0.0,
            robot_jitter_s: 0.0,
            robot_miss_rate: 0.0,
        }
    }
}

/// One cycle's input from the robot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub state: RobotState,
    pub link: LinkStatus,
    /// The simulator's vision stand-in (sim backend only).
    pub sim_trocar: Option<TrocarMotion>,
    /// How late this sample arrived against its expected time (wake-up jitter), ns.
    pub wakeup_late_ns: u64,
    /// When the torque for this sample must be written (ns, CLOCK_MONOTONIC).
    pub deadline_ns: u64,
}

/// What [`Robot::wait_state`] produced.
// Inline on purpose: boxing the large variant would put a heap allocation on the hot path.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Wait {
    Sample(Sample),
    /// Nothing usable within the receive timeout; `silence_ns` since the last sample. What
    /// arrived instead and was dropped is counted.
    Silence {
        silence_ns: u64,
        /// Datagrams the backend refused (not its protocol).
        rejected: u64,
        /// Datagrams from another address than the robot's.
        foreign: u64,
        /// Measurements whose sequence went backwards.
        regressed: u64,
    },
}

pub trait Robot {
    /// Block until the next state (the loop's clock) or a timeout.
    fn wait_state(&mut self) -> io::Result<Wait>;
    /// Answer the last sample with `tau` (FRI `addJntTrq`, Nm; finite and limited by the caller)
    /// and, during the stop, the joint-impedance `hold` the KRC takes the arm over with
    /// (`stop_hold.rs`).
    fn write_command(&mut self, tau: &Joints, hold: Option<&JointHold>) -> io::Result<()>;
    /// [`Robot::write_command`] without a hold.
    fn write_torque(&mut self, tau: &Joints) -> io::Result<()> {
        self.write_command(tau, None)
    }
    /// Control period (s).
    fn period_s(&self) -> f64;
}
