//! Replay protection for UDP frames, while a subscriber runs *and across its restarts*.
//!
//! **Sequence = the sender's wall clock.** A publisher numbers its frames with its
//! `CLOCK_REALTIME` in microseconds, bumped by one when the clock has not advanced (or stepped
//! back), so its sequence strictly increases and a restarted publisher starts above everything
//! it sent before. The sequence is inside the HMAC, so only a key holder can choose it.
//!
//! A subscriber accepts an authenticated frame only if ([`FrameClock`]):
//! 1. the sequence is not before the subscriber's own start (its wall clock when it bound the
//!    port) — [`DropReason::BeforeStart`]. This is what survives a restart: every frame
//!    captured before it is older than the new subscriber, with no state on disk;
//! 2. the sequence is within `max_offset` (`udp.max_clock_offset_ms`) of the subscriber's wall
//!    clock — [`DropReason::Expired`] behind, [`DropReason::FromFuture`] ahead. This bounds how
//!    long a withheld frame stays usable, and keeps a sender with a wrong clock from locking
//!    out the genuine stream (a far-future sequence would otherwise become `highest`);
//! 3. the sequence is above the newest accepted one ([`ReplayWindow`]) — while running.
//!
//! Why not the alternatives (docs/transport.md, "Replay across restarts"): a persisted
//! high-water mark needs file I/O, which the 1 kHz tick must never do, and a writer thread
//! leaves the frames accepted since its last write replayable after a crash; a per-connection
//! nonce needs a handshake on every one-way stream (vision → control has no return path of its
//! own) and a stall before the first frame after each restart. The wall clock costs one vDSO
//! read per receive call and needs the two PCs' clocks within `max_offset` of each other
//! (NTP/chrony on the lab LAN keeps them within a millisecond). What remains: after a restart,
//! a frame captured less than the sender's clock *lead* before it (bounded by `max_offset`,
//! in practice the NTP error) could be replayed once.
//!
//! **The window.** The IPsec anti-replay window (RFC 4303 §3.4.3): `highest` is the newest
//! sequence accepted, bit `i` of `seen` says whether `highest − i` was accepted. Unlike IPsec
//! we accept only `seq > highest`: the receiver keeps a *latest value*, which must never go
//! backwards. The bitmap still earns its place by telling the two kinds of old frame apart
//! in the counters — [`DropReason::Replayed`] (seen before, or older than the window and so not
//! provably fresh: an attack or a duplicating network) and [`DropReason::OutOfOrder`] (never
//! seen, just late: network reordering).
//!
//! Windows are committed only for frames that passed the tag check and validation, so a
//! forger cannot advance a window and lock the real sender out.
//!
//! A sender is whatever identity the caller passes: `udp::FrameFilter` passes one fixed identity
//! when frames are authenticated (the key is the sender; a replay from a new address must not
//! get a fresh window) and the source address otherwise. The table is a fixed array (no allocation); when
//! it is full the sender silent for longest is evicted.

use std::net::SocketAddr;

use crate::drops::DropReason;

/// Width of the window in sequence numbers.
pub const WINDOW: u64 = 64;

/// Senders tracked at once per subscriber.
pub const MAX_SENDERS: usize = 8;

/// The wall-clock rules 1 and 2 of the module doc: is a frame sequence (sender wall-clock µs)
/// recent enough, and not older than this subscriber?
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameClock {
    /// Wall-clock µs when the subscriber started: earlier sequences are `BeforeStart`.
    not_before_us: u64,
    /// Largest accepted |sequence − receiver wall clock|, µs.
    max_offset_us: u64,
}

impl FrameClock {
    /// A subscriber started at wall-clock `started_us`, tolerating `max_offset_us` between the
    /// sender's and its own clock (network delay included).
    pub const fn new(started_us: u64, max_offset_us: u64) -> Self {
        FrameClock {
            not_before_us: started_us,
            max_offset_us,
        }
    }

    /// No wall-clock rule at all (every sequence passes): only for fuzzing and for tests of
    /// the other checks.
    pub const fn disabled() -> Self {
        FrameClock {
            not_before_us: 0,
            max_offset_us: u64::MAX,
        }
    }

    /// Check `seq_us` against the receiver's wall clock `now_us`.
    pub fn check(&self, seq_us: u64, now_us: u64) -> Result<(), DropReason> {
        if seq_us.saturating_add(self.max_offset_us) < now_us {
            Err(DropReason::Expired)
        } else if seq_us > now_us.saturating_add(self.max_offset_us) {
            Err(DropReason::FromFuture)
        } else if seq_us < self.not_before_us {
            Err(DropReason::BeforeStart)
        } else {
            Ok(())
        }
    }

    /// The subscriber's start, wall-clock µs.
    pub fn not_before_us(&self) -> u64 {
        self.not_before_us
    }
}

/// The anti-replay window of one sender.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayWindow {
    /// Newest accepted sequence; 0 = nothing accepted yet (sequence 0 is never valid).
    highest: u64,
    /// Bit `i` set ⇔ `highest − i` was accepted.
    seen: u64,
}

impl ReplayWindow {
    /// Would `seq` be accepted? Does not change the window.
    pub fn check(&self, seq: u64) -> Result<(), DropReason> {
        if seq > self.highest {
            return Ok(());
        }
        let behind = self.highest - seq;
        if behind >= WINDOW || seq == 0 || self.seen & (1 << behind) != 0 {
            Err(DropReason::Replayed)
        } else {
            Err(DropReason::OutOfOrder)
        }
    }

