//! One publisher/subscriber interface over both transports, chosen by [`Config::transport`].
//!
//! ```no_run
//! use trocar_shared::{Config, Transport, TrocarEstimate, clock::monotonic_ns};
//! let config = Config::load("trocar.toml".as_ref())?;
//! let transport = Transport::new(&config)?;
//! let mut trocar = transport.subscriber::<TrocarEstimate>()?;   // setup: may allocate
//! loop {                                                         // the 1 ms tick: never does
//!     trocar.receive()?;
//!     match trocar.latest().fresh(monotonic_ns()) {
//!         Some(estimate) => { /* use estimate.position_m */ }
//!         None => { /* stale or never received: freeze the trocar */ }
//!     }
//! #   break;
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! [`Publisher`] and [`Subscriber`] are enums rather than trait objects: dispatch costs a
//! branch, and there is no `Box` to allocate.

use std::cell::OnceCell;
use std::fmt::Debug;
use std::io::ErrorKind;

use iceoryx2::port::{LoanError, ReceiveError, SendError};

use crate::clock::monotonic_ns;
use crate::config::{Config, TransportKind};
use crate::drops::DropCounters;
use crate::field_error::FieldError;
use crate::frame::FrameCodec;
use crate::iox::{IoxNode, IoxPublisher, IoxSubscriber};
use crate::messages::{Message, MessageKind};
use crate::staleness::Latest;
use crate::udp::{UdpPublisher, UdpSubscriber, VerifyBudget};

/// Transport failures. Setup errors carry text (allocation is fine there); the hot-path
/// variants carry only `Copy` codes so returning them never allocates.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// Creating a node, service, port or socket failed.
    #[error("{what}: {detail}")]
    Setup {
        /// What was being created.
        what: String,
        /// The underlying error.
        detail: String,
    },
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] FieldError),
    /// iceoryx2 could not loan a sample.
    #[error("iceoryx2 loan: {0:?}")]
    Loan(LoanError),
    /// iceoryx2 could not deliver a sample.
    #[error("iceoryx2 send: {0:?}")]
    Send(SendError),
    /// iceoryx2 receive failed.
    #[error("iceoryx2 receive: {0:?}")]
    Receive(ReceiveError),
    /// A message did not fit the frame buffer (a bug: every message fits, tested).
    #[error("message does not fit a frame")]
    Encode,
    /// The UDP send failed or would have blocked (frame dropped).
    #[error("udp send: {0}")]
    UdpSend(ErrorKind),
    /// The UDP receive failed.
    #[error("udp receive: {0}")]
    UdpReceive(ErrorKind),
}

impl TransportError {
    pub(crate) fn setup(what: &str, err: impl Debug) -> Self {
        TransportError::Setup {
            what: what.to_string(),
            detail: format!("{err:?}"),
        }
    }
}

/// Creates publishers and subscribers from a [`Config`]. Holds one iceoryx2 node (created on
/// first use) and one UDP frame codec per message type, keys loaded once.
///
/// Not `Send` (iceoryx2 `ipc` ports are not): create one per thread.
pub struct Transport {
    config: Config,
    /// Per message type (index `code − 1`): its codec, or why it has none (e.g. no command key
    /// on the vision PC) — an error only when a UDP port of that type is created.
    codecs: [Result<FrameCodec, FieldError>; MessageKind::ALL.len()],
    iox: OnceCell<IoxNode>,
}

impl Debug for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Transport")
            .field("transport", &self.config.transport)
            .field("codecs", &self.codecs)
            .finish()
    }
}

impl Transport {
    /// Validate `config` and load its keys.
    pub fn new(config: &Config) -> Result<Self, TransportError> {
        config.validate()?;
        let codec = |kind: MessageKind| -> Result<FrameCodec, FieldError> {
            match config.udp_key(kind)? {
                Some(key) => FrameCodec::for_message(&key, kind)
                    .map_err(|e| FieldError::new(crate::keys::Family::of(kind).field(), e.to_string())),
                None => Ok(FrameCodec::unauthenticated()),
            }
        };
        Ok(Transport {
            config: config.clone(),
            codecs: std::array::from_fn(|i| codec(MessageKind::ALL[i])),
            iox: OnceCell::new(),
        })
    }

