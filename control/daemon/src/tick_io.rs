//! What one tick reads and what it writes, as plain values. The tick is a function of its
//! state and a [`TickInput`] — the robot's sample, the transport messages that arrived, the
//! clock — so the driver records every input and `trocar-control replay RUN_DIR` re-runs the
//! tick on them and reproduces every commanded torque bit for bit (copper-rs's replay).

use crate::robot::{JointHold, Sample, Wait};
use nalgebra::SVector;
use serde::{Deserialize, Serialize};
use trocar_shared::{Command, ControlTelemetry, MasterState, Reply, TaskPath, TrocarEstimate};

/// A message with the time it arrived (this process's `CLOCK_MONOTONIC`, ns): ages count from
/// arrival, as in `trocar_shared::staleness`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stamped<T> {
    pub value: T,
    pub arrival_ns: u64,
}

/// Transport messages that arrived since the previous tick (newest of each kind).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Arrivals {
    pub trocar: Option<Stamped<TrocarEstimate>>,
    pub master: Option<Stamped<MasterState>>,
    pub command: Option<Stamped<Command>>,
    pub path: Option<Stamped<TaskPath>>,
}

/// Everything one tick reads.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TickInput {
    /// The tick's clock (`CLOCK_MONOTONIC`, ns): read once by the driver, never inside the tick.
    pub now_ns: u64,
    /// The robot's measurement, or the silence that came instead.
    pub robot: Wait,
    pub arrivals: Arrivals,
    /// The daemon is stopping (SIGINT/SIGTERM, end of `run.duration_s`): ramp the torque to
    /// zero over `safety.blend_s` instead of leaving the last one applied.
    #[serde(default)]
    pub shutdown: bool,
    /// The run's records are failing to write (`crate::log::WriteHealth`, read by the driver
    /// once per cycle): `LogWriteFailed`, and teleop is not entered.
    #[serde(default)]
    pub log_failing: bool,
}

impl TickInput {
    /// A tick on `sample` with nothing from the transport.
    pub fn sample(now_ns: u64, sample: Sample) -> Self {
        Self {
            now_ns,
            robot: Wait::Sample(sample),
            arrivals: Arrivals::default(),
            shutdown: false,
            log_failing: false,
        }
    }
}

/// Replies one tick can send (a command's answer, a registration's completion).
pub const MAX_REPLIES: usize = 2;

/// Everything one tick writes besides its log records.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TickOutput {
    /// The torque to send (`addJntTrq`, Nm): finite, limited, blended; `None` after a silence
    /// (nothing to answer).
    pub torque: Option<SVector<f64, 7>>,
    /// During the stop: the joint-impedance hold to send with the torque (`stop_hold.rs`).
    pub joint_hold: Option<JointHold>,
    pub telemetry: Option<ControlTelemetry>,
    pub replies: [Option<Reply>; MAX_REPLIES],
}

impl TickOutput {
    pub(crate) fn reply(&mut self, reply: Reply) {
        if let Some(slot) = self.replies.iter_mut().find(|r| r.is_none()) {
            *slot = Some(reply);
        }
    }
}

/// One line of the replay log (`inputs.bin`): a tick's input and the torque it commanded.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayRecord {
    /// The tick's index in the run: a gap means records were dropped (ring full).
    pub seq: u64,
    pub input: TickInput,
    /// `None` for a silence.
    pub torque: Option<[f64; 7]>,
}
