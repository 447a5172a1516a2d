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

/// Nanoseconds of wall time (`CLOCK_REALTIME`) since the Unix epoch; 0 before 1970.
///
/// Wall time is *not* used for ages (it jumps when NTP steps it). The UDP transport uses it
/// for one thing: frame sequence numbers are the sender's wall-clock microseconds, and a
/// receiver accepts a frame only if that time is within `udp.max_clock_offset_ms` of its own
/// wall clock and not before the receiver started (replay protection across restarts, see
/// `crate::replay`). A vDSO call like [`monotonic_ns`]: no syscall, no allocation.
pub fn realtime_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_REALTIME always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
    debug_assert_eq!(rc, 0);
    if ts.tv_sec < 0 {
        return 0;
    }
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// Microseconds of wall time since the Unix epoch ([`realtime_ns`] / 1000).
pub fn realtime_us() -> u64 {
    realtime_ns() / 1_000
}
