//! The loop's clock: absolute-deadline sleeps on `CLOCK_MONOTONIC` for the in-process simulator
//! (the FRI backend is clocked by the KRC's packets instead, see `robot.rs`).
//!
//! Absolute deadlines (`clock_nanosleep(TIMER_ABSTIME)`) do not drift: a late wake-up shortens
//! the next sleep instead of shifting every later tick, which relative `sleep(period)` would do.

use crate::clock::monotonic_ns;

/// Periodic absolute-deadline timer.
#[derive(Clone, Debug)]
pub struct DeadlineClock {
    period_ns: u64,
    next_ns: u64,
}

impl DeadlineClock {
    /// First deadline one period from now.
    pub fn new(period_ns: u64) -> Self {
        Self {
            period_ns,
            next_ns: monotonic_ns() + period_ns,
        }
    }

    /// Tick period (ns), e.g. 1 000 000 for the 1 kHz control loop.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Sleep until the next deadline and advance it by one period. Returns how late the
    /// wake-up was (ns ≥ 0: the wake-up jitter). If a whole period was overrun the deadline
    /// is moved to now (missed ticks are not replayed in a burst) and the lateness reported.
    pub fn wait(&mut self) -> u64 {
        sleep_until(self.next_ns);
        let now = monotonic_ns();
        let late = now.saturating_sub(self.next_ns);
        self.next_ns += self.period_ns;
        if now >= self.next_ns {
            self.next_ns = now + self.period_ns;
        }
        late
    }

    /// The deadline of the tick in progress (end of its period).
    pub fn deadline_ns(&self) -> u64 {
        self.next_ns
    }
}

/// `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, t)`, retried on EINTR.
pub fn sleep_until(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; a null `rem` is allowed with TIMER_ABSTIME.
        let rc =
            unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if rc != libc::EINTR {
            break;
        }
    }
}
