//! `ClockProbe` and `ClockReply`: the NTP-style exchange by which vision learns the control
//! host's clock (the Breathing issue, item 3; [`crate::clock_sync`]).
//!
//! Vision sends a probe (t₁ = its header stamp, vision's clock); the daemon's clock responder
//! answers at once with t₁ echoed, t₂ = the probe's arrival and t₃ = the reply's header stamp
//! (both on the control host's clock); vision stamps t₄ at the reply's arrival. Both kinds travel
//! authenticated on the UDP link (probe: the vision key, reply: the telemetry key), so a forged
//! reply is dropped before it is parsed, and a replayed one fails the frame's replay window and
//! then [`crate::clock_sync::ClockSync::add`]'s "newer than the last" rule.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use super::check;
use super::{Header, ValidationError};

/// A request for the peer's time; t₁ is the header stamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("trocar.ClockProbe.v1")]
pub struct ClockProbe {
    /// Sequence number and send time (t₁, the prober's clock).
    pub header: Header,
}

super::impl_message!(ClockProbe);

impl ClockProbe {
    /// Nothing beyond a published header.
    fn validate_body(&self) -> Result<(), ValidationError> {
        Ok(())
    }
}

/// The answer to one [`ClockProbe`]; t₃ is the header stamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("trocar.ClockReply.v1")]
pub struct ClockReply {
    /// Sequence number and send time (t₃, the responder's clock).
    pub header: Header,
    /// The probe's header stamp, echoed (t₁, the prober's clock): which probe this answers.
    pub probe_stamp_ns: u64,
    /// When the probe arrived (t₂, the responder's clock).
    pub probe_arrival_ns: u64,
}

super::impl_message!(ClockReply);

impl ClockReply {
    /// t₁ and t₂ published, and t₂ ≤ t₃ (a reply sent before its probe arrived is forged).
    fn validate_body(&self) -> Result<(), ValidationError> {
        check::require(self.probe_stamp_ns > 0, "probe_stamp_ns", "must be > 0")?;
        check::require(self.probe_arrival_ns > 0, "probe_arrival_ns", "must be > 0")?;
        check::require(
            self.probe_arrival_ns <= self.header.stamp_ns,
            "probe_arrival_ns",
            "must be <= header.stamp_ns (the reply is sent after the probe arrived)",
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::Message;

    #[test]
    fn a_reply_sent_before_its_probe_arrived_is_refused_by_name() {
        let reply = ClockReply {
            header: Header { seq: 1, stamp_ns: 100 },
            probe_stamp_ns: 5,
            probe_arrival_ns: 101,
        };
        let e = reply.validate().unwrap_err();
        assert_eq!(e.field, "probe_arrival_ns");
        let ok = ClockReply {
            probe_arrival_ns: 100,
            ..reply
        };
        assert_eq!(ok.validate(), Ok(()));
        let unpublished = ClockReply {
            probe_stamp_ns: 0,
            ..ok
        };
        assert_eq!(unpublished.validate().unwrap_err().field, "probe_stamp_ns");
    }
}
