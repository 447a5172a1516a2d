//! Every message that crosses a process boundary.
//!
//! Rules every type here follows, and why:
//! * `#[repr(C)]`, fixed size, only integers, floats and fixed arrays (no `bool`, no Rust
//!   `enum`, no `Option`/`String`/`Vec`): the same bytes live in iceoryx2 shared memory, where a
//!   foreign process could write any bit pattern — every bit pattern must be a valid value, and
//!   [`Message::validate`] then decides whether it is a *sensible* one. Enumerations travel as
//!   `u32` codes with typed accessors ([`codes`]).
//! * Stable iceoryx2 type names (`#[type_name("trocar.<Type>.v1")]`) so that two binaries
//!   built from different crate paths still agree on a service's type.
//! * serde + bincode 2 with fixed-int little-endian encoding ([`WIRE`]): the encoded size is a
//!   constant per type ([`encoded_len`]), which lets the UDP decoder reject wrong lengths before
//!   it parses anything.
//! * A [`Header`] first: a sequence number and a `CLOCK_MONOTONIC` timestamp, both written by
//!   the transport's publisher, so no producer can forget them.

mod big_array;
pub mod breathing_model;
mod check;
mod clock_exchange;
pub mod codes;
mod command;
mod control_telemetry;
mod master_state;
mod task_path;
mod trocar_estimate;

use std::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;
use serde::{de::DeserializeOwned, Deserialize, Serialize};

pub use breathing_model::BreathingModel;
pub use clock_exchange::{ClockProbe, ClockReply};
pub use codes::{CaptureClock, CommandKind, ControllerKind, EstimateStatus, Mode, PathKind, ReplyResult, SafetyState};
pub use command::{Command, Reply};
pub use control_telemetry::{ControlTelemetry, TimingStats};
pub use master_state::{MasterState, MASTER_BUTTONS_MASK};
pub use task_path::{TaskPath, MAX_PATH_POINTS};
pub use trocar_estimate::{TrocarEstimate, MAX_MARKERS};

/// Largest encoded payload of any message, in bytes (a full [`TaskPath`]). Receive buffers are
/// sized from this at compile time; a test checks every type fits.
pub const MAX_PAYLOAD_LEN: usize = 1200;

/// The bincode configuration of the wire: little-endian, fixed-width integers, so a message's
/// encoded length never depends on its values.
pub const WIRE: bincode::config::Configuration<bincode::config::LittleEndian, bincode::config::Fixint> =
    bincode::config::standard()
        .with_little_endian()
        .with_fixed_int_encoding();

/// Sequence number and publish time, first field of every message.
///
/// Both are written by the transport publisher (`Publisher::publish`): `seq` counts from 1 per
/// publisher (0 means "never published", which [`Header::validate`] rejects) and `stamp_ns` is
/// [`crate::clock::monotonic_ns`] at publish time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("trocar.Header.v1")]
pub struct Header {
    /// Per-publisher counter, starting at 1.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` nanoseconds at publish time.
    pub stamp_ns: u64,
}

impl Header {
    /// A published header has `seq ≥ 1` and `stamp_ns > 0`; an all-zero header is a message
    /// that was constructed but never went through a publisher.
    pub fn validate(&self) -> Result<(), ValidationError> {
        check::require(self.seq >= 1, "header.seq", "must be >= 1")?;
        check::require(self.stamp_ns > 0, "header.stamp_ns", "must be > 0")
    }
}

/// Why a message was rejected: the offending field and the rule it broke.
///
/// Both are `&'static str` so that building the error never allocates — validation runs on
/// the control daemon's receive path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {rule}")]
pub struct ValidationError {
    /// Dotted path of the field, e.g. `position_m[2]`.
    pub field: &'static str,
    /// The rule, e.g. `must be finite`.
    pub rule: &'static str,
}

codes::wire_enum! {
    /// The type of a message: its UDP frame type byte and its iceoryx2 service name.
    MessageKind {
        /// [`TrocarEstimate`], vision → control.
        TrocarEstimate = 1,
        /// [`TaskPath`], vision → control.
        TaskPath = 2,
        /// [`ControlTelemetry`], control → vision and tools.
        ControlTelemetry = 3,
        /// [`MasterState`], haptic master → control.
        MasterState = 4,
        /// [`Command`], operator UI → control.
        Command = 5,
        /// [`Reply`], control → operator UI.
        Reply = 6,
        /// [`ClockProbe`], vision → control (UDP only: one clock across PCs).
        ClockProbe = 7,
        /// [`ClockReply`], control → vision (UDP only).
        ClockReply = 8,
    }
}

