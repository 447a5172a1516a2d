//! `Command` and `Reply`: operator mode changes and the daemon's answers.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use super::check;
use super::{CommandKind, ControllerKind, Header, Mode, ReplyResult, ValidationError};

/// A mode change requested by the operator (hands-on, register trocar, teleop, stop).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("trocar.Command.v1")]
pub struct Command {
    /// Sequence number and publish time.
    pub header: Header,
    /// Chosen by the sender, echoed in the [`Reply`]; must be ≥ 1.
    pub request_id: u64,
    /// [`CommandKind`] code.
    pub command: u32,
    /// [`ControllerKind`] code for [`CommandKind::Teleop`]; [`ControllerKind::None`] otherwise
    /// (and for teleop means "keep the configured controller").
    pub controller: u32,
}

impl Command {
    /// A command; the header is left for the publisher.
    pub fn new(request_id: u64, command: CommandKind, controller: ControllerKind) -> Self {
        Command {
            header: Header::default(),
            request_id,
            command: command.code(),
            controller: controller.code(),
        }
    }

    /// The decoded command.
    pub fn command(&self) -> Option<CommandKind> {
        CommandKind::from_code(self.command)
    }

    /// The decoded controller argument.
    pub fn controller(&self) -> Option<ControllerKind> {
        ControllerKind::from_code(self.controller)
    }
}

super::impl_message!(Command);

impl Command {
    /// The type's own rules; `validate()` checks the header first, then these.
    fn validate_body(&self) -> Result<(), ValidationError> {
        check::require(self.request_id >= 1, "request_id", "must be >= 1")?;
        check::code(self.command, CommandKind::from_code, "command")?;
        check::code(self.controller, ControllerKind::from_code, "controller")
    }
}

/// The daemon's answer to a [`Command`].
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("trocar.Reply.v1")]
pub struct Reply {
    /// Sequence number and publish time.
    pub header: Header,
    /// The [`Command::request_id`] answered.
    pub request_id: u64,
    /// The [`CommandKind`] code answered.
    pub command: u32,
    /// [`ReplyResult`] code.
    pub result: u32,
    /// [`Mode`] code the daemon is in after handling the command.
    pub mode: u32,
    /// Explicit padding, must be 0.
    pub reserved: u32,
}

impl Reply {
    /// A reply to `command`; the header is left for the publisher.
    pub fn to(command: &Command, result: ReplyResult, mode: Mode) -> Self {
        Reply {
            header: Header::default(),
            request_id: command.request_id,
            command: command.command,
            result: result.code(),
            mode: mode.code(),
            reserved: 0,
        }
    }

    /// The decoded result.
    pub fn result(&self) -> Option<ReplyResult> {
        ReplyResult::from_code(self.result)
    }

    /// The decoded mode.
    pub fn mode(&self) -> Option<Mode> {
        Mode::from_code(self.mode)
    }
}

super::impl_message!(Reply);

impl Reply {
    /// The type's own rules; `validate()` checks the header first, then these.
    fn validate_body(&self) -> Result<(), ValidationError> {
        check::require(self.request_id >= 1, "request_id", "must be >= 1")?;
        check::code(self.command, CommandKind::from_code, "command")?;
        check::code(self.result, ReplyResult::from_code, "result")?;
        check::code(self.mode, Mode::from_code, "mode")?;
        check::reserved(self.reserved, "reserved")
    }
}
