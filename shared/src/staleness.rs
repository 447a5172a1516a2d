//! Is the newest sample young enough to act on?
//!
//! The daemon keeps the last good value of every input and asks, each tick, how old it is.
//! Age is `now − stamp` on `CLOCK_MONOTONIC`. A stamp *ahead* of now by more than
//! [`FUTURE_TOLERANCE_NS`] cannot come from this machine's clock — a corrupted or forged stamp,
//! or a message restamped on another machine — and is never fresh: otherwise a future stamp
//! would keep a dead input "fresh" for as long as it lies.

/// How far a stamp may be ahead of `now` and still count as age 0: covers the few ns between a
/// publisher stamping and a subscriber on another core reading its clock.
pub const FUTURE_TOLERANCE_NS: u64 = 1_000_000;

/// A configured maximum age.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AgeLimit {
    limit_ns: u64,
}

/// Verdict of [`AgeLimit::check`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Freshness {
    /// Within the limit; the age in ns.
    Fresh(u64),
    /// Older than the limit; the age in ns.
    Stale(u64),
    /// Stamped more than [`FUTURE_TOLERANCE_NS`] ahead of now; by how much, in ns.
    FromFuture(u64),
    /// Nothing received yet.
    Never,
}

impl Freshness {
    /// Whether the sample may be used.
    pub fn is_fresh(self) -> bool {
        matches!(self, Freshness::Fresh(_))
    }
}

impl AgeLimit {
    /// A limit of `ms` milliseconds.
    pub const fn from_ms(ms: u64) -> Self {
        AgeLimit {
            limit_ns: ms * 1_000_000,
        }
    }

    /// A limit of `ns` nanoseconds.
    pub const fn from_ns(ns: u64) -> Self {
        AgeLimit { limit_ns: ns }
    }

    /// The limit, ns.
    pub const fn limit_ns(self) -> u64 {
        self.limit_ns
    }

    /// Age of a sample stamped `stamp_ns` (or `None` if nothing was received) at `now_ns`.
    pub fn check(self, stamp_ns: Option<u64>, now_ns: u64) -> Freshness {
        let Some(stamp) = stamp_ns else {
            return Freshness::Never;
        };
        if stamp > now_ns {
            let ahead = stamp - now_ns;
            return if ahead > FUTURE_TOLERANCE_NS {
                Freshness::FromFuture(ahead)
            } else {
                Freshness::Fresh(0)
            };
        }
        let age = now_ns - stamp;
        if age <= self.limit_ns {
            Freshness::Fresh(age)
        } else {
            Freshness::Stale(age)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn age_limit_separates_fresh_stale_future_and_never() {
        let limit = AgeLimit::from_ms(10);
        let now = 1_000_000_000;
        assert_eq!(limit.check(None, now), Freshness::Never);
        assert_eq!(limit.check(Some(now - 10_000_000), now), Freshness::Fresh(10_000_000));
        assert_eq!(limit.check(Some(now - 10_000_001), now), Freshness::Stale(10_000_001));
        assert_eq!(limit.check(Some(now + 500), now), Freshness::Fresh(0));
        assert_eq!(
            limit.check(Some(now + FUTURE_TOLERANCE_NS + 1), now),
            Freshness::FromFuture(FUTURE_TOLERANCE_NS + 1)
        );
        assert!(!limit.check(Some(now + 2 * FUTURE_TOLERANCE_NS), now).is_fresh());
    }
}

/// The newest valid sample of an input, with the time it counts from.
///
/// Both subscribers keep one of these; the daemon asks [`Latest::fresh`] each tick and falls
/// back to its defined reaction (freeze the trocar, hold) when it returns `None`.
#[derive(Debug, Clone, Copy)]
pub struct Latest<T> {
    value: Option<T>,
    stamp_ns: u64,
    limit: AgeLimit,
}

impl<T> Latest<T> {
    /// Empty, with the given age limit.
    pub fn new(limit: AgeLimit) -> Self {
        Latest {
            value: None,
            stamp_ns: 0,
            limit,
        }
    }

    /// Replace the value; its age counts from `stamp_ns` (`CLOCK_MONOTONIC` of this machine).
    pub fn store(&mut self, value: T, stamp_ns: u64) {
        self.value = Some(value);
        self.stamp_ns = stamp_ns;
    }

    /// The newest value, however old.
    pub fn get(&self) -> Option<&T> {
        self.value.as_ref()
    }

    /// When the newest value's age counts from, if there is one.
    pub fn stamp_ns(&self) -> Option<u64> {
        self.value.as_ref().map(|_| self.stamp_ns)
    }

    /// The newest value's age against the limit at `now_ns`.
    pub fn freshness(&self, now_ns: u64) -> Freshness {
        self.limit.check(self.stamp_ns(), now_ns)
    }

    /// The newest value only if it is fresh at `now_ns`.
    pub fn fresh(&self, now_ns: u64) -> Option<&T> {
        if self.freshness(now_ns).is_fresh() {
            self.value.as_ref()
        } else {
            None
        }
    }

    /// The configured limit.
    pub fn limit(&self) -> AgeLimit {
        self.limit
    }
}
