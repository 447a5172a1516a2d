//! The safety supervisor: every fault becomes a typed [`SafetyEvent`] with a named
//! [`Reaction`], and the torque that leaves the daemon is always finite, within the URDF effort
//! limits, rate-limited (≈ 1 Nm/ms, like libfranka) and blended on every hand-over.
//!
//! | reason | reaction |
//! |---|---|
//! | torque above the effort limit / rate above the limit | `Clamp` (saturate, log) |
//! | trocar estimate older than `trocar.max_age_ms` or lost | `FreezeTrocar` (last good value) |
//! | trocar older than `trocar.stop_age_ms` | `SafeStop` |
//! | master older than `operator.master_max_age_ms` | `HoldPose` (X_d frozen) |
//! | joint position near a limit (also at start-up), joint velocity limit | `SafeStop` |
//! | tracking error, RCM error above limit (teleop) | `SafeStop` |
//! | NaN/Inf in the robot state, an input or the controller's output | `SafeStop` with zero torque |
//! | FRI quality below OK, drives off | `GravityCompHold` |
//! | lost / duplicate / late packets, rejected datagrams | `Warn` |
//! | silence longer than `robot.comm_timeout_ms` (on our clock, or as a gap in the KRC's sequence) | `SafeStop` |
//! | operator `stop` command | `SafeStop` |
//!
//! `SafeStop` holds the pose with a joint PD (or, if the state is not finite, commands zero
//! additional torque: the KRC's gravity compensation holds the arm); `GravityCompHold` commands
//! zero. Both latch `Mode::SafeStop` until an operator command.

use serde::Serialize;
use trocar_controllers::interface::Joints;

/// Why an event was raised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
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
    MasterStale,
    NonFiniteState,
    NonFiniteInput,
    NonFiniteOutput,
    FriQualityLow,
    DrivesOff,
    PacketLost,
    PacketDuplicate,
    PacketLate,
    DatagramRejected,
    CommunicationTimeout,
    OperatorStop,
    RegistrationRefused,
}

/// The defined reaction to an event.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Reaction {
    /// Log only.
    Warn,
    /// Saturate the torque.
    Clamp,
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

/// One supervisor event (Copy: it travels through the log ring).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SafetyEvent {
    pub time_s: f64,
    pub reason: Reason,
    pub reaction: Reaction,
    /// The offending value and its limit (units of the check; 0 when not applicable).
    pub value: f64,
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

/// Limits the torque stage enforces.
#[derive(Clone, Copy, Debug)]
pub struct TorqueLimits {
    /// |τ_i| ≤ effort_i.
    pub effort: Joints,
    /// |Δτ_i| per tick.
    pub step: f64,
    /// Blend duration in ticks.
    pub blend_ticks: u32,
}

/// The last stage before the wire: NaN guard, hand-over blend, rate limit, clamp.
#[derive(Clone, Debug)]
pub struct TorqueShaper {
    pub limits: TorqueLimits,
    last: Joints,
    blend_from: Joints,
    blend_left: u32,
    /// Peak |τ| sent and peak |Δτ| per tick, for metrics.
    pub peak_abs: f64,
    pub peak_step: f64,
}

/// What the shaper did to one torque.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Shaped {
    pub clamped_joint: Option<usize>,
    pub rate_limited_joint: Option<usize>,
    pub non_finite: bool,
}

impl TorqueShaper {
    pub fn new(limits: TorqueLimits) -> Self {
        Self {
            limits,
            last: Joints::zeros(),
            blend_from: Joints::zeros(),
            blend_left: 0,
            peak_abs: 0.0,
            peak_step: 0.0,
        }
    }

    /// Start a ramped hand-over from the torque last sent to whatever comes next.
    pub fn hand_over(&mut self) {
        self.blend_from = self.last;
        self.blend_left = self.limits.blend_ticks;
    }

    pub fn blending(&self) -> bool {
        self.blend_left > 0
    }

    /// Not commanding (monitor mode, drives off): the KRC applies nothing of ours, so the next
    /// commanded torque ramps up from zero.
    pub fn idle(&mut self) {
        self.last = Joints::zeros();
        self.blend_left = 0;
    }

    pub fn last(&self) -> Joints {
        self.last
    }

    /// Shape `target` into the torque to send. Never returns a non-finite or over-limit value.
    pub fn shape(&mut self, target: &Joints) -> (Joints, Shaped) {
        let mut info = Shaped::default();
        let mut tau = *target;
        if tau.iter().any(|x| !x.is_finite()) {
            info.non_finite = true;
            tau = Joints::zeros();
        }
        if self.blend_left > 0 {
            let alpha = 1.0 - f64::from(self.blend_left) / f64::from(self.limits.blend_ticks + 1);
            // Smoothstep: zero slope at both ends, so the blend itself adds no torque-rate kink.
            let s = alpha * alpha * (3.0 - 2.0 * alpha);
            tau = self.blend_from * (1.0 - s) + tau * s;
            self.blend_left -= 1;
        }
        for i in 0..7 {
            let step = tau[i] - self.last[i];
            if step.abs() > self.limits.step {
                tau[i] = self.last[i] + self.limits.step.copysign(step);
                info.rate_limited_joint.get_or_insert(i);
            }
            let e = self.limits.effort[i];
            if tau[i].abs() > e {
                tau[i] = tau[i].clamp(-e, e);
                info.clamped_joint.get_or_insert(i);
            }
            self.peak_step = self.peak_step.max((tau[i] - self.last[i]).abs());
            self.peak_abs = self.peak_abs.max(tau[i].abs());
        }
        self.last = tau;
        (tau, info)
    }
}

