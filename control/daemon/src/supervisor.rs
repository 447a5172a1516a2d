//! The safety supervisor: every fault becomes a typed [`SafetyEvent`] with a named
//! [`Reaction`]. Which condition raises which reason with which reaction, and how often, is one
//! table — [`Reason::rule`] — and the supervisor itself is a pure function of this tick's
//! [`Findings`] and its own latches: the tick *observes* (fills [`Findings`]), the supervisor
//! *decides* (events and the strongest reaction), the mode machine *acts*.
//!
//! | reason | reaction | raised |
//! |---|---|---|
//! | torque above the effort limit / rate above the limit | `Warn` (the shaper clamps) | at most 1/s |
//! | trocar estimate older than `trocar.max_age_ms` or lost | `FreezeTrocar` (last good value) | on the edge |
//! | trocar older than `trocar.stop_age_ms`, or none at all in teleop | `SafeStop` | on the edge |
//! | a vision estimate refused: its σ, markers or reprojection error (`trocar_quality_low`), or faster / farther than a trocar moves (`trocar_jump`) | `Warn` (not used; the last good one is, then the two rows above) | at most 1/s |
//! | vision on another host without a usable clock offset (`clock_unsynchronised`): its trocar is used as seen, not predicted | `Warn` | on the edge |
//! | X_d asked to move faster than `operator.max_tip_speed_mps` (path or master jump) | `Warn` (X_d slews at the limit) | at most 1/s |
//! | master older than `operator.master_max_age_ms` | `HoldPose` (X_d frozen) | on the edge |
//! | joint position near a limit (also at start-up), joint velocity limit | `SafeStop` | on the edge |
//! | tracking error (teleop, after the hand-over), RCM error above limit (from the first teleop cycle) | `SafeStop` | every tick it holds |
//! | NaN/Inf in the robot state or the controller's output | `GravityCompHold` (zero torque) | on the edge / every tick |
//! | NaN/Inf in an input (trocar) | `SafeStop` | on the edge |
//! | FRI quality below OK (UNACCEPTABLE and undefined values included) while commanding or just after, drives off | `GravityCompHold` | on the edge |
//! | command authority lost: the KRC left command mode with the drives on | `GravityCompHold` | on the edge |
//! | `desiredMsrSampleTime` is not the configured control period | `GravityCompHold` (never commands) | on the edge |
//! | a datagram from an address other than the KRC's; a measurement whose sequence went backwards | `Warn` (dropped, never answered) | at most 1/s |
//! | lost / duplicate / late packets, rejected datagrams | `Warn` | at most 1/s |
//! | silence longer than `robot.comm_timeout_ms` (on our clock, or as a gap in the KRC's sequence) | `SafeStop` | once per stop |
//! | the run's records fail to write (disk full, file too large: `log.mcap`, `events.jsonl`, `cycles.csv`, black boxes, `inputs.bin`) | `Warn` (the arm keeps its mode; teleop is not *entered* while it holds) | on the edge |
//! | operator `stop` command | `SafeStop` | every time |
//! | trocar registration refused | `Warn` | every time |
//!
//! `SafeStop` holds the pose with a joint PD (or, if the state is not finite, commands zero
//! additional torque: the KRC's gravity compensation holds the arm); `GravityCompHold` commands
//! zero. Both latch `Mode::SafeStop` until an operator command.

use serde::{Deserialize, Serialize};
use strum::{EnumCount, IntoEnumIterator};

/// Why an event was raised.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    strum::EnumCount,
    strum::EnumIter,
    strum::IntoStaticStr,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum Reason {
    TorqueLimit,
    TorqueRate,
    JointPositionLimit,
    StartupJointLimit,
    JointVelocityLimit,
    TrackingError,
    RcmError,
    TrocarStale,
    TrocarTimeout,
    TrocarQualityLow,
    TrocarJump,
    ClockUnsynchronised,
    DesiredSpeedLimited,
    MasterStale,
    NonFiniteState,
    NonFiniteInput,
    NonFiniteOutput,
    FriQualityLow,
    DrivesOff,
    CommandAuthorityLost,
    FriSampleTimeMismatch,
    ForeignFriSource,
    FriSequenceRegressed,
    PacketLost,
    PacketDuplicate,
    PacketLate,
    DatagramRejected,
    CommunicationTimeout,
    LogWriteFailed,
    OperatorStop,
    RegistrationRefused,
}

