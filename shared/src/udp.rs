//! UDP transport: authenticated frames between two machines (or over loopback).
//!
//! One port per message type (`[udp.ports]`). A publisher sends each message as one
//! [`crate::frame`] datagram; a subscriber binds the port, reads every waiting datagram
//! without blocking and passes each through a [`FrameFilter`]:
//!
//! 1. [`FrameCodec::open`] — size, magic, version, flags, type, length, tag;
//! 2. the sender's [`ReplayWindow`](crate::replay::ReplayWindow) — replayed or out of order;
//! 3. bincode decode, then [`Message::validate`];
//! 4. only then is the replay window advanced and the message kept as the latest value.
//!
//! Anything that fails is dropped and counted under its [`DropReason`] (logged once per reason
//! per second). The receive buffer is a fixed array inside the subscriber one byte longer than
//! the largest frame, so an oversized datagram is detected rather than silently truncated.
//!
//! **Sequence numbers.** The frame sequence is separate from the message's own `header.seq`:
//! it is the sender's wall-clock microseconds at send, strictly increasing per publisher, so a
//! restarted publisher starts above every frame it sent before and its receivers accept it at
//! once without a handshake; a receiver refuses frames from before its own start, outside
//! `udp.max_clock_offset_ms` of its wall clock, or not newer than the last accepted one
//! ([`crate::replay`]) — which makes a replay fail across restarts of either end.
//!
//! **Budget.** A receive call reads every waiting datagram (at most [`MAX_DRAIN`]) into fixed
//! slots in one `recvmmsg` system call ([`crate::datagram_batch`]; datagrams the kernel dropped
//! from a full buffer are counted as [`DropReason::SocketOverflow`]) and screens each header
//! (cheap, no hashing). It then verifies, in arrival order, at
//! most a [`VerifyBudget`] of HMACs — the *newest* candidates, since a latest-value subscriber
//! wants those; older candidates beyond the budget are dropped as [`DropReason::OverBudget`]
//! without hashing. The default budget of [`UdpSubscriber::receive`] is a token bucket:
//! [`VERIFY_PER_MS`] per elapsed millisecond, at most [`VERIFY_BURST`] per call — 8 per 1 ms
//! tick for the daemon, enough for a 30 Hz reader (vision) to verify the 33 frames a 1 kHz
//! stream left since its last call. A tick can instead share one budget over every port
//! ([`UdpSubscriber::receive_within`]). A flood of valid-header, bad-tag frames then costs a
//! bounded time per tick instead of 64 HMACs per port.
//!
//! **Age.** Machines do not share `CLOCK_MONOTONIC`, so the subscriber's age of a sample counts
//! from its *arrival* ([`Latest`]); network delay between machines is not included.

use std::marker::PhantomData;
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};

use crate::clock::{monotonic_ns, realtime_us};
use crate::datagram_batch::{Datagram, DatagramBatch};
use crate::drops::{DropCounters, DropReason};
use crate::field_error::FieldError;
use crate::frame::{FrameCodec, FrameHeader, HEADER_LEN, MAX_FRAME_LEN};
use crate::messages::{decode, encode, encoded_len, Message, ValidationError};
use crate::replay::{FrameClock, SenderWindows};
use crate::staleness::{AgeLimit, Latest};
use crate::transport::TransportError;

/// Most datagrams one [`UdpSubscriber::receive`] reads (in one system call): bounds its work under a flood
/// (the rest wait in the socket buffer for the next tick, or the kernel drops them). 64 lets a
/// subscriber polled at 30 Hz (vision) keep up with a 1 kHz stream (telemetry).
pub const MAX_DRAIN: usize = 64;

/// One receive slot: a byte longer than the largest frame, so an oversized datagram is seen.
const SLOT_LEN: usize = MAX_FRAME_LEN + 1;

