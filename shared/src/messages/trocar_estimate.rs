//! `TrocarEstimate`: where vision sees the trocar, in the robot base frame.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use super::check;
use super::{BreathingModel, CaptureClock, EstimateStatus, Header, ValidationError};

/// Most ArUco markers a board carries; `markers_used` above this is corrupt.
pub const MAX_MARKERS: u32 = 1024;

/// Largest plausible mean reprojection error; above it the pose is meaningless.
const MAX_REPROJECTION_ERROR_PX: f64 = 100.0;

/// Largest clock uncertainty an estimate may carry (1 s): a bound beyond it is no synchronisation.
const MAX_CLOCK_BOUND_NS: u64 = 1_000_000_000;

/// Largest plausible 1-σ position uncertainty (per axis).
const MAX_POSITION_STD_M: f64 = 1.0;

/// The trocar (remote centre of motion) position estimated by vision, robot base frame.
///
/// Published by vision once per camera frame; the control daemon reads the newest one in its
/// tick and freezes the trocar at the last good value if this goes stale or `status` is not
/// [`EstimateStatus::Tracking`]/[`EstimateStatus::Predicted`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
// v2: `breathing` (the Breathing issue). The encoded length grew, so a v1 datagram is refused
// by length before it is parsed, and an iceoryx2 service of the v1 type does not connect.
// v3: `clock`, `clock_offset_ns`, `clock_bound_ns` (one clock across PCs).
#[type_name("trocar.TrocarEstimate.v3")]
pub struct TrocarEstimate {
    /// Sequence number and publish time.
    pub header: Header,
    /// `CLOCK_MONOTONIC` ns (of the vision machine) when the camera frame was captured; on the
    /// receiver's clock that is `capture_ns + clock_offset_ns` (see `clock`).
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
    /// [`CaptureClock`] code: whether `capture_ns` can be translated to the receiver's clock.
    pub clock: u32,
    /// The respiratory motion model learned up to this capture: what the daemon predicts the
    /// trocar to its tick with (`trocar_shared::respiration::evaluate`); the constant-velocity
    /// kind when the motion is not periodic (start-up, a cough, apnoea, the patient moved).
    pub breathing: BreathingModel,
    /// Receiver's clock − vision's clock at the capture (ns): 0 on one host; vision's estimate
    /// from the clock exchange (`trocar_shared::clock_sync`) when `clock` is `Synchronised`.
    pub clock_offset_ns: i64,
    /// Uncertainty of `clock_offset_ns` (ns): 0 on one host.
    pub clock_bound_ns: u64,
}

impl Default for TrocarEstimate {
    /// All zero (unpublished, so invalid until stamped and filled) except `clock`, which is
    /// `SameHost`: what a producer on the receiver's host (iceoryx2, the simulator) means. A
    /// producer on another host must say `Synchronised` or `Unsynchronised` (vision does).
    fn default() -> Self {
        TrocarEstimate {
            header: Header::default(),
            capture_ns: 0,
            frame_seq: 0,
            position_m: [0.0; 3],
            velocity_mps: [0.0; 3],
            position_std_m: [0.0; 3],
            reprojection_error_px: 0.0,
            markers_used: 0,
            status: 0,
            clock: CaptureClock::SameHost.code(),
            breathing: BreathingModel::default(),
            clock_offset_ns: 0,
            clock_bound_ns: 0,
        }
    }
}

impl TrocarEstimate {
    /// The decoded status (`None` only for an unvalidated message with a bad code).
    pub fn status(&self) -> Option<EstimateStatus> {
        EstimateStatus::from_code(self.status)
    }

    /// The decoded clock (`None` only for an unvalidated message with a bad code).
    pub fn clock(&self) -> Option<CaptureClock> {
        CaptureClock::from_code(self.clock)
    }

    /// This estimate is leaving its host for another (a bridge forwarding iceoryx2 → UDP): a
    /// `SameHost` capture was stamped on this host's clock, which the far side cannot read, so
    /// it becomes `Unsynchronised` (the receiver then predicts nothing and says so). A
    /// `Synchronised` one already names the far side's clock and is left as it is.
    pub fn leaving_host(&mut self) {
        if self.clock() == Some(CaptureClock::SameHost) {
            self.clock = CaptureClock::Unsynchronised.code();
        }
    }

    /// The capture on the receiver's clock, if it can be read there (`None`: unsynchronised, a
    /// bad code, or a translation below zero).
    pub fn capture_on_receiver_ns(&self) -> Option<u64> {
        match self.clock()? {
            CaptureClock::SameHost => Some(self.capture_ns),
            CaptureClock::Synchronised => self.capture_ns.checked_add_signed(self.clock_offset_ns),
            CaptureClock::Unsynchronised => None,
        }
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
        check::code(self.clock, CaptureClock::from_code, "clock")?;
        check::require(
            self.clock_bound_ns <= MAX_CLOCK_BOUND_NS,
            "clock_bound_ns",
            "must be <= 1 s",
        )?;
        if self.clock() == Some(CaptureClock::SameHost) {
            check::require(self.clock_offset_ns == 0, "clock_offset_ns", "must be 0 on one host")?;
            check::require(self.clock_bound_ns == 0, "clock_bound_ns", "must be 0 on one host")?;
        }
        self.breathing.validate()
    }
}