/// The defined reaction to an event.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Reaction {
    /// Log only (torque and rate limits: the shaper saturates every torque anyway).
    Warn,
    /// Use the last good trocar estimate.
    FreezeTrocar,
    /// Freeze the desired tip (master stale).
    HoldPose,
    /// Zero additional torque (KRC gravity compensation), latched stop.
    GravityCompHold,
    /// Joint hold (or zero torque if the state is not finite), latched stop.
    SafeStop,
}

impl Reaction {
    /// Whether the reaction latches `Mode::SafeStop`.
    pub fn stops(self) -> bool {
        matches!(self, Reaction::GravityCompHold | Reaction::SafeStop)
    }
}

/// How often a condition that holds raises its event.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Trigger {
    /// Once when the condition starts; again only after it cleared (or the latches were reset
    /// by leaving a stop).
    Edge,
    /// Once; re-armed only when the latches are reset by leaving a stop (a dead link produces
    /// many gaps: one event per stop episode).
    Latched,
    /// Every tick the condition holds.
    Every,
    /// At most once per second; the event's value is the latest reading.
    Throttled,
}

/// One row of the supervisor's table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rule {
    pub reaction: Reaction,
    pub trigger: Trigger,
}

const fn rule(reaction: Reaction, trigger: Trigger) -> Rule {
    Rule { reaction, trigger }
}

impl Reason {
    /// Number of reasons (derived from the enum; sizes every per-reason table).
    pub const COUNT: usize = <Reason as EnumCount>::COUNT;

    /// The supervisor's table: the reaction and trigger of every reason. A `match`, so a new
    /// reason does not compile until it has its row.
    pub const fn rule(self) -> Rule {
        use Reaction::*;
        use Trigger::*;
        match self {
            Reason::TorqueLimit | Reason::TorqueRate => rule(Warn, Throttled),
            Reason::JointPositionLimit | Reason::StartupJointLimit | Reason::JointVelocityLimit => rule(SafeStop, Edge),
            Reason::TrackingError | Reason::RcmError => rule(SafeStop, Every),
            Reason::TrocarStale => rule(FreezeTrocar, Edge),
            Reason::TrocarTimeout => rule(SafeStop, Edge),
            // Refused estimates are not used: the last good one is, and the stale / timeout
            // rows above take over if nothing good follows.
            Reason::TrocarQualityLow | Reason::TrocarJump => rule(Warn, Throttled),
            // The trocar is still measured, only not predicted: a few tenths of a millimetre
            // of lag, which the RCM controller absorbs. Said once per episode.
            Reason::ClockUnsynchronised => rule(Warn, Edge),
            // The slew limit has already bounded X_d.
            Reason::DesiredSpeedLimited => rule(Warn, Throttled),
            Reason::MasterStale => rule(HoldPose, Edge),
            Reason::NonFiniteState => rule(GravityCompHold, Edge),
            Reason::NonFiniteInput => rule(SafeStop, Edge),
            Reason::NonFiniteOutput => rule(GravityCompHold, Every),
            Reason::FriQualityLow | Reason::DrivesOff | Reason::CommandAuthorityLost => rule(GravityCompHold, Edge),
            Reason::FriSampleTimeMismatch => rule(GravityCompHold, Edge),
            Reason::ForeignFriSource | Reason::FriSequenceRegressed => rule(Warn, Throttled),
            Reason::PacketLost | Reason::PacketDuplicate | Reason::PacketLate | Reason::DatagramRejected => {
                rule(Warn, Throttled)
            }
            Reason::CommunicationTimeout => rule(SafeStop, Latched),
            // Stopping a surgery because its log failed is the greater hazard: warn, keep the
            // mode; the mode machine refuses to enter teleop while it holds.
            Reason::LogWriteFailed => rule(Warn, Edge),
            Reason::OperatorStop => rule(SafeStop, Every),
            Reason::RegistrationRefused => rule(Warn, Every),
        }
    }

    /// The snake_case name (as in `events.jsonl`).
    pub fn name(self) -> &'static str {
        self.into()
    }

    /// Every reason, in declaration order.
    pub fn all() -> impl Iterator<Item = Reason> {
        Reason::iter()
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// A condition seen this tick: the offending value, its limit and the joint (−1: none).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Finding {
    pub value: f64,
    pub limit: f64,
    pub joint: i32,
}

impl Finding {
    pub fn new(value: f64, limit: f64, joint: i32) -> Self {
        Self { value, limit, joint }
    }

    /// A finding without a number (e.g. drives off).
    pub fn flag() -> Self {
        Self::new(0.0, 0.0, -1)
    }
}

