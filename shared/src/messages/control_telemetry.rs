//! `ControlTelemetry`: what the control daemon did this tick.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use super::check;
use super::{ControllerKind, Header, Mode, SafetyState, ValidationError, WORKSPACE_LIMIT_M};

/// The daemon's own timing measurements since it started (DESIGN.md: "measured and reported by
/// the daemon itself").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("trocar.TimingStats.v1")]
pub struct TimingStats {
    /// Ticks run.
    pub ticks: u64,
    /// Compute time of the last tick, ns.
    pub last_tick_ns: u64,
    /// Worst compute time of any tick, ns.
    pub max_tick_ns: u64,
    /// Worst wake-up lateness against the absolute deadline, ns.
    pub max_wakeup_jitter_ns: u64,
    /// Ticks that ended after their deadline.
    pub missed_deadlines: u64,
}

/// Published by the control daemon every tick (or decimated); vision draws `tip_actual_m` over
/// the image, tools plot the rest.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("trocar.ControlTelemetry.v1")]
pub struct ControlTelemetry {
    /// Sequence number and publish time.
    pub header: Header,
    /// Measured tool tip, m, robot base frame.
    pub tip_actual_m: [f64; 3],
    /// Commanded tool tip, m, robot base frame.
    pub tip_desired_m: [f64; 3],
    /// The trocar position the controller used (possibly frozen), m, robot base frame.
    pub trocar_used_m: [f64; 3],
    /// Distance between the tool shaft and the trocar, m (≥ 0).
    pub rcm_error_m: f64,
    /// Arm swivel (elbow) angle ψ, rad, in −π..=π.
    pub swivel_angle_rad: f64,
    /// [`ControllerKind`] code.
    pub controller: u32,
    /// [`SafetyState`] code.
    pub safety: u32,
    /// [`Mode`] code.
    pub mode: u32,
    /// Explicit padding, must be 0.
    pub reserved: u32,
    /// Tick timing.
    pub timing: TimingStats,
}

impl ControlTelemetry {
    /// The decoded controller.
    pub fn controller(&self) -> Option<ControllerKind> {
        ControllerKind::from_code(self.controller)
    }

    /// The decoded safety state.
    pub fn safety(&self) -> Option<SafetyState> {
        SafetyState::from_code(self.safety)
    }

    /// The decoded mode.
    pub fn mode(&self) -> Option<Mode> {
        Mode::from_code(self.mode)
    }
}

super::impl_message!(ControlTelemetry);

impl ControlTelemetry {
    /// The type's own rules; `validate()` checks the header first, then these.
    fn validate_body(&self) -> Result<(), ValidationError> {
        const RULE: &str = "must be within ±3 m of the robot base";
        check::vec3(
            &self.tip_actual_m,
            WORKSPACE_LIMIT_M,
            ["tip_actual_m[0]", "tip_actual_m[1]", "tip_actual_m[2]"],
            RULE,
        )?;
        check::vec3(
            &self.tip_desired_m,
            WORKSPACE_LIMIT_M,
            ["tip_desired_m[0]", "tip_desired_m[1]", "tip_desired_m[2]"],
            RULE,
        )?;
        check::vec3(
            &self.trocar_used_m,
            WORKSPACE_LIMIT_M,
            ["trocar_used_m[0]", "trocar_used_m[1]", "trocar_used_m[2]"],
            RULE,
        )?;
        check::in_range(
            self.rcm_error_m,
            0.0,
            WORKSPACE_LIMIT_M,
            "rcm_error_m",
            "must be in 0..=3 m",
        )?;
        check::in_range(
            self.swivel_angle_rad,
            -std::f64::consts::PI,
            std::f64::consts::PI,
            "swivel_angle_rad",
            "must be in -pi..=pi",
        )?;
        check::code(self.controller, ControllerKind::from_code, "controller")?;
        check::code(self.safety, SafetyState::from_code, "safety")?;
        check::code(self.mode, Mode::from_code, "mode")?;
        check::reserved(self.reserved, "reserved")?;
        check::require(
            self.timing.max_tick_ns >= self.timing.last_tick_ns,
            "timing.max_tick_ns",
            "must be >= timing.last_tick_ns",
        )
    }
}