    /// The same transport with `kind`'s UDP port replaced, bypassing validation so that port
    /// 0 (ephemeral, subscriber only) is possible — for tests and tools.
    pub fn with_udp_port(mut self, kind: crate::MessageKind, port: u16) -> Self {
        self.config.udp.ports.set(kind, port);
        self
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The UDP frame codec of `kind` (keyed with its family's key, if one is configured), or
    /// the config error that leaves it without one.
    pub fn codec(&self, kind: MessageKind) -> Result<&FrameCodec, FieldError> {
        self.codecs[kind.code() as usize - 1].as_ref().map_err(Clone::clone)
    }

    /// The iceoryx2 node, created on first use.
    pub fn iox(&self) -> Result<&IoxNode, TransportError> {
        if let Some(node) = self.iox.get() {
            return Ok(node);
        }
        let node = IoxNode::new(&self.config.iceoryx2.service_prefix)?;
        Ok(self.iox.get_or_init(|| node))
    }

    /// A publisher of `T` on the configured transport.
    pub fn publisher<T: Message>(&self) -> Result<Publisher<T>, TransportError> {
        self.publisher_on(self.config.transport)
    }

    /// A subscriber of `T` on the configured transport.
    pub fn subscriber<T: Message>(&self) -> Result<Subscriber<T>, TransportError> {
        self.subscriber_on(self.config.transport)
    }

    /// A publisher of `T` on `kind` (the bridge uses both).
    pub fn publisher_on<T: Message>(&self, kind: TransportKind) -> Result<Publisher<T>, TransportError> {
        Ok(match kind {
            TransportKind::Iceoryx2 => Publisher::Iceoryx2(self.iox()?.publisher()?),
            TransportKind::Udp => Publisher::Udp(self.udp_publisher()?),
        })
    }

    /// A UDP publisher of `T` to `[udp] peer_address` (whatever `transport` says).
    pub fn udp_publisher<T: Message>(&self) -> Result<UdpPublisher<T>, TransportError> {
        UdpPublisher::new(self.config.udp_peer(T::KIND), self.codec(T::KIND)?.clone())
    }

    /// A UDP subscriber of `T` on `[udp] bind_address` (whatever `transport` says).
    pub fn udp_subscriber<T: Message>(&self) -> Result<UdpSubscriber<T>, TransportError> {
        UdpSubscriber::bind(
            self.config.udp_bind(T::KIND),
            self.codec(T::KIND)?.clone(),
            self.config.age_limit(T::KIND),
            self.config.max_clock_offset_us(),
        )
    }

    /// A subscriber of `T` on `kind` (the bridge uses both).
    pub fn subscriber_on<T: Message>(&self, kind: TransportKind) -> Result<Subscriber<T>, TransportError> {
        let age_limit = self.config.age_limit(T::KIND);
        Ok(match kind {
            TransportKind::Iceoryx2 => Subscriber::Iceoryx2(self.iox()?.subscriber(age_limit)?),
            TransportKind::Udp => Subscriber::Udp(self.udp_subscriber()?),
        })
    }
}

/// Publishes `T` on either transport.
// The UDP variant holds its frame buffer inline: one of these exists per input or output,
// created once, and boxing it would only add a pointer chase to every tick.
#[allow(clippy::large_enum_variant)]
pub enum Publisher<T: Message> {
    /// Shared memory.
    Iceoryx2(IoxPublisher<T>),
    /// UDP frames.
    Udp(UdpPublisher<T>),
}

impl<T: Message> Publisher<T> {
    /// Stamp `msg` with the next sequence number and `CLOCK_MONOTONIC` now, and send it
    /// without blocking. Returns the stamped copy. No allocation.
    pub fn publish(&mut self, msg: &T) -> Result<T, TransportError> {
        self.publish_at(msg, monotonic_ns())
    }

    /// [`Publisher::publish`] with the header stamped `stamp_ns` instead of this process's
    /// clock: a sender on another host's clock (the cross-host clock tests stand one in).
    pub fn publish_at(&mut self, msg: &T, stamp_ns: u64) -> Result<T, TransportError> {
        match self {
            Publisher::Iceoryx2(p) => p.publish_at(msg, stamp_ns),
            Publisher::Udp(p) => p.publish_at(msg, stamp_ns),
        }
    }
}

/// Latest-value subscriber of `T` on either transport.
// The UDP variant holds its frame buffer inline: one of these exists per input or output,
// created once, and boxing it would only add a pointer chase to every tick.
#[allow(clippy::large_enum_variant)]
pub enum Subscriber<T: Message> {
    /// Shared memory.
    Iceoryx2(IoxSubscriber<T>),
    /// UDP frames.
    Udp(UdpSubscriber<T>),
}

impl<T: Message> Subscriber<T> {
    /// Take everything that arrived since the last call (bounded), keep the newest valid
    /// message and return it if there was a new one. Never blocks, never allocates. Over UDP
    /// at most [`crate::udp::VERIFY_PER_MS`] HMACs per elapsed ms (≤ [`crate::udp::VERIFY_BURST`] per call).
    pub fn receive(&mut self) -> Result<Option<&T>, TransportError> {
        match self {
            Subscriber::Iceoryx2(s) => s.receive(),
            Subscriber::Udp(s) => s.receive(),
        }
    }

    /// [`Subscriber::receive`] with HMAC verifications taken from `budget`, which a tick may
    /// share across all its subscribers to bound its total verification time (iceoryx2
    /// samples are not authenticated and spend nothing).
    pub fn receive_within(&mut self, budget: &mut VerifyBudget) -> Result<Option<&T>, TransportError> {
        match self {
            Subscriber::Iceoryx2(s) => s.receive(),
            Subscriber::Udp(s) => s.receive_within(budget),
        }
    }

    /// The newest valid message, with its age against the configured limit.
    pub fn latest(&self) -> &Latest<T> {
        match self {
            Subscriber::Iceoryx2(s) => s.latest(),
            Subscriber::Udp(s) => s.latest(),
        }
    }

    /// Drops so far, per reason.
    pub fn drops(&self) -> &DropCounters {
        match self {
            Subscriber::Iceoryx2(s) => s.drops(),
            Subscriber::Udp(s) => s.drops(),
        }
    }
}