impl MessageKind {
    /// The snake_case name used in config keys (`[udp.ports] trocar_estimate = …`) and in
    /// iceoryx2 service names (`<prefix>/trocar_estimate`).
    pub const fn name(self) -> &'static str {
        match self {
            MessageKind::TrocarEstimate => "trocar_estimate",
            MessageKind::TaskPath => "task_path",
            MessageKind::ControlTelemetry => "control_telemetry",
            MessageKind::MasterState => "master_state",
            MessageKind::Command => "command",
            MessageKind::Reply => "reply",
            MessageKind::ClockProbe => "clock_probe",
            MessageKind::ClockReply => "clock_reply",
        }
    }

    /// Inverse of [`MessageKind::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|k| k.name() == name)
    }
}

/// A message type that can travel over both transports.
pub trait Message:
    Copy + Debug + PartialEq + Default + ZeroCopySend + Serialize + DeserializeOwned + Send + 'static
{
    /// Frame type byte and service name.
    const KIND: MessageKind;

    /// The header written by the publisher.
    fn header(&self) -> &Header;

    /// Mutable header, for the publisher to stamp.
    fn header_mut(&mut self) -> &mut Header;

    /// Accept only values a controller may act on: header published, every float finite,
    /// every value in its documented range, every code known, reserved fields zero.
    /// Never allocates.
    fn validate(&self) -> Result<(), ValidationError>;

    /// A copy with the header set; what a publisher sends.
    fn stamped(&self, seq: u64, stamp_ns: u64) -> Self {
        let mut msg = *self;
        *msg.header_mut() = Header { seq, stamp_ns };
        msg
    }
}

/// `impl Message for $ty` for a struct whose first field is `header: Header`, whose
/// `MessageKind` variant has the same name, and which has an inherent `validate_body()`.
macro_rules! impl_message {
    ($ty:ident) => {
        impl $crate::messages::Message for $ty {
            const KIND: $crate::messages::MessageKind = $crate::messages::MessageKind::$ty;

            fn header(&self) -> &$crate::messages::Header {
                &self.header
            }

            fn header_mut(&mut self) -> &mut $crate::messages::Header {
                &mut self.header
            }

            fn validate(&self) -> Result<(), ValidationError> {
                self.header.validate()?;
                self.validate_body()
            }
        }
    };
}
pub(crate) use impl_message;

/// Errors of the bincode wire codec.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    /// The output buffer was too small.
    #[error("encode: {0}")]
    Encode(#[from] bincode::error::EncodeError),
    /// The bytes are not a message of this type.
    #[error("decode: {0}")]
    Decode(#[from] bincode::error::DecodeError),
    /// The bytes decoded but did not use exactly `encoded_len` bytes.
    #[error("decode: used {used} of {len} bytes")]
    TrailingBytes {
        /// Bytes consumed by the decoder.
        used: usize,
        /// Bytes given.
        len: usize,
    },
}

/// Encode `msg` into `buf` with [`WIRE`]; returns the number of bytes written
/// (always [`encoded_len::<T>()`](encoded_len)). Never allocates.
pub fn encode<T: Message>(msg: &T, buf: &mut [u8]) -> Result<usize, CodecError> {
    Ok(bincode::serde::encode_into_slice(msg, buf, WIRE)?)
}

/// Decode exactly one `T` from all of `bytes`. Does not validate. Never allocates.
pub fn decode<T: Message>(bytes: &[u8]) -> Result<T, CodecError> {
    let (msg, used) = bincode::serde::decode_from_slice::<T, _>(bytes, WIRE)?;
    if used != bytes.len() {
        return Err(CodecError::TrailingBytes { used, len: bytes.len() });
    }
    Ok(msg)
}

/// The constant encoded length of `T`, in bytes.
pub fn encoded_len<T: Message>() -> usize {
    let mut buf = [0u8; MAX_PAYLOAD_LEN];
    encode(&T::default(), &mut buf).expect("every message fits MAX_PAYLOAD_LEN (tested)")
}

/// Every position in the robot base frame lies within this distance of the base on each axis.
/// The LWR4+ reaches about 1.2 m; 3 m leaves room for a mounted base offset while still
/// rejecting unit mistakes (mm sent as m) and garbage.
pub const WORKSPACE_LIMIT_M: f64 = 3.0;

/// Largest speed component accepted for a trocar or master velocity. A breathing trocar moves
/// at cm/s and a surgeon's hand at well under 1 m/s; 5 m/s is physically impossible for both.
pub const SPEED_LIMIT_MPS: f64 = 5.0;
