//! `TrocarEstimate`: where vision sees the trocar, in the robot base frame.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use super::check;
use super::{BreathingModel, EstimateStatus, Header, ValidationError};

/// Most ArUco markers a board carries; `markers_used` above this is corrupt.
pub const MAX_MARKERS: u32 = 1024;

/// Largest plausible mean reprojection error; above it the pose is meaningless.
const MAX_REPROJECTION_ERROR_PX: f64 = 100.0;

/// Largest plausible 1-σ position uncertainty (per axis).
const MAX_POSITION_STD_M: f64 = 1.0;

/// The trocar (remote centre of motion) position estimated by vision, robot base frame.
///
/// Published by vision once per camera frame; the control daemon reads the newest one in its
/// tick and freezes the trocar at the last good value if this goes stale or `status` is not
/// [`EstimateStatus::Tracking`]/[`EstimateStatus::Predicted`].
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
// v2: `breathing` (the Breathing issue). The encoded length grew, so a v1 datagram is refused
// by length before it is parsed, and an iceoryx2 service of the v1 type does not connect.
#[type_name("trocar.TrocarEstimate.v2")]
pub struct TrocarEstimate {
    /// Sequence number and publish time.
    pub header: Header,
    /// `CLOCK_MONOTONIC` ns (of the vision machine) when the camera frame was captured.
    pub capture_ns: u64,
    /// Camera frame counter the estimate was computed from.
    pub frame_seq: u64,
    /// Trocar position, m, robot base frame.
    pub position_m: [f64; 3],
    /// Trocar velocity, m/s, robot base frame.
    pub velocity_mps: [f64; 3],
    /// 1-σ standard deviation of each position component, m (diagonal of the covariance).
    pub position_std_m: [f64; 3],
    /// Mean marker reprojection error, px.
    pub reprojection_error_px: f64,
    /// Number of markers the estimate used.
    pub markers_used: u32,
    /// [`EstimateStatus`] code.
    pub status: u32,
    /// The respiratory motion model learned up to this capture: what the daemon predicts the
    /// trocar to its tick with (`trocar_shared::respiration::evaluate`); the constant-velocity
    /// kind when the motion is not periodic (start-up, a cough, apnoea, the patient moved).
    pub breathing: BreathingModel,
}

impl TrocarEstimate {
    /// The decoded status (`None` only for an unvalidated message with a bad code).
    pub fn status(&self) -> Option<EstimateStatus> {
        EstimateStatus::from_code(self.status)
    }
}

super::impl_message!(TrocarEstimate);

impl TrocarEstimate {
    /// The type's own rules; `validate()` checks the header first, then these.
    fn validate_body(&self) -> Result<(), ValidationError> {
        check::require(self.capture_ns > 0, "capture_ns", "must be > 0")?;
        check::position_and_velocity(&self.position_m, &self.velocity_mps)?;
        for (s, field) in
            self.position_std_m
                .iter()
                .zip(["position_std_m[0]", "position_std_m[1]", "position_std_m[2]"])
        {
            check::in_range(*s, 0.0, MAX_POSITION_STD_M, field, "must be in 0..=1 m")?;
        }
        check::in_range(
            self.reprojection_error_px,
            0.0,
            MAX_REPROJECTION_ERROR_PX,
            "reprojection_error_px",
            "must be in 0..=100 px",
        )?;
        check::require(self.markers_used <= MAX_MARKERS, "markers_used", "must be <= 1024")?;
        check::code(self.status, EstimateStatus::from_code, "status")?;
        self.breathing.validate()
    }
}
