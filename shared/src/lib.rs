//! trocar shared crate: every message that crosses a process boundary, and the two ways it
//! travels.
//!
//! * [`messages`] — fixed-size `#[repr(C)]` types, iceoryx2 `ZeroCopySend` and serde + bincode,
//!   each with a `validate()` that rejects NaN/Inf and out-of-range values.
//! * [`transport`] — one publisher/subscriber interface chosen by [`config::Config`]:
//!   [`iox`] (iceoryx2 shared memory, one machine) or [`udp`] (authenticated datagrams, two
//!   machines; frames by [`frame`], keys per message family by [`keys`], replay protection
//!   by [`replay`], drop accounting by [`drops`]).
//! * [`field_error`] — [`FieldError`], the error of every config loader in the workspace: the
//!   file, the dotted field and the rule it broke.
//! * [`staleness`] — the age of the newest sample against a configured limit.
//! * [`loopback_ports`] — free UDP ports on 127.0.0.1 for processes started together, outside
//!   the kernel's ephemeral range.
//! * [`clock_sync`] — the offset and drift between two hosts' monotonic clocks from NTP-style
//!   exchanges (the estimator; the link does not run the exchange yet, docs/pipeline.md).
//!
//! The control daemon receives inside its 1 ms tick, so every receive path here is
//! non-blocking and allocation-free after setup (proved by `tests/no_alloc_receive.rs`), and
//! a sample reaches the caller only after it passed [`messages::Message::validate`].

pub mod clock;
pub mod clock_link;
pub mod clock_sync;
pub mod config;
pub mod datagram_batch;
pub mod drops;
pub mod error_text;
pub mod field_error;
pub mod frame;
pub mod iox;
pub mod keys;
pub mod loopback_ports;
pub mod messages;
pub mod replay;
pub mod respiration;
pub mod sample;
pub mod serde_nan;
pub mod staleness;
pub mod timing;
pub mod transport;
pub mod udp;

pub use config::{Config, TransportKind};
pub use field_error::FieldError;
pub use messages::{
    CaptureClock, ClockProbe, ClockReply, Command, CommandKind, ControlTelemetry, ControllerKind, EstimateStatus,
    Header, MasterState, Message, MessageKind, Mode, PathKind, Reply, ReplyResult, SafetyState, TaskPath, TimingStats,
    TrocarEstimate, ValidationError,
};
pub use staleness::{AgeLimit, Freshness, Latest};
pub use transport::{Publisher, Subscriber, Transport, TransportError};
