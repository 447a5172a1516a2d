//! Why a received message was dropped, how often, and a log that cannot flood.
//!
//! Every receive path counts each drop under exactly one [`DropReason`] and logs it through
//! `tracing` at most once per reason per second (with the number suppressed since the last
//! line), so a peer spraying garbage at 1 kHz costs a counter increment, not a log storm.
//! Counting and the rate limit use fixed arrays: recording a drop never allocates.

use crate::messages::ValidationError;

/// Minimum interval between two log lines of the same reason.
pub const LOG_INTERVAL_NS: u64 = 1_000_000_000;

/// The reason a frame or sample never reached the caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(usize)]
pub enum DropReason {
    /// Datagram longer than the largest frame ([`crate::frame::MAX_FRAME_LEN`]).
    Oversized,
    /// Shorter than the frame header, or shorter than header + payload (+ tag).
    Truncated,
    /// First four bytes are not [`crate::frame::MAGIC`].
    BadMagic,
    /// Protocol version this build does not speak.
    BadVersion,
    /// Unknown flag or non-zero reserved header byte.
    BadFlags,
    /// Unknown message type, or not the type this subscriber receives.
    BadType,
    /// Payload length field is not this type's encoded length, or bytes follow the frame.
    BadLength,
    /// A key is configured but the frame carries no tag.
    MissingTag,
    /// No key is configured but the frame carries a tag (the two ends disagree on config).
    UnexpectedTag,
    /// HMAC-SHA256 tag does not verify: tampered, forged or wrong key.
    BadTag,
    /// Sequence already accepted from this sender, or older than the replay window.
    Replayed,
    /// Sequence older than the newest accepted but never seen: reordered by the network.
    /// Dropped because a "latest value" must never go backwards.
    OutOfOrder,
    /// Authenticated, but its sequence (the sender's wall-clock µs) is from before this
    /// subscriber started: a frame captured before a restart and replayed after it.
    BeforeStart,
    /// Authenticated, but its sequence is older than the receiver's wall clock minus
    /// `udp.max_clock_offset_ms`: a delayed or replayed frame, or a sender whose clock lags.
    Expired,
    /// Authenticated, but its sequence is ahead of the receiver's wall clock by more than
    /// `udp.max_clock_offset_ms`: a sender whose clock leads (accepting it would lock out
    /// every later genuine frame until the clocks meet).
    FromFuture,
    /// Not verified: this receive call's HMAC budget was spent (a flood of frames with a
    /// well-formed header). Read from the socket and counted, never hashed.
    OverBudget,
    /// Never read: the kernel dropped it because the socket's receive buffer was full
    /// (`SO_RXQ_OVFL`; a flood faster than the subscriber reads).
    SocketOverflow,
    /// Payload bytes are not a message of the type.
    Undecodable,
    /// The message decoded but [`crate::Message::validate`] rejected it (NaN, range, code).
    Invalid,
}

impl DropReason {
    /// Every reason, in counter order.
    pub const ALL: [DropReason; 19] = [
        DropReason::Oversized,
        DropReason::Truncated,
        DropReason::BadMagic,
        DropReason::BadVersion,
        DropReason::BadFlags,
        DropReason::BadType,
        DropReason::BadLength,
        DropReason::MissingTag,
        DropReason::UnexpectedTag,
        DropReason::BadTag,
        DropReason::Replayed,
        DropReason::OutOfOrder,
        DropReason::BeforeStart,
        DropReason::Expired,
        DropReason::FromFuture,
        DropReason::OverBudget,
        DropReason::SocketOverflow,
        DropReason::Undecodable,
        DropReason::Invalid,
    ];

    /// snake_case name, as logged.
    pub const fn name(self) -> &'static str {
        match self {
            DropReason::Oversized => "oversized",
            DropReason::Truncated => "truncated",
            DropReason::BadMagic => "bad_magic",
            DropReason::BadVersion => "bad_version",
            DropReason::BadFlags => "bad_flags",
            DropReason::BadType => "bad_type",
            DropReason::BadLength => "bad_length",
            DropReason::MissingTag => "missing_tag",
            DropReason::UnexpectedTag => "unexpected_tag",
            DropReason::BadTag => "bad_tag",
            DropReason::Replayed => "replayed",
            DropReason::OutOfOrder => "out_of_order",
            DropReason::BeforeStart => "before_start",
            DropReason::Expired => "expired",
            DropReason::FromFuture => "from_future",
            DropReason::OverBudget => "over_budget",
            DropReason::SocketOverflow => "socket_overflow",
            DropReason::Undecodable => "undecodable",
            DropReason::Invalid => "invalid",
        }
    }
}

const N: usize = DropReason::ALL.len();

/// Per-reason drop counters with a once-per-second log per reason.
#[derive(Debug, Clone)]
pub struct DropCounters {
    /// What is dropping (service name), for the log line.
    source: &'static str,
    counts: [u64; N],
    /// Count at the last log line, per reason, to report how many were suppressed.
    logged_counts: [u64; N],
    /// Time of the last log line per reason; `None` = never logged.
    last_log_ns: [Option<u64>; N],
}

impl DropCounters {
    /// Counters for `source` (e.g. the service name; `&'static` so logging never formats it).
    pub fn new(source: &'static str) -> Self {
        DropCounters {
            source,
            counts: [0; N],
            logged_counts: [0; N],
            last_log_ns: [None; N],
        }
    }

    /// Count `n` drops of one reason at once (what the kernel reports in bulk); logged like
    /// [`DropCounters::record`].
    pub fn record_many(&mut self, reason: DropReason, n: u64, now_ns: u64) {
        if n == 0 {
            return;
        }
        self.counts[reason as usize] += n - 1;
        self.record(reason, None, now_ns);
    }

    /// Count one drop at `now_ns` and log it unless this reason was logged less than
    /// [`LOG_INTERVAL_NS`] ago. `detail` is the validation failure for [`DropReason::Invalid`].
    pub fn record(&mut self, reason: DropReason, detail: Option<ValidationError>, now_ns: u64) {
        let i = reason as usize;
        self.counts[i] += 1;
        let due = match self.last_log_ns[i] {
            None => true,
            Some(t) => now_ns.saturating_sub(t) >= LOG_INTERVAL_NS,
        };
        if due {
            let suppressed = self.counts[i] - self.logged_counts[i] - 1;
            self.last_log_ns[i] = Some(now_ns);
            self.logged_counts[i] = self.counts[i];
            let (field, rule) = detail.map_or(("", ""), |e| (e.field, e.rule));
            tracing::warn!(
                source = self.source,
                reason = reason.name(),
                total = self.counts[i],
                suppressed,
                field,
                rule,
                "dropped message"
            );
        }
    }

    /// Drops counted for `reason`.
    pub fn count(&self, reason: DropReason) -> u64 {
        self.counts[reason as usize]
    }

    /// Drops counted for all reasons.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// Log lines emitted so far for `reason` would be `count - suppressed`; exposed as the
    /// time of the last one, for tests of the rate limit.
    pub fn last_logged_ns(&self, reason: DropReason) -> Option<u64> {
        self.last_log_ns[reason as usize]
    }

    /// `(reason, count)` for every reason with a non-zero count.
    pub fn nonzero(&self) -> impl Iterator<Item = (DropReason, u64)> + '_ {
        DropReason::ALL
            .iter()
            .map(|r| (*r, self.count(*r)))
            .filter(|(_, c)| *c > 0)
    }
}
