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
//! it is seeded from wall-clock microseconds when the publisher is created and incremented per
//! frame, so a restarted publisher starts above every frame it sent before (at any rate below
//! 1 MHz) and its receivers accept it at once without a handshake, while replays of its old
//! frames stay rejected.
//!
//! **Age.** Machines do not share `CLOCK_MONOTONIC`, so the subscriber's age of a sample counts
//! from its *arrival* ([`Latest`]); network delay between machines is not included.

use std::io::ErrorKind;
use std::marker::PhantomData;
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};

use crate::clock::{monotonic_ns, realtime_ns};
use crate::drops::{DropCounters, DropReason};
use crate::frame::{FrameCodec, FrameHeader, HEADER_LEN, MAX_FRAME_LEN};
use crate::messages::{decode, encode, encoded_len, Message, ValidationError};
use crate::replay::SenderWindows;
use crate::staleness::{AgeLimit, Latest};
use crate::transport::TransportError;

/// Most datagrams one [`UdpSubscriber::receive`] reads: bounds its run time under a flood
/// (the rest wait in the socket buffer for the next tick).
pub const MAX_DRAIN: usize = 64;

/// The socket-free receive pipeline: frame checks, replay window, decode, validate, counters.
///
/// Separate from the socket so the corpus tests, property tests and the fuzz target drive
/// exactly the code the subscriber runs.
#[derive(Debug, Clone)]
pub struct FrameFilter<T: Message> {
    codec: FrameCodec,
    payload_len: usize,
    senders: SenderWindows,
    drops: DropCounters,
    _message: PhantomData<T>,
}

impl<T: Message> FrameFilter<T> {
    /// A filter for frames of `T` checked with `codec`.
    pub fn new(codec: FrameCodec) -> Self {
        FrameFilter {
            codec,
            payload_len: encoded_len::<T>(),
            senders: SenderWindows::new(),
            drops: DropCounters::new(T::KIND.name()),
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

    /// Accept `datagram` from `from` at `now_ns`, or count and return why it was dropped.
    /// Never panics, never allocates.
    pub fn accept(&mut self, datagram: &[u8], from: SocketAddr, now_ns: u64) -> Result<(FrameHeader, T), DropReason> {
        match self.check(datagram, from) {
            Ok((header, msg)) => {
                self.senders.commit(self.identity(from), header.seq, now_ns);
                Ok((header, msg))
            }
            Err((reason, detail)) => {
                self.drops.record(reason, detail, now_ns);
                Err(reason)
            }
        }
    }

    fn check(
        &self,
        datagram: &[u8],
        from: SocketAddr,
    ) -> Result<(FrameHeader, T), (DropReason, Option<ValidationError>)> {
        let (header, payload) = self
            .codec
            .open(datagram, T::KIND, self.payload_len)
            .map_err(|r| (r, None))?;
        self.senders
            .check(self.identity(from), header.seq)
            .map_err(|r| (r, None))?;
        let msg = decode::<T>(payload).map_err(|_| (DropReason::Undecodable, None))?;
        msg.validate().map_err(|e| (DropReason::Invalid, Some(e)))?;
        Ok((header, msg))
    }

    /// Drops so far.
    pub fn drops(&self) -> &DropCounters {
        &self.drops
    }
}

/// Sends `T` as frames to one peer address.
#[derive(Debug)]
pub struct UdpPublisher<T: Message> {
    socket: UdpSocket,
    peer: SocketAddr,
    codec: FrameCodec,
    next_msg_seq: u64,
    next_frame_seq: u64,
    buf: [u8; MAX_FRAME_LEN],
    send_failures: u64,
    _message: PhantomData<T>,
}

impl<T: Message> UdpPublisher<T> {
    /// A publisher sending to `peer` from an ephemeral port.
    pub fn new(peer: SocketAddr, codec: FrameCodec) -> Result<Self, TransportError> {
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
            next_frame_seq: (realtime_ns() / 1_000).max(1),
            buf: [0; MAX_FRAME_LEN],
            send_failures: 0,
            _message: PhantomData,
        })
    }

    /// Stamp `msg`, frame it and send it without blocking; returns the stamped copy. A full
    /// socket buffer drops the frame (counted in [`UdpPublisher::send_failures`]) instead of
    /// waiting. No allocation.
    pub fn publish(&mut self, msg: &T) -> Result<T, TransportError> {
        let stamped = msg.stamped(self.next_msg_seq, monotonic_ns());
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

    /// Encode and seal `msg` into the internal buffer with the next frame sequence.
    fn frame(&mut self, msg: &T) -> Result<usize, TransportError> {
        let payload_len = encode(msg, &mut self.buf[HEADER_LEN..]).map_err(|_| TransportError::Encode)?;
        let seq = self.next_frame_seq;
        self.next_frame_seq += 1;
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
    buf: [u8; MAX_FRAME_LEN + 1],
}

impl<T: Message> UdpSubscriber<T> {
    /// Bind `addr` (port 0 = ephemeral, see [`UdpSubscriber::local_addr`]).
    pub fn bind(addr: SocketAddr, codec: FrameCodec, age_limit: AgeLimit) -> Result<Self, TransportError> {
        let socket = UdpSocket::bind(addr)
            .map_err(|e| TransportError::setup(&format!("udp bind {addr} ({})", T::KIND.name()), e))?;
        socket
            .set_nonblocking(true)
            .map_err(|e| TransportError::setup("udp subscriber set_nonblocking", e))?;
        Ok(UdpSubscriber {
            socket,
            filter: FrameFilter::new(codec),
            latest: Latest::new(age_limit),
            last_frame: None,
            buf: [0; MAX_FRAME_LEN + 1],
        })
    }

    /// Read every waiting datagram (at most [`MAX_DRAIN`]) and keep the newest accepted
    /// message; returns it if there was one. Never blocks, never allocates.
    pub fn receive(&mut self) -> Result<Option<&T>, TransportError> {
        let mut fresh = false;
        let now = monotonic_ns();
        for _ in 0..MAX_DRAIN {
            let (n, from) = match self.socket.recv_from(&mut self.buf) {
                Ok(got) => got,
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                // ICMP errors of earlier sends surface here on some systems; not fatal.
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => continue,
                Err(e) => return Err(TransportError::UdpReceive(e.kind())),
            };
            // `n == buf.len()` means the datagram was at least one byte longer than a frame
            // can be; `open` sees the extra byte and reports `Oversized`.
            if let Ok((header, msg)) = self.filter.accept(&self.buf[..n], from, now) {
                self.latest.store(msg, now);
                self.last_frame = Some(header);
                fresh = true;
            }
        }
        Ok(if fresh { self.latest.get() } else { None })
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
