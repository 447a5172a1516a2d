//! The one clock every message timestamp is taken from.
//!
//! `CLOCK_MONOTONIC` never jumps (unlike wall time) and is shared by every process on one
//! machine, so a timestamp written by the publisher can be compared with `monotonic_ns()` in
//! the subscriber. It is *not* shared between machines: across the UDP bridge the receiving
//! bridge restamps messages on arrival (see `docs/transport.md`).

/// Nanoseconds of `CLOCK_MONOTONIC`. A vDSO call: no syscall, no allocation, never blocks.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0);
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// Nanoseconds of wall time since the Unix epoch. Used only to seed UDP frame sequence
/// numbers so that a restarted publisher starts above everything it sent before.
pub fn realtime_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}