/// HMAC verifications [`UdpSubscriber::receive`] earns per elapsed millisecond (its default
/// budget is a token bucket). Sized from `cargo bench -p trocar-shared --bench flood`
/// (docs/safety.md): one verification costs 0.2–0.9 µs with SHA-NI (≈ 4–5× that without), so
/// a 1 kHz tick over 4 ports spends at most 4 × 8 × 0.9 ≈ 30 µs (≈ 150 µs without SHA-NI) on
/// HMACs under a flood, and a port still verifies 8000 frames/s, 8× the fastest genuine stream.
pub const VERIFY_PER_MS: u32 = 8;

/// Most HMAC verifications one [`UdpSubscriber::receive`] spends (the bucket's size): what a
/// caller polling every few ms (or stalled) may catch up on in one call.
pub const VERIFY_BURST: u32 = 64;

/// The per-call budget the tests and docs quote for a 1 kHz caller: [`VERIFY_PER_MS`].
pub const VERIFY_PER_RECEIVE: u32 = VERIFY_PER_MS;

/// How many HMACs may still be computed in this receive call (or this tick, if shared by
/// every subscriber). Plain counter on the stack: no allocation, no lock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VerifyBudget {
    limit: u32,
    used: u32,
}

impl VerifyBudget {
    /// A budget of `limit` verifications.
    pub const fn new(limit: u32) -> Self {
        VerifyBudget { limit, used: 0 }
    }

    /// No limit (tests, tools; never the control tick).
    pub const fn unlimited() -> Self {
        Self::new(u32::MAX)
    }

    /// Spend one verification if any is left.
    pub fn take(&mut self) -> bool {
        if self.used < self.limit {
            self.used += 1;
            true
        } else {
            false
        }
    }

    /// Verifications spent so far.
    pub fn used(&self) -> u32 {
        self.used
    }

    /// Verifications left.
    pub fn remaining(&self) -> u32 {
        self.limit - self.used
    }
}

/// The two clocks a receive call reads once: monotonic (ages, log rate limit) and wall clock
/// (frame sequences).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Now {
    /// `CLOCK_MONOTONIC` ns.
    pub monotonic_ns: u64,
    /// `CLOCK_REALTIME` µs.
    pub wall_us: u64,
}

impl Now {
    /// Both clocks, now (two vDSO reads).
    pub fn read() -> Self {
        Now {
            monotonic_ns: monotonic_ns(),
            wall_us: realtime_us(),
        }
    }
}

/// The socket-free receive pipeline: frame checks, HMAC budget, tag, wall-clock and replay
/// window, decode, validate, counters.
///
/// Separate from the socket so the corpus tests, property tests and the fuzz target drive
/// exactly the code the subscriber runs.
#[derive(Debug, Clone)]
pub struct FrameFilter<T: Message> {
    codec: FrameCodec,
    payload_len: usize,
    clock: FrameClock,
    senders: SenderWindows,
    drops: DropCounters,
    verifications: u64,
    _message: PhantomData<T>,
}

impl<T: Message> FrameFilter<T> {
    /// A filter for frames of `T` checked with `codec` and the wall-clock rules of `clock`.
    pub fn new(codec: FrameCodec, clock: FrameClock) -> Self {
        FrameFilter {
            codec,
            payload_len: encoded_len::<T>(),
            clock,
            senders: SenderWindows::new(),
            drops: DropCounters::new(T::KIND.name()),
            verifications: 0,
            _message: PhantomData,
        }
    }

    /// Whose replay window a frame from `from` is checked against. With a key, the sender's
    /// identity is the key, not the source address (which anyone on the path can pick): a
    /// genuine frame replayed from another address must meet the same window. Without a key
    /// (trusted links only) senders are told apart by address.
    fn identity(&self, from: SocketAddr) -> SocketAddr {
        if self.codec.is_authenticated() {
            SocketAddr::from(([0, 0, 0, 0], 0))
        } else {
            from
        }
    }

    /// [`FrameFilter::accept_within`] with no HMAC budget.
    pub fn accept(&mut self, datagram: &[u8], from: SocketAddr, now: Now) -> Result<(FrameHeader, T), DropReason> {
        self.accept_within(datagram, from, now, &mut VerifyBudget::unlimited())
    }

