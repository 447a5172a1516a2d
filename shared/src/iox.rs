//! iceoryx2 transport: zero-copy shared memory between processes on one machine.
//!
//! Each message type is one publish–subscribe service named `<prefix>/<message name>`
//! (e.g. `trocar/trocar_estimate`), opened or created by whichever side comes first with the
//! same settings, so start order does not matter:
//! * `subscriber_max_buffer_size` [`BUFFER_SIZE`] and safe overflow: a slow subscriber loses
//!   its *oldest* samples instead of making the publisher wait, so publishing never blocks;
//! * `history_size` 1: a subscriber that connects late still gets the newest sample (a task
//!   path published once is not missed);
//! * `max_publishers` [`MAX_PUBLISHERS`]: one live publisher plus one slot for the restart of
//!   a crashed one before its stale port is cleaned.
//!
//! **Crashed peers.** A `kill -9`ed process leaves its node, ports and shared memory behind.
//! iceoryx2 removes dead nodes when a node is created and when a service is opened; we also
//! call `try_cleanup_dead_nodes` when [`IoxNode::new`] starts and, if a publisher slot is still
//! taken by a dead one, before retrying the publisher once. The subscriber needs no action:
//! `receive()` connects to the restarted publisher by itself (`tests/iox_recovery.rs`).
//!
//! **Receiving** ([`IoxSubscriber::receive`]) drains at most [`MAX_DRAIN`] samples, copies
//! each `Copy` payload out of shared memory, releases the sample at once, validates, and keeps
//! the newest valid one. No syscall, no allocation, bounded time.

use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::clock::monotonic_ns;
use crate::drops::{DropCounters, DropReason};
use crate::messages::Message;
use crate::staleness::{AgeLimit, Latest};
use crate::transport::TransportError;

/// Samples a subscriber buffers; with safe overflow the oldest are overwritten.
pub const BUFFER_SIZE: usize = 2;
/// Publishers per service: the live one and a restarted one before cleanup.
pub const MAX_PUBLISHERS: usize = 2;
/// Subscribers per service (daemon, bridge, recorder, tools …).
pub const MAX_SUBSCRIBERS: usize = 8;
/// Most samples one [`IoxSubscriber::receive`] takes; bounds its run time even if a publisher
/// floods faster than the tick.
pub const MAX_DRAIN: usize = 2 * BUFFER_SIZE + 1;

/// One iceoryx2 node per thread (ports of `ipc::Service` are not `Send`), with the service
/// prefix.
pub struct IoxNode {
    node: Node<ipc::Service>,
    prefix: String,
}

impl std::fmt::Debug for IoxNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IoxNode").field("prefix", &self.prefix).finish()
    }
}

impl IoxNode {
    /// A node whose services are named `<prefix>/<message>`; removes dead peers' resources.
    pub fn new(prefix: &str) -> Result<Self, TransportError> {
        // iceoryx2's built-in defaults, not a `config/iceoryx2.toml` found via `$PWD` or
        // `$HOME`: the transport must behave the same whatever directory a process starts in.
        let node = NodeBuilder::new()
            .config(&iceoryx2::config::Config::default())
            // The daemon handles SIGINT/SIGTERM itself; iceoryx2 must not swallow them.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| TransportError::setup("iceoryx2 node", e))?;
        let cleaned = node.try_cleanup_dead_nodes();
        if cleaned.cleanups > 0 {
            tracing::info!(cleanups = cleaned.cleanups, "removed resources of dead iceoryx2 nodes");
        }
        Ok(IoxNode {
            node,
            prefix: prefix.to_string(),
        })
    }

    /// The service name of `T`: `<prefix>/<T::KIND.name()>`.
    pub fn service_name<T: Message>(&self) -> String {
        format!("{}/{}", self.prefix, T::KIND.name())
    }

    fn service<T: Message>(
        &self,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>, TransportError>
    {
        let name = self.service_name::<T>();
        let service_name: ServiceName = name.as_str().try_into().map_err(|e| TransportError::setup(&name, e))?;
        self.node
            .service_builder(&service_name)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(BUFFER_SIZE)
            .history_size(1)
            .enable_safe_overflow(true)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .open_or_create()
            .map_err(|e| TransportError::setup(&name, e))
    }

    /// A publisher of `T`.
    pub fn publisher<T: Message>(&self) -> Result<IoxPublisher<T>, TransportError> {
        let service = self.service::<T>()?;
        let create = || service.publisher_builder().max_loaned_samples(1).create();
        let publisher = match create() {
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => {
                // A crashed publisher's port may still hold the slot.
                self.node.try_cleanup_dead_nodes();
                create()
            }
            other => other,
        }
        .map_err(|e| TransportError::setup(&self.service_name::<T>(), e))?;
        Ok(IoxPublisher { publisher, next_seq: 1 })
    }

    /// A latest-value subscriber of `T` with the given age limit.
    pub fn subscriber<T: Message>(&self, age_limit: AgeLimit) -> Result<IoxSubscriber<T>, TransportError> {
        let service = self.service::<T>()?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| TransportError::setup(&self.service_name::<T>(), e))?;
        Ok(IoxSubscriber {
            subscriber,
            latest: Latest::new(age_limit),
            drops: DropCounters::new(T::KIND.name()),
        })
    }
}

/// Publishes `T` into shared memory.
pub struct IoxPublisher<T: Message> {
    publisher: Publisher<ipc::Service, T, ()>,
    next_seq: u64,
}

impl<T: Message> IoxPublisher<T> {
    /// Stamp `msg` (sequence, `CLOCK_MONOTONIC` now) and send it; returns the stamped copy.
    /// Never blocks (safe overflow); no allocation.
    pub fn publish(&mut self, msg: &T) -> Result<T, TransportError> {
        self.publish_at(msg, monotonic_ns())
    }

    /// [`IoxPublisher::publish`] with the header stamped `stamp_ns`.
    pub fn publish_at(&mut self, msg: &T, stamp_ns: u64) -> Result<T, TransportError> {
        let stamped = msg.stamped(self.next_seq, stamp_ns);
        let sample = self.publisher.loan_uninit().map_err(TransportError::Loan)?;
        sample.write_payload(stamped).send().map_err(TransportError::Send)?;
        self.next_seq += 1;
        Ok(stamped)
    }
}

/// Latest-value subscriber of `T` from shared memory.
pub struct IoxSubscriber<T: Message> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    latest: Latest<T>,
    drops: DropCounters,
}

impl<T: Message> IoxSubscriber<T> {
    /// Take what arrived since the last call and keep the newest valid sample; returns it if
    /// there was one. Invalid samples are counted as [`DropReason::Invalid`].
    pub fn receive(&mut self) -> Result<Option<&T>, TransportError> {
        let mut fresh = false;
        for _ in 0..MAX_DRAIN {
            let Some(sample) = self.subscriber.receive().map_err(TransportError::Receive)? else {
                break;
            };
            let msg: T = *sample.payload();
            drop(sample);
            match msg.validate() {
                Ok(()) => {
                    self.latest.store(msg, msg.header().stamp_ns);
                    fresh = true;
                }
                Err(e) => self.drops.record(DropReason::Invalid, Some(e), monotonic_ns()),
            }
        }
        Ok(if fresh { self.latest.get() } else { None })
    }

    /// The newest valid sample and its age.
    pub fn latest(&self) -> &Latest<T> {
        &self.latest
    }

    /// Drops so far.
    pub fn drops(&self) -> &DropCounters {
        &self.drops
    }
}