/// One reason's slot in [`Findings`].
#[derive(Clone, Copy, Debug, PartialEq)]
enum Slot {
    /// Not evaluated by this pass: its latch stays as it is (a silent cycle says nothing
    /// about the joints; the torque pass nothing about the trocar).
    Unseen,
    /// Evaluated and not holding: an edge latch re-arms.
    Clear,
    /// Holding.
    Active(Finding),
}

/// What one pass of the tick observed, one slot per [`Reason`]. Edge-triggered reasons must
/// be reported every tick they hold (not only when they start): the supervisor's latches find
/// the edge.
#[derive(Clone, Copy, Debug)]
pub struct Findings {
    slots: [Slot; Reason::COUNT],
}

impl Default for Findings {
    fn default() -> Self {
        Self {
            slots: [Slot::Unseen; Reason::COUNT],
        }
    }
}

impl Findings {
    /// `reason` holds with `finding`.
    pub fn set(&mut self, reason: Reason, finding: Finding) {
        self.slots[reason.index()] = Slot::Active(finding);
    }

    /// `reason` was evaluated: it holds with `finding` if `active`, else it is clear.
    pub fn set_if(&mut self, active: bool, reason: Reason, finding: Finding) {
        self.slots[reason.index()] = if active { Slot::Active(finding) } else { Slot::Clear };
    }

    /// A counted condition: `reason` holds when `count` datagrams or packets were affected
    /// this tick, with the count as its value.
    pub fn count(&mut self, reason: Reason, count: u64) {
        self.set_if(count > 0, reason, Finding::new(count as f64, 0.0, -1));
    }

    /// `reason` was evaluated: it holds with the finding if there is one, else it is clear.
    pub fn set_or_clear(&mut self, reason: Reason, finding: Option<Finding>) {
        self.slots[reason.index()] = finding.map_or(Slot::Clear, Slot::Active);
    }

    /// `reason` was evaluated and does not hold.
    pub fn clear(&mut self, reason: Reason) {
        self.slots[reason.index()] = Slot::Clear;
    }

    pub fn get(&self, reason: Reason) -> Option<Finding> {
        match self.slots[reason.index()] {
            Slot::Active(f) => Some(f),
            _ => None,
        }
    }
}

/// One supervisor event (Copy: it travels through the log ring).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SafetyEvent {
    pub time_s: f64,
    pub reason: Reason,
    pub reaction: Reaction,
    /// The offending value and its limit (units of the check; 0 when not applicable). The event
    /// of a non-finite state carries the NaN it saw: `null` in JSON, read back as NaN.
    #[serde(deserialize_with = "trocar_shared::serde_nan::nan_if_null")]
    pub value: f64,
    #[serde(deserialize_with = "trocar_shared::serde_nan::nan_if_null")]
    pub limit: f64,
    /// Joint index, or −1.
    pub joint: i32,
}

/// Fixed-capacity list of this tick's events (no allocation).
#[derive(Clone, Debug, Default)]
pub struct Events {
    items: [Option<SafetyEvent>; 16],
    len: usize,
    /// Events beyond the capacity in this tick.
    pub overflow: u32,
}

impl Events {
    pub fn clear(&mut self) {
        self.len = 0;
        self.overflow = 0;
    }