    /// Accept `datagram` from `from` at `now`, spending at most one verification of `budget`,
    /// or count and return why it was dropped. Never panics, never allocates.
    pub fn accept_within(
        &mut self,
        datagram: &[u8],
        from: SocketAddr,
        now: Now,
        budget: &mut VerifyBudget,
    ) -> Result<(FrameHeader, T), DropReason> {
        let header = self.screen(datagram, now)?;
        self.accept_screened(datagram, &header, from, now, budget)
    }

    /// The cheap first half of [`FrameFilter::accept_within`]: every header check (no hashing,
    /// no budget). A failure is counted and returned.
    pub fn screen(&mut self, datagram: &[u8], now: Now) -> Result<FrameHeader, DropReason> {
        self.codec
            .check_header(datagram, T::KIND, self.payload_len)
            .inspect_err(|r| self.drops.record(*r, None, now.monotonic_ns))
    }

    /// The second half: budget, tag, wall clock, replay window, decode, validate, for a
    /// `datagram` whose `header` came from [`FrameFilter::screen`].
    pub fn accept_screened(
        &mut self,
        datagram: &[u8],
        header: &FrameHeader,
        from: SocketAddr,
        now: Now,
        budget: &mut VerifyBudget,
    ) -> Result<(FrameHeader, T), DropReason> {
        match self.check(datagram, header, from, now, budget) {
            Ok(msg) => {
                self.senders.commit(self.identity(from), header.seq, now.monotonic_ns);
                Ok((*header, msg))
            }
            Err((reason, detail)) => {
                self.drops.record(reason, detail, now.monotonic_ns);
                Err(reason)
            }
        }
    }

    fn check(
        &mut self,
        datagram: &[u8],
        header: &FrameHeader,
        from: SocketAddr,
        now: Now,
        budget: &mut VerifyBudget,
    ) -> Result<T, (DropReason, Option<ValidationError>)> {
        if self.codec.needs_verification() {
            if !budget.take() {
                return Err((DropReason::OverBudget, None));
            }
            self.verifications += 1;
        }
        // Only authenticated fields below: the sequence is not trusted before the tag.
        self.codec.verify_tag(datagram, header).map_err(|r| (r, None))?;
        self.clock.check(header.seq, now.wall_us).map_err(|r| (r, None))?;
        self.senders
            .check(self.identity(from), header.seq)
            .map_err(|r| (r, None))?;
        let payload = &datagram[HEADER_LEN..HEADER_LEN + header.payload_len];
        let msg = decode::<T>(payload).map_err(|_| (DropReason::Undecodable, None))?;
        msg.validate().map_err(|e| (DropReason::Invalid, Some(e)))?;
        Ok(msg)
    }

    /// Count datagrams the kernel dropped before they could be read (full receive buffer).
    pub fn socket_overflow(&mut self, dropped: u64, now: Now) {
        self.drops
            .record_many(DropReason::SocketOverflow, dropped, now.monotonic_ns);
    }

    /// Count a screened frame this call has no HMAC budget for.
    pub fn over_budget(&mut self, now: Now) {
        self.drops.record(DropReason::OverBudget, None, now.monotonic_ns);
    }

    /// Drops so far.
    pub fn drops(&self) -> &DropCounters {
        &self.drops
    }

    /// HMAC verifications computed so far (every tag checked, good or bad).
    pub fn verifications(&self) -> u64 {
        self.verifications
    }

    /// The wall-clock rules in force.
    pub fn clock(&self) -> &FrameClock {
        &self.clock
    }
}

/// Refuse an unauthenticated port off loopback: a keyless frame is only as trustworthy as every
/// process that can reach the address.
fn require_key_off_loopback(codec: &FrameCodec, addr: SocketAddr, field: &str) -> Result<(), TransportError> {
    if !codec.is_authenticated() && !addr.ip().is_loopback() {
        return Err(TransportError::Config(FieldError::new(
            field,
            format!(
                "{} is not loopback and this port has no key: keyless UDP is refused off loopback \
                 (configure udp.keys.<family>)",
                addr.ip()
            ),
        )));
    }
    Ok(())
}

