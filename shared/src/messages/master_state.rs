//! `MasterState`: the haptic master's handle, as read by its driver.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use super::check;
use super::{Header, ValidationError};

/// Buttons the master reports (bit i = button i). Bits above are corrupt.
pub const MASTER_BUTTONS_MASK: u32 = 0xFF;

/// The master handle's state. The daemon moves the tool only while `clutch == 1`; with the
/// clutch open the operator can reposition the handle without moving the tool.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("trocar.MasterState.v1")]
pub struct MasterState {
    /// Sequence number and publish time.
    pub header: Header,
    /// Handle position, m, master base frame.
    pub position_m: [f64; 3],
    /// Handle velocity, m/s, master base frame.
    pub velocity_mps: [f64; 3],
    /// Clutch pedal: 1 = engaged (tool follows), 0 = open.
    pub clutch: u32,
    /// Button bit mask, see [`MASTER_BUTTONS_MASK`].
    pub buttons: u32,
}

impl MasterState {
    /// Whether the clutch pedal is engaged.
    pub fn clutch_engaged(&self) -> bool {
        self.clutch == 1
    }

    /// Whether button `i` (0..8) is pressed.
    pub fn button(&self, i: u32) -> bool {
        i < 8 && self.buttons & (1 << i) != 0
    }
}

super::impl_message!(MasterState);

impl MasterState {
    /// The type's own rules; `validate()` checks the header first, then these.
    fn validate_body(&self) -> Result<(), ValidationError> {
        check::position_and_velocity(&self.position_m, &self.velocity_mps)?;
        check::require(self.clutch <= 1, "clutch", "must be 0 or 1")?;
        check::require(
            self.buttons & !MASTER_BUTTONS_MASK == 0,
            "buttons",
            "only bits 0..8 may be set",
        )
    }
}