/// One black-box entry: the compact state of one cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct CycleRecord {
    pub time_s: f64,
    pub mode: u32,
    pub safety: u32,
    pub q: [f64; 7],
    pub qd: [f64; 7],
    /// Controller output τ_cmd before shaping, and the torque sent.
    pub tau_cmd: [f64; 7],
    pub tau_sent: [f64; 7],
    pub tau_measured: [f64; 7],
    pub tip_m: [f64; 3],
    pub tip_desired_m: [f64; 3],
    pub trocar_m: [f64; 3],
    pub tip_error_m: f64,
    pub rcm_error_m: f64,
    pub swivel_rad: f64,
    /// CLOCK_MONOTONIC at the tick's start (aligns the log with other processes).
    pub mono_ns: u64,
    /// Distance from the tip to the followed vision path (m; NaN without one).
    pub path_deviation_m: f64,
}

/// The last N cycles, dumped on every safety stop (libfranka's "last N states" with a reflex).
/// The ring and the snapshot are allocated once; the RT loop only copies.
#[derive(Clone, Debug)]
pub struct BlackBox {
    ring: Box<[CycleRecord]>,
    head: usize,
    filled: usize,
    snapshot: Box<[CycleRecord]>,
    snapshot_len: usize,
    /// Next snapshot entry to hand to the log ring.
    drain_at: usize,
    /// Dumps started.
    pub dumps: u32,
}

impl BlackBox {
    pub fn new(cycles: usize) -> Self {
        Self {
            ring: vec![CycleRecord::default(); cycles].into_boxed_slice(),
            head: 0,
            filled: 0,
            snapshot: vec![CycleRecord::default(); cycles].into_boxed_slice(),
            snapshot_len: 0,
            drain_at: 0,
            dumps: 0,
        }
    }

    pub fn push(&mut self, r: &CycleRecord) {
        self.ring[self.head] = *r;
        self.head = (self.head + 1) % self.ring.len();
        self.filled = (self.filled + 1).min(self.ring.len());
    }

    /// Freeze the ring (oldest first) for dumping; a dump in progress is replaced.
    pub fn trigger(&mut self) {
        let n = self.ring.len();
        let start = (self.head + n - self.filled) % n;
        for k in 0..self.filled {
            self.snapshot[k] = self.ring[(start + k) % n];
        }
        self.snapshot_len = self.filled;
        self.drain_at = 0;
        self.dumps += 1;
    }

    /// Up to `max` frozen records to hand on this tick (spreads a dump over many ticks so the
    /// bounded log ring is not flooded in one). Returns (dump number, records, is_last).
    pub fn drain(&mut self, max: usize) -> Option<(u32, &[CycleRecord], bool)> {
        if self.drain_at >= self.snapshot_len {
            return None;
        }
        let end = (self.drain_at + max).min(self.snapshot_len);
        let slice = &self.snapshot[self.drain_at..end];
        self.drain_at = end;
        Some((self.dumps, slice, end == self.snapshot_len))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shaper() -> TorqueShaper {
        TorqueShaper::new(TorqueLimits {
            effort: Joints::from_element(10.0),
            step: 1.0,
            blend_ticks: 100,
        })
    }

    #[test]
    fn shaper_never_emits_non_finite_over_limit_or_fast_torque() {
        let mut s = shaper();
        let mut prev = Joints::zeros();
        for k in 0..200 {
            let target = match k % 4 {
                0 => Joints::from_element(f64::NAN),
                1 => Joints::from_element(1e6),
                2 => Joints::from_element(-1e6),
                _ => Joints::from_element(f64::INFINITY),
            };
            let (tau, _) = s.shape(&target);
            assert!(tau.iter().all(|x| x.is_finite() && x.abs() <= 10.0));
            assert!((tau - prev).amax() <= 1.0 + 1e-12);
            prev = tau;
        }
    }

    #[test]
    fn hand_over_blends_without_a_jump() {
        let mut s = shaper();
        for _ in 0..20 {
            s.shape(&Joints::from_element(5.0));
        }
        s.hand_over();
        let (first, _) = s.shape(&Joints::from_element(-5.0));
        assert!((first[0] - 5.0).abs() < 0.01, "first blended torque {first}");
    }

    #[test]
    fn black_box_dumps_the_last_cycles_oldest_first() {
        let mut b = BlackBox::new(4);
        for k in 0..10 {
            b.push(&CycleRecord {
                time_s: f64::from(k),
                ..CycleRecord::default()
            });
        }
        b.trigger();
        let (_, first, last) = b.drain(3).unwrap();
        assert_eq!(first.iter().map(|r| r.time_s).collect::<Vec<_>>(), vec![6.0, 7.0, 8.0]);
        assert!(!last);
        let (_, rest, last) = b.drain(3).unwrap();
        assert_eq!(rest[0].time_s, 9.0);
        assert!(last);
        assert!(b.drain(3).is_none());
    }
}