/// Sends `T` as frames to one peer address.
#[derive(Debug)]
pub struct UdpPublisher<T: Message> {
    socket: UdpSocket,
    peer: SocketAddr,
    codec: FrameCodec,
    next_msg_seq: u64,
    last_frame_seq: u64,
    buf: [u8; MAX_FRAME_LEN],
    send_failures: u64,
    _message: PhantomData<T>,
}

impl<T: Message> UdpPublisher<T> {
    /// A publisher sending to `peer` from an ephemeral port. An unauthenticated `codec` is
    /// refused unless `peer` is a loopback address.
    pub fn new(peer: SocketAddr, codec: FrameCodec) -> Result<Self, TransportError> {
        require_key_off_loopback(&codec, peer, "udp.peer_address")?;
        let local: SocketAddr = if peer.is_ipv4() {
            (Ipv4Addr::UNSPECIFIED, 0).into()
        } else {
            (Ipv6Addr::UNSPECIFIED, 0).into()
        };
        let socket = UdpSocket::bind(local).map_err(|e| TransportError::setup("udp publisher bind", e))?;
        socket
            .set_nonblocking(true)
            .map_err(|e| TransportError::setup("udp publisher set_nonblocking", e))?;
        Ok(UdpPublisher {
            socket,
            peer,
            codec,
            next_msg_seq: 1,
            last_frame_seq: 0,
            buf: [0; MAX_FRAME_LEN],
            send_failures: 0,
            _message: PhantomData,
        })
    }

    /// Stamp `msg`, frame it and send it without blocking; returns the stamped copy. A full
    /// socket buffer drops the frame (counted in [`UdpPublisher::send_failures`]) instead of
    /// waiting. No allocation.
    pub fn publish(&mut self, msg: &T) -> Result<T, TransportError> {
        self.publish_at(msg, monotonic_ns())
    }

    /// [`UdpPublisher::publish`] with the header stamped `stamp_ns`.
    pub fn publish_at(&mut self, msg: &T, stamp_ns: u64) -> Result<T, TransportError> {
        let stamped = msg.stamped(self.next_msg_seq, stamp_ns);
        self.next_msg_seq += 1;
        let frame_len = self.frame(&stamped)?;
        match self.socket.send_to(&self.buf[..frame_len], self.peer) {
            Ok(_) => Ok(stamped),
            Err(e) => {
                self.send_failures += 1;
                Err(TransportError::UdpSend(e.kind()))
            }
        }
    }

    /// Encode and seal `msg` into the internal buffer with the next frame sequence: wall-clock
    /// µs now, or one above the last if the clock has not advanced (or stepped back).
    fn frame(&mut self, msg: &T) -> Result<usize, TransportError> {
        let payload_len = encode(msg, &mut self.buf[HEADER_LEN..]).map_err(|_| TransportError::Encode)?;
        let seq = realtime_us().max(self.last_frame_seq + 1);
        self.last_frame_seq = seq;
        Ok(self
            .codec
            .seal(T::KIND, seq, msg.header().stamp_ns, payload_len, &mut self.buf))
    }

    /// Frames that could not be sent.
    pub fn send_failures(&self) -> u64 {
        self.send_failures
    }

    /// Where frames go.
    pub fn peer(&self) -> SocketAddr {
        self.peer
    }
}

/// Latest-value subscriber of `T` on one UDP port.
#[derive(Debug)]
pub struct UdpSubscriber<T: Message> {
    socket: UdpSocket,
    filter: FrameFilter<T>,
    latest: Latest<T>,
    last_frame: Option<FrameHeader>,
    /// `MAX_DRAIN` receive slots of `SLOT_LEN` bytes (allocated once, at bind).
    slots: Box<[u8]>,
    /// The `recvmmsg` headers that fill `slots` in one system call, and what each slot got.
    batch: Box<DatagramBatch<MAX_DRAIN>>,
    datagrams: [Datagram; MAX_DRAIN],
    /// The screened candidates of this call, in arrival order: slot, length, sender, header.
    candidates: [(usize, usize, SocketAddr, FrameHeader); MAX_DRAIN],
    /// Token bucket of the default budget, in thousandths of a verification.
    milli_tokens: u64,
    last_refill_ns: u64,
    verify_per_ms: u32,
    verify_burst: u32,
    max_verifications_per_call: u32,
    receive_calls: u64,
}