    /// Record `seq` as accepted. Call only after [`ReplayWindow::check`] returned `Ok` and the
    /// frame passed every other check.
    pub fn commit(&mut self, seq: u64) {
        debug_assert!(seq > self.highest);
        let shift = seq - self.highest;
        self.seen = if shift >= WINDOW { 0 } else { self.seen << shift };
        self.seen |= 1;
        self.highest = seq;
    }

    /// Newest accepted sequence (0 if none).
    pub fn highest(&self) -> u64 {
        self.highest
    }
}

#[derive(Debug, Clone, Copy)]
struct Entry {
    sender: SocketAddr,
    window: ReplayWindow,
    last_accept_ns: u64,
}

/// One [`ReplayWindow`] per sender address, in a fixed-size table.
#[derive(Debug, Clone, Default)]
pub struct SenderWindows {
    entries: [Option<Entry>; MAX_SENDERS],
}

impl SenderWindows {
    /// An empty table.
    pub fn new() -> Self {
        Self::default()
    }

    /// Would `seq` from `sender` be accepted? An unknown sender's first frame always is.
    pub fn check(&self, sender: SocketAddr, seq: u64) -> Result<(), DropReason> {
        match self.find(sender) {
            Some(i) => self.entries[i].as_ref().map_or(Ok(()), |e| e.window.check(seq)),
            None => ReplayWindow::default().check(seq),
        }
    }

    /// Record `seq` from `sender` as accepted at `now_ns`, evicting the longest-silent sender
    /// if the table is full.
    pub fn commit(&mut self, sender: SocketAddr, seq: u64, now_ns: u64) {
        let i = self.find(sender).unwrap_or_else(|| self.free_or_oldest());
        let entry = self.entries[i].get_or_insert(Entry {
            sender,
            window: ReplayWindow::default(),
            last_accept_ns: now_ns,
        });
        if entry.sender != sender {
            *entry = Entry {
                sender,
                window: ReplayWindow::default(),
                last_accept_ns: now_ns,
            };
        }
        entry.window.commit(seq);
        entry.last_accept_ns = now_ns;
    }

    /// Senders currently tracked.
    pub fn len(&self) -> usize {
        self.entries.iter().flatten().count()
    }

    /// Whether no sender is tracked.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn find(&self, sender: SocketAddr) -> Option<usize> {
        self.entries.iter().position(|e| e.is_some_and(|e| e.sender == sender))
    }

    fn free_or_oldest(&self) -> usize {
        self.entries.iter().position(Option::is_none).unwrap_or_else(|| {
            (0..MAX_SENDERS)
                .min_by_key(|&i| self.entries[i].map_or(0, |e| e.last_accept_ns))
                .unwrap_or(0)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_clock_rejects_before_start_expired_and_future() {
        let c = FrameClock::new(1_000_000, 500);
        assert_eq!(c.check(1_000_100, 1_000_200), Ok(()));
        assert_eq!(c.check(999_900, 1_000_000), Err(DropReason::BeforeStart));
        assert_eq!(c.check(1_000_000, 1_000_600), Err(DropReason::Expired));
        assert_eq!(c.check(1_000_000, 1_000_500), Ok(()), "exactly max_offset behind");
        assert_eq!(c.check(1_001_101, 1_000_600), Err(DropReason::FromFuture));
        assert_eq!(FrameClock::disabled().check(1, u64::MAX), Ok(()));
        assert_eq!(FrameClock::disabled().check(u64::MAX, 0), Ok(()));
    }

    #[test]
    fn window_tells_replayed_from_out_of_order() {
        let mut w = ReplayWindow::default();
        assert_eq!(w.check(0), Err(DropReason::Replayed), "sequence 0 is never valid");
        w.commit(10);
        w.commit(12);
        assert_eq!(w.check(12), Err(DropReason::Replayed));
        assert_eq!(w.check(10), Err(DropReason::Replayed));
        assert_eq!(w.check(11), Err(DropReason::OutOfOrder));
        assert_eq!(w.check(13), Ok(()));
        w.commit(12 + 2 * WINDOW);
        assert_eq!(w.check(12 + WINDOW), Err(DropReason::Replayed), "outside the window");
        assert_eq!(
            w.check(12 + WINDOW + 5),
            Err(DropReason::OutOfOrder),
            "a big jump clears the bitmap"
        );
    }

    #[test]
    fn full_table_evicts_the_longest_silent_sender() {
        let mut t = SenderWindows::new();
        let addr = |p| SocketAddr::from(([127, 0, 0, 1], p));
        for p in 0..MAX_SENDERS as u16 {
            t.commit(addr(p), 5, 100 + p as u64);
        }
        assert_eq!(t.len(), MAX_SENDERS);
        t.commit(addr(0), 6, 1_000); // sender 0 speaks again; sender 1 is now the oldest
        t.commit(addr(99), 1, 2_000);
        assert_eq!(t.len(), MAX_SENDERS);
        assert_eq!(t.check(addr(0), 6), Err(DropReason::Replayed), "sender 0 kept");
        assert_eq!(t.check(addr(1), 5), Ok(()), "sender 1 evicted (forgotten)");
        assert_eq!(t.check(addr(99), 1), Err(DropReason::Replayed));
    }
}
