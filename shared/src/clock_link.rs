//! The clock exchange on the UDP link (the Breathing issue, item 3): the control host answers
//! probes ([`ClockResponder`]), the vision host sends them and filters the exchanges
//! ([`ClockProber`], [`crate::clock_sync::ClockSync`]), so vision can say how its capture
//! stamps read on the control host's clock.
//!
//! Each role runs in a thread of its own that blocks on its socket
//! ([`UdpSubscriber::wait_readable`]): the arrival stamps t₂ and t₄ are then taken when the
//! datagram is there, not a poll period later. Neither runs in the control tick (a probe is not
//! a tick input, so replay is unaffected). Probes and replies are HMAC-authenticated frames like
//! every other message (`ClockProbe` on the vision key, `ClockReply` on the telemetry key).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crate::clock::monotonic_ns;
use crate::clock_sync::{ClockSync, ClockSyncConfig, Exchange, Rejected};
use crate::drops::DropCounters;
use crate::messages::{ClockProbe, ClockReply};
use crate::transport::{Transport, TransportError};
use crate::udp::{UdpPublisher, UdpSubscriber};

/// How long the threads block before they look at their stop flag.
const STOP_CHECK: Duration = Duration::from_millis(100);

/// A thread of the clock exchange, told to stop when this is dropped (within 100 ms for
/// the responder, one probe period for a prober).
pub struct ClockThread {
    stop: Arc<AtomicBool>,
}

impl ClockThread {
    /// Runs `body` in a thread named `name` until the stop flag it is given is set. Its ports
    /// are opened by the caller, so their errors are the caller's.
    pub fn spawn(name: &str, body: impl FnOnce(&AtomicBool) + Send + 'static) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        std::thread::Builder::new()
            .name(name.into())
            .spawn(move || body(&flag))?;
        Ok(ClockThread { stop })
    }
}

impl Drop for ClockThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Answers every authenticated probe at once (control host).
pub struct ClockResponder {
    probes: UdpSubscriber<ClockProbe>,
    replies: UdpPublisher<ClockReply>,
    answered: u64,
}

impl ClockResponder {
    /// Binds the `clock_probe` port and sends replies to the peer's `clock_reply` port.
    pub fn new(transport: &Transport) -> Result<Self, TransportError> {
        Ok(Self {
            probes: transport.udp_subscriber()?,
            replies: transport.udp_publisher()?,
            answered: 0,
        })
    }

    /// Waits up to `timeout` for a probe and answers the newest one; whether one was answered.
    pub fn serve_once(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        if !self.probes.wait_readable(timeout)? || self.probes.receive()?.is_none() {
            return Ok(false);
        }
        let (Some(probe), Some(arrival_ns)) = (self.probes.latest().get(), self.probes.latest().stamp_ns()) else {
            return Ok(false);
        };
        let reply = ClockReply {
            header: Default::default(),
            probe_stamp_ns: probe.header.stamp_ns,
            probe_arrival_ns: arrival_ns,
        };
        // t₃ is stamped by the publisher as it sends.
        self.replies.publish(&reply)?;
        self.answered += 1;
        Ok(true)
    }

    /// Probes answered so far.
    pub fn answered(&self) -> u64 {
        self.answered
    }

    /// Why datagrams on the `clock_probe` port were dropped (forged, replayed, flooded).
    pub fn drops(&self) -> &DropCounters {
        self.probes.drops()
    }

    /// Serves until `stop` is set; returns the number of probes answered. Send failures (the
    /// peer not up yet) are not fatal: the prober retries.
    pub fn run(mut self, stop: &AtomicBool) -> u64 {
        while !stop.load(Ordering::Relaxed) {
            if let Err(e) = self.serve_once(STOP_CHECK) {
                tracing::debug!("clock responder: {e}");
            }
        }
        self.answered
    }
}

/// What one probe came to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ProbeOutcome {
    /// The exchange went into the filter.
    Taken(Exchange),
    /// The reply came but the filter refused the exchange.
    Refused(Rejected),
    /// No reply to this probe within the timeout (lost, late, or the peer is down).
    NoReply,
}

/// Counters of a prober, for its run statistics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ProbeCounts {
    /// Probes sent.
    pub sent: u64,
    /// Exchanges the filter took.
    pub taken: u64,
    /// Exchanges the filter refused (inconsistent, too slow, not newer).
    pub refused: u64,
    /// Probes without a matching reply in time.
    pub unanswered: u64,
    /// Authenticated replies that answered another probe (late ones, or replayed).
    pub mismatched: u64,
}