impl<T: Message> UdpSubscriber<T> {
    /// Bind `addr` (port 0 = ephemeral, see [`UdpSubscriber::local_addr`]); frames are accepted
    /// from now on (wall clock) and within `max_clock_offset_us` of this machine's wall clock.
    /// An unauthenticated `codec` is refused unless `addr` is a loopback address.
    pub fn bind(
        addr: SocketAddr,
        codec: FrameCodec,
        age_limit: AgeLimit,
        max_clock_offset_us: u64,
    ) -> Result<Self, TransportError> {
        require_key_off_loopback(&codec, addr, "udp.bind_address")?;
        let socket = UdpSocket::bind(addr)
            .map_err(|e| TransportError::setup(&format!("udp bind {addr} ({})", T::KIND.name()), e))?;
        socket
            .set_nonblocking(true)
            .map_err(|e| TransportError::setup("udp subscriber set_nonblocking", e))?;
        let batch = DatagramBatch::new(&socket).map_err(|e| TransportError::setup("udp subscriber SO_RXQ_OVFL", e))?;
        let unspecified = SocketAddr::from(([0, 0, 0, 0], 0));
        Ok(UdpSubscriber {
            batch,
            datagrams: [Datagram {
                len: 0,
                from: unspecified,
            }; MAX_DRAIN],
            socket,
            filter: FrameFilter::new(codec, FrameClock::new(realtime_us(), max_clock_offset_us)),
            latest: Latest::new(age_limit),
            last_frame: None,
            slots: vec![0; MAX_DRAIN * SLOT_LEN].into_boxed_slice(),
            candidates: [(0, 0, unspecified, FrameHeader::EMPTY); MAX_DRAIN],
            milli_tokens: VERIFY_BURST as u64 * 1000,
            last_refill_ns: monotonic_ns(),
            verify_per_ms: VERIFY_PER_MS,
            verify_burst: VERIFY_BURST,
            max_verifications_per_call: 0,
            receive_calls: 0,
        })
    }

    /// Read waiting datagrams (at most [`MAX_DRAIN`]), verify the newest of them within the
    /// token-bucket budget ([`VERIFY_PER_MS`], at most [`VERIFY_BURST`]) in arrival order and keep
    /// the newest accepted message; returns it if there was one. Never blocks, never allocates.
    pub fn receive(&mut self) -> Result<Option<&T>, TransportError> {
        let now_ns = monotonic_ns();
        let elapsed_us = now_ns.saturating_sub(self.last_refill_ns) / 1_000;
        self.last_refill_ns += elapsed_us * 1_000;
        let cap = self.verify_burst as u64 * 1000;
        self.milli_tokens = (self.milli_tokens + elapsed_us.saturating_mul(self.verify_per_ms as u64)).min(cap);
        let mut budget = VerifyBudget::new((self.milli_tokens / 1000) as u32);
        let fresh = self.drain(&mut budget);
        self.milli_tokens -= budget.used() as u64 * 1000;
        Ok(if fresh? { self.latest.get() } else { None })
    }

    /// [`UdpSubscriber::receive`] spending HMAC verifications from `budget`, which the caller
    /// may share across every subscriber of its tick (one bound for the whole tick). Candidates
    /// beyond the budget are read, dropped and counted as [`DropReason::OverBudget`].
    pub fn receive_within(&mut self, budget: &mut VerifyBudget) -> Result<Option<&T>, TransportError> {
        Ok(if self.drain(budget)? { self.latest.get() } else { None })
    }

