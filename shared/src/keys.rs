//! Who may sign what: message families, their keys, and the per-message key derivation.
//!
//! One key for everything would let any key holder forge any message: the vision PC, which
//! must hold a key to send trocar estimates, could then forge a `Command` ("teleop") or a
//! `MasterState` (a hand motion). So every message belongs to a [`Family`] with its own
//! pre-shared key (`[udp.keys]`), and a host holds only the keys of the families it sends or
//! receives:
//!
//! | family | messages | sent by → received by | key held by |
//! |---|---|---|---|
//! | `command` | `Command`, `Reply` | operator UI → control, control → UI | UI, control |
//! | `master` | `MasterState` | haptic master → control | master, control |
//! | `vision` | `TrocarEstimate`, `TaskPath` | vision → control | vision, control |
//! | `telemetry` | `ControlTelemetry` | control → vision and tools | control, vision, tools |
//!
//! `Reply` is in the command family, not telemetry: a telemetry key holder (the vision PC)
//! must not be able to tell the operator that a stop was accepted when it was not.
//!
//! The HMAC key of one message type is derived from its family key, so a tag binds the frame to
//! its family and message type even if an operator reuses one key file for two families (the
//! config refuses that too): `K_msg = HMAC-SHA256(K_family, "trocar/udp/v2/<family>/<message>")`
//! (HKDF-Expand with one block, RFC 5869 §2.3, where the family key is the pseudo-random key).

use hmac::{Hmac, Mac};
use sha2::Sha256;

use crate::messages::MessageKind;

/// A group of message types authenticated with one pre-shared key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Family {
    /// `Command` and `Reply`: the operator's command channel.
    Command,
    /// `MasterState`: the haptic master's hand motion.
    Master,
    /// `TrocarEstimate` and `TaskPath`: what vision sends to control.
    Vision,
    /// `ControlTelemetry`: what control reports.
    Telemetry,
}

impl Family {
    /// Every family, in config order.
    pub const ALL: [Family; 4] = [Family::Command, Family::Master, Family::Vision, Family::Telemetry];

    /// The family of `kind`.
    pub const fn of(kind: MessageKind) -> Family {
        match kind {
            MessageKind::Command | MessageKind::Reply => Family::Command,
            MessageKind::MasterState => Family::Master,
            MessageKind::TrocarEstimate | MessageKind::TaskPath | MessageKind::ClockProbe => Family::Vision,
            MessageKind::ControlTelemetry | MessageKind::ClockReply => Family::Telemetry,
        }
    }

    /// The config key under `[udp.keys]`.
    pub const fn name(self) -> &'static str {
        match self {
            Family::Command => "command",
            Family::Master => "master",
            Family::Vision => "vision",
            Family::Telemetry => "telemetry",
        }
    }

    /// The dotted config field of this family's key file.
    pub const fn field(self) -> &'static str {
        match self {
            Family::Command => "udp.keys.command",
            Family::Master => "udp.keys.master",
            Family::Vision => "udp.keys.vision",
            Family::Telemetry => "udp.keys.telemetry",
        }
    }

    /// Whether the shared `udp.key_file` may stand in for this family's key. Never for
    /// commands or master state: the shared file is on the vision PC, and whoever holds it
    /// must not be able to steer the arm.
    pub const fn shortcut_allowed(self) -> bool {
        matches!(self, Family::Vision | Family::Telemetry)
    }
}

/// The HMAC key of `kind`'s frames, derived from its family's key (see the module doc).
pub fn message_key(family_key: &[u8], kind: MessageKind) -> [u8; 32] {
    let mut mac = Hmac::<Sha256>::new_from_slice(family_key).expect("HMAC accepts keys of any length");
    mac.update(b"trocar/udp/v2/");
    mac.update(Family::of(kind).name().as_bytes());
    mac.update(b"/");
    mac.update(kind.name().as_bytes());
    mac.finalize().into_bytes().into()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_message_has_one_family_and_keys_differ_per_message() {
        let key = [7u8; 32];
        let mut derived: Vec<[u8; 32]> = MessageKind::ALL.iter().map(|k| message_key(&key, *k)).collect();
        derived.sort();
        derived.dedup();
        assert_eq!(
            derived.len(),
            MessageKind::ALL.len(),
            "one derived key per message type"
        );
        assert_eq!(Family::of(MessageKind::Reply), Family::Command);
        assert!(!Family::Command.shortcut_allowed() && !Family::Master.shortcut_allowed());
    }
}