/// Sends probes and filters the exchanges (vision host).
pub struct ClockProber {
    probes: UdpPublisher<ClockProbe>,
    replies: UdpSubscriber<ClockReply>,
    sync: ClockSync,
    counts: ProbeCounts,
}

impl ClockProber {
    /// Sends to the peer's `clock_probe` port and binds the `clock_reply` port.
    pub fn new(transport: &Transport, config: ClockSyncConfig) -> Result<Self, TransportError> {
        Ok(Self {
            probes: transport.udp_publisher()?,
            replies: transport.udp_subscriber()?,
            sync: ClockSync::new(config),
            counts: ProbeCounts::default(),
        })
    }

    /// One exchange: send a probe, wait up to `reply_timeout` for the reply that echoes it.
    pub fn exchange(&mut self, reply_timeout: Duration) -> Result<ProbeOutcome, TransportError> {
        let t1_ns = self.probes.publish(&ClockProbe::default())?.header.stamp_ns;
        self.counts.sent += 1;
        let deadline = t1_ns + reply_timeout.as_nanos() as u64;
        loop {
            let left = deadline.saturating_sub(monotonic_ns());
            if left == 0
                || !self
                    .replies
                    .wait_readable(Duration::from_nanos(left).max(Duration::from_millis(1)))?
            {
                self.counts.unanswered += 1;
                return Ok(ProbeOutcome::NoReply);
            }
            if self.replies.receive()?.is_none() {
                continue;
            }
            let (Some(reply), Some(t4_ns)) = (self.replies.latest().get(), self.replies.latest().stamp_ns()) else {
                continue;
            };
            if reply.probe_stamp_ns != t1_ns {
                self.counts.mismatched += 1;
                continue;
            }
            let exchange = Exchange {
                t1_ns,
                t2_ns: reply.probe_arrival_ns,
                t3_ns: reply.header.stamp_ns,
                t4_ns,
            };
            return Ok(match self.sync.add(exchange) {
                Ok(()) => {
                    self.counts.taken += 1;
                    ProbeOutcome::Taken(exchange)
                }
                Err(r) => {
                    self.counts.refused += 1;
                    ProbeOutcome::Refused(r)
                }
            });
        }
    }

    /// Counters so far.
    pub fn counts(&self) -> ProbeCounts {
        self.counts
    }

    /// Why datagrams on the `clock_reply` port were dropped (forged, replayed, flooded).
    pub fn drops(&self) -> &DropCounters {
        self.replies.drops()
    }

    /// The filter itself.
    pub fn sync(&self) -> &ClockSync {
        &self.sync
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::MessageKind;
    use crate::Config;

    /// Two transports on loopback that point at each other, each port free.
    fn pair() -> (Transport, Transport) {
        let mut c = Config {
            transport: crate::TransportKind::Udp,
            ..Default::default()
        };
        for kind in [MessageKind::ClockProbe, MessageKind::ClockReply] {
            let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
            c.udp.ports.set(kind, s.local_addr().unwrap().port());
        }
        (Transport::new(&c).unwrap(), Transport::new(&c).unwrap())
    }

    #[test]
    fn exchanges_over_loopback_find_the_shared_clock_within_the_bound() {
        let (control, vision) = pair();
        let responder = ClockResponder::new(&control).unwrap();
        let mut prober = ClockProber::new(&vision, ClockSyncConfig::default()).unwrap();
        let stop = AtomicBool::new(false);
        std::thread::scope(|s| {
            let served = s.spawn(|| responder.run(&stop));
            for _ in 0..20 {
                prober.exchange(Duration::from_millis(50)).unwrap();
            }
            stop.store(true, Ordering::Relaxed);
            assert!(served.join().unwrap() >= 4);
        });
        // One host: the true offset is 0, so the estimate must be within its own bound of it.
        let e = prober
            .sync()
            .usable(monotonic_ns())
            .expect("a usable offset after 20 exchanges");
        assert!(e.offset_ns.abs() <= e.bound_ns, "{e:?}");
        assert!(e.bound_ns <= 200_000.0, "{e:?}");
        assert!(prober.counts().taken >= 4, "{:?}", prober.counts());
    }

    #[test]
    fn without_a_responder_no_offset_is_usable() {
        let (_control, vision) = pair();
        let mut prober = ClockProber::new(&vision, ClockSyncConfig::default()).unwrap();
        for _ in 0..3 {
            assert_eq!(
                prober.exchange(Duration::from_millis(5)).unwrap(),
                ProbeOutcome::NoReply
            );
        }
        assert_eq!(prober.sync().usable(monotonic_ns()), None);
        assert_eq!(prober.counts().unanswered, 3);
    }
}