    /// Read, screen and verify what is waiting; whether a new message was accepted.
    fn drain(&mut self, budget: &mut VerifyBudget) -> Result<bool, TransportError> {
        let now = Now::read();
        let used_before = budget.used();
        self.receive_calls += 1;
        // 1. Read everything waiting (bounded) in one system call and screen the headers.
        let read = self
            .batch
            .receive(&self.socket, &mut self.slots, SLOT_LEN, &mut self.datagrams)
            .map_err(|e| TransportError::UdpReceive(e.kind()))?;
        self.filter.socket_overflow(read.kernel_dropped, now);
        let mut n = 0;
        for i in 0..read.count {
            let Datagram { len, from } = self.datagrams[i];
            // `len == SLOT_LEN` means the datagram was at least one byte longer than a frame
            // can be; `screen` sees the extra byte and reports `Oversized`.
            let slot = &self.slots[i * SLOT_LEN..i * SLOT_LEN + len];
            if let Ok(header) = self.filter.screen(slot, now) {
                self.candidates[n] = (i, len, from, header);
                n += 1;
            }
        }
        // 2. Verify in arrival order, but only as many of the newest as the budget allows.
        let mut fresh = false;
        let first = n.saturating_sub(budget.remaining() as usize);
        for i in 0..n {
            let (slot, len, from, header) = self.candidates[i];
            let frame = &self.slots[slot * SLOT_LEN..slot * SLOT_LEN + len];
            if i < first {
                self.filter.over_budget(now);
                continue;
            }
            if let Ok((header, msg)) = self.filter.accept_screened(frame, &header, from, now, budget) {
                self.latest.store(msg, now.monotonic_ns);
                self.last_frame = Some(header);
                fresh = true;
            }
        }
        self.max_verifications_per_call = self.max_verifications_per_call.max(budget.used() - used_before);
        Ok(fresh)
    }

    /// Block until a datagram is waiting or `timeout` passes (whether one is waiting). For the
    /// clock exchange's own threads, never for the tick: the moment a datagram arrives is what
    /// they measure, and polling would add the poll period to it.
    pub fn wait_readable(&self, timeout: std::time::Duration) -> Result<bool, TransportError> {
        use std::os::fd::AsRawFd;
        let mut fd = libc::pollfd {
            fd: self.socket.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
        // SAFETY: one valid pollfd for the duration of the call.
        let ready = unsafe { libc::poll(&mut fd, 1, ms) };
        if ready < 0 {
            let e = std::io::Error::last_os_error();
            return match e.kind() {
                std::io::ErrorKind::Interrupted => Ok(false),
                kind => Err(TransportError::UdpReceive(kind)),
            };
        }
        Ok(ready > 0)
    }

    /// Change the token bucket of [`UdpSubscriber::receive`]: `per_ms` verifications earned per
    /// elapsed millisecond, at most `burst` per call (each at least 1; the bucket refills).
    pub fn set_verify_rate(&mut self, per_ms: u32, burst: u32) {
        self.verify_per_ms = per_ms.max(1);
        self.verify_burst = burst.max(1);
        self.milli_tokens = self.verify_burst as u64 * 1000;
    }

    /// HMAC verifications computed so far.
    pub fn verifications(&self) -> u64 {
        self.filter.verifications()
    }

    /// The most HMAC verifications any one receive call computed.
    pub fn max_verifications_per_call(&self) -> u32 {
        self.max_verifications_per_call
    }

    /// Receive calls so far.
    pub fn receive_calls(&self) -> u64 {
        self.receive_calls
    }

    /// Wall-clock µs from which frames are accepted (this subscriber's start).
    pub fn accepts_from_us(&self) -> u64 {
        self.filter.clock().not_before_us()
    }

    /// The newest accepted message and its age (from arrival).
    pub fn latest(&self) -> &Latest<T> {
        &self.latest
    }

    /// The frame header of the newest accepted message (sender's stamp and frame sequence).
    pub fn last_frame(&self) -> Option<&FrameHeader> {
        self.last_frame.as_ref()
    }

    /// Drops so far.
    pub fn drops(&self) -> &DropCounters {
        self.filter.drops()
    }

    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.socket
            .local_addr()
            .expect("a bound UDP socket has a local address")
    }
}