    pub fn push(&mut self, e: SafetyEvent) {
        if self.len < self.items.len() {
            self.items[self.len] = Some(e);
            self.len += 1;
        } else {
            self.overflow += 1;
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The `k`-th event of this tick (`k < len()`).
    pub fn get(&self, k: usize) -> SafetyEvent {
        self.items[k].expect("k < len")
    }

    pub fn iter(&self) -> impl Iterator<Item = &SafetyEvent> {
        self.items[..self.len].iter().flatten()
    }

    /// The most severe reaction this tick.
    pub fn worst(&self) -> Option<Reaction> {
        self.iter().map(|e| e.reaction).max()
    }
}

/// Edge detector so a persisting condition logs one event when it starts, not one per tick.
#[derive(Clone, Copy, Debug, Default)]
pub struct Latch(bool);

impl Latch {
    /// True on the tick `active` becomes true.
    pub fn rising(&mut self, active: bool) -> bool {
        let rose = active && !self.0;
        self.0 = active;
        rose
    }
}

/// The supervisor's memory: one latch and one throttle clock per reason.
#[derive(Clone, Debug)]
pub struct Supervisor {
    latches: [Latch; Reason::COUNT],
    last_raised_s: [f64; Reason::COUNT],
}

impl Default for Supervisor {
    fn default() -> Self {
        Self {
            latches: [Latch::default(); Reason::COUNT],
            last_raised_s: [f64::NEG_INFINITY; Reason::COUNT],
        }
    }
}

impl Supervisor {
    /// Turn `findings` into events (appended to `events`) by the table. Allocation-free.
    pub fn decide(&mut self, findings: &Findings, time_s: f64, events: &mut Events) {
        for reason in Reason::all() {
            let i = reason.index();
            let slot = findings.slots[i];
            if slot == Slot::Unseen {
                continue;
            }
            let finding = findings.get(reason);
            let rule = reason.rule();
            let raise = match rule.trigger {
                Trigger::Every => finding.is_some(),
                Trigger::Edge => self.latches[i].rising(finding.is_some()),
                Trigger::Latched => finding.is_some() && self.latches[i].rising(true),
                Trigger::Throttled => finding.is_some() && time_s - self.last_raised_s[i] >= 1.0,
            };
            if let (true, Some(f)) = (raise, finding) {
                self.last_raised_s[i] = time_s;
                events.push(SafetyEvent {
                    time_s,
                    reason,
                    reaction: rule.reaction,
                    value: f.value,
                    limit: f.limit,
                    joint: f.joint,
                });
            }
        }
    }

    /// Leaving a stop: every edge is armed again, so a fault that persists is raised again.
    pub fn rearm(&mut self) {
        self.latches = [Latch::default(); Reason::COUNT];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_reason_has_a_row_and_a_unique_name() {
        let names: std::collections::BTreeSet<&str> = Reason::all().map(Reason::name).collect();
        assert_eq!(names.len(), Reason::COUNT);
        // The serde name (events.jsonl) and the table's name agree.
        for r in Reason::all() {
            assert_eq!(serde_json::to_value(r).unwrap(), serde_json::json!(r.name()));
        }
    }

    #[test]
    fn an_edge_reason_raises_once_until_it_clears() {
        let mut s = Supervisor::default();
        let mut f = Findings::default();
        f.set(Reason::DrivesOff, Finding::flag());
        let mut raised = 0;
        for k in 0..5 {
            let mut e = Events::default();
            s.decide(&f, f64::from(k) * 1e-3, &mut e);
            raised += e.iter().count();
        }
        assert_eq!(raised, 1);
        let mut e = Events::default();
        let mut clear = Findings::default();
        clear.clear(Reason::DrivesOff);
        s.decide(&clear, 0.01, &mut e);
        s.decide(&f, 0.011, &mut e);
        assert_eq!(e.iter().count(), 1, "raised again after it cleared");
        assert_eq!(e.worst(), Some(Reaction::GravityCompHold));
    }

    #[test]
    fn a_throttled_reason_raises_at_most_once_per_second_and_every_reason_each_tick() {
        let mut s = Supervisor::default();
        let mut f = Findings::default();
        f.set(Reason::PacketLost, Finding::new(1.0, 0.0, -1));
        f.set(Reason::TrackingError, Finding::new(0.03, 0.02, -1));
        let (mut lost, mut tracking) = (0, 0);
        for k in 0..2500 {
            let mut e = Events::default();
            s.decide(&f, f64::from(k) * 1e-3, &mut e);
            lost += e.iter().filter(|e| e.reason == Reason::PacketLost).count();
            tracking += e.iter().filter(|e| e.reason == Reason::TrackingError).count();
        }
        assert_eq!(lost, 3, "at 0, 1 and 2 s");
        assert_eq!(tracking, 2500);
    }

    #[test]
    fn an_unseen_reason_neither_raises_nor_rearms_and_a_clear_one_rearms() {
        let mut s = Supervisor::default();
        let mut f = Findings::default();
        f.set(Reason::JointPositionLimit, Finding::new(2.9, 2.8, 1));
        let mut e = Events::default();
        s.decide(&f, 0.0, &mut e);
        assert_eq!(e.iter().count(), 1);
        s.decide(&Findings::default(), 0.001, &mut e);
        s.decide(&f, 0.002, &mut e);
        assert_eq!(e.iter().count(), 1, "no second event: the latch was not re-armed");
        let mut clear = Findings::default();
        clear.clear(Reason::JointPositionLimit);
        s.decide(&clear, 0.003, &mut e);
        s.decide(&f, 0.004, &mut e);
        assert_eq!(e.iter().count(), 2, "raised again after it was seen clear");
    }
}
