//! Replay protection for UDP frames: a sliding window over 64-bit sequence numbers, per sender.
//!
//! The window is the IPsec anti-replay window (RFC 4303 §3.4.3): `highest` is the newest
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
//! it is full the sender silent for longest is evicted. A publisher seeds its sequence from
//! wall-clock microseconds (`crate::udp`), so a restarted publisher — new source port or
//! not — starts above everything it sent before and is accepted at once.

use std::net::SocketAddr;

use crate::drops::DropReason;

/// Width of the window in sequence numbers.
pub const WINDOW: u64 = 64;

/// Senders tracked at once per subscriber.
pub const MAX_SENDERS: usize = 8;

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
