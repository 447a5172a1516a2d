//! The remote (PC) side of FRI, without sockets: answer every measurement with one command.
//!
//! Rules (reference §1.6–1.9):
//! - header: own `sendSeqCount` + 1 (u16 wrap), `reflSeqCount` = the MSR's `sendSeqCount`,
//!   packetSize 376, datagramId 0x1005;
//! - while the interface is not in command mode or the drives are off, mirror the KRC's command
//!   (jntPos = cmdJntPos + cmdJntPosFriOffset) with zero additional torque, so the switch to
//!   command mode is bumpless; `cmdFlags` can only change in monitor mode, so the torque-recipe
//!   flags are set there already;
//! - in command mode with drives on, the torque recipe: jntPos = msrJntPos, jntStiffness = 0,
//!   addJntTrq = τ, flags JNTPOS | JNTSTIFF | JNTTRQ. The KRC adds its own gravity (and dynamics)
//!   compensation to addJntTrq;
//! - the same recipe with a [`JointHold`] (the daemon's stop): jntPos = the hold's position and
//!   jntStiffness = its stiffness, so the KRC's joint impedance `k (jntPos − q) − D q̇` takes the
//!   arm over while addJntTrq ramps to zero (docs/safety.md, F7).

use super::codec::{flags, CmdPacket, FriQuality, FriState, Header, MsrPacket, CMD_ID, CMD_SIZE, JOINTS};

/// A joint-impedance hold for the KRC to apply on top of the additional torque: the set point and
/// the stiffness (Nm/rad) per joint; the KRC's default normalised damping goes with it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointHold {
    pub position: [f64; JOINTS],
    pub stiffness: [f64; JOINTS],
}

/// Largest stiffness a hold may command (Nm/rad): the KRL range's upper end is 5 000.
pub const MAX_HOLD_STIFFNESS: f64 = 5000.0;

/// What a measurement means for commanding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandAuthority {
    /// Command mode, drives on, quality allows commanding: the torque is applied.
    Torque,
    /// Monitor mode, drives off or quality unacceptable: mirror the KRC.
    Mirror,
}

/// How a measurement's `sendSeqCount` moved against the last one accepted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SequenceStep {
    /// The first measurement.
    First,
    /// Forward by `1 + lost`.
    Advanced { lost: u16 },
    /// The same sequence again (the KRC repeats nothing; a duplicating network or a replay).
    Duplicate,
    /// Backwards (within half the u16 range): an old or forged measurement. Never used.
    Regressed,
}

/// Link statistics seen from the PC side (the KRC's own are in `intf.stat`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkStats {
    pub received: u64,
    /// Measurements missing from the KRC's sequence (gaps in `sendSeqCount`).
    pub lost: u64,
    /// Repeated `sendSeqCount`.
    pub duplicates: u64,
    /// Measurements whose `sendSeqCount` went backwards (dropped, never answered).
    pub regressed: u64,
    /// The KRC's own view: answer rate, latency (s), jitter (s), miss rate, miss counter.
    pub krc_answer_rate: f32,
    pub krc_latency_s: f32,
    pub krc_jitter_s: f32,
    pub krc_miss_rate: f32,
    pub krc_miss_counter: u32,
}

/// PC-side protocol state.
#[derive(Clone, Debug, Default)]
pub struct FriRemote {
    send_seq: u16,
    last_msr_seq: Option<u16>,
    /// The last finite joint position commanded (a NaN from the wire is never echoed).
    last_jnt_pos: Option<[f32; JOINTS]>,
    pub stats: LinkStats,
}

impl FriRemote {
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether `msr` lets us command torque.
    pub fn authority(msr: &MsrPacket) -> CommandAuthority {
        if msr.state() == FriState::Command && msr.drives_on() && msr.quality() > FriQuality::Unacceptable {
            CommandAuthority::Torque
        } else {
            CommandAuthority::Mirror
        }
    }

    /// Account for a received measurement (sequence gaps, duplicates, KRC statistics). A
    /// measurement whose sequence went backwards is counted and leaves the state as it was: the
    /// caller must not use it.
    pub fn observe(&mut self, msr: &MsrPacket) -> SequenceStep {
        let seq = msr.head.send_seq;
        self.stats.received += 1;
        let step = match self.last_msr_seq {
            None => SequenceStep::First,
            Some(last) => match seq.wrapping_sub(last) {
                0 => SequenceStep::Duplicate,
                d if d < 0x8000 => SequenceStep::Advanced { lost: d - 1 },
                _ => SequenceStep::Regressed,
            },
        };
        match step {
            SequenceStep::Duplicate => self.stats.duplicates += 1,
            SequenceStep::Advanced { lost } => self.stats.lost += u64::from(lost),
            SequenceStep::Regressed => {
                self.stats.regressed += 1;
                return step;
            }
            SequenceStep::First => {}
        }
        self.last_msr_seq = Some(seq);
        let s = &msr.intf.stat;
        self.stats.krc_answer_rate = s.answer_rate;
        self.stats.krc_latency_s = s.latency;
        self.stats.krc_jitter_s = s.jitter;
        self.stats.krc_miss_rate = s.miss_rate;
        self.stats.krc_miss_counter = s.miss_counter;
        step
    }

    /// The command answering `msr`. `torque` is the additional joint torque τ (Nm) the controller
    /// wants; it is only sent with [`CommandAuthority::Torque`], otherwise the KRC is mirrored.
    /// Non-finite torques are never sent: the caller's supervisor must have caught them, and a
    /// zero torque (gravity compensation by the KRC) goes out instead.
    pub fn answer(&mut self, msr: &MsrPacket, torque: &[f64; JOINTS]) -> CmdPacket {
        self.answer_holding(msr, torque, None)
    }

    /// [`FriRemote::answer`] with a joint-impedance hold: with [`CommandAuthority::Torque`] the
    /// set point is `hold.position` and the stiffness `hold.stiffness` (clamped to
    /// 0..=[`MAX_HOLD_STIFFNESS`]). A hold with a non-finite value is not sent (stiffness 0, as
    /// without one).
    pub fn answer_holding(&mut self, msr: &MsrPacket, torque: &[f64; JOINTS], hold: Option<&JointHold>) -> CmdPacket {
        self.send_seq = self.send_seq.wrapping_add(1);
        let mut cmd = CmdPacket {
            head: Header {
                send_seq: self.send_seq,
                refl_seq: msr.head.send_seq,
                packet_size: CMD_SIZE as u16,
                datagram_id: CMD_ID,
            },
            ..CmdPacket::default()
        };
        // The KRL side reads our krl block; echo its data so handshakes stay where they are.
        cmd.krl = msr.krl;
        cmd.cmd.cmd_flags = flags::TORQUE_RECIPE;
        let d = &msr.data;
        let jnt_pos = match Self::authority(msr) {
            CommandAuthority::Mirror => std::array::from_fn(|i| d.cmd_jnt_pos[i] + d.cmd_jnt_pos_fri_offset[i]),
            CommandAuthority::Torque => d.msr_jnt_pos,
        };
        // A non-finite position from the wire is never echoed back as a set point: the last
        // finite one goes out instead, with zero additional torque.
        let wire_finite = jnt_pos.iter().all(|x| x.is_finite());
        match (wire_finite, self.last_jnt_pos) {
            (true, _) => {
                cmd.cmd.jnt_pos = jnt_pos;
                self.last_jnt_pos = Some(jnt_pos);
            }
            (false, Some(last)) => cmd.cmd.jnt_pos = last,
            // Nothing finite seen yet: the KRC's own commanded position, where finite.
            (false, None) => {
                for (out, c) in cmd.cmd.jnt_pos.iter_mut().zip(d.cmd_jnt_pos) {
                    *out = if c.is_finite() { c } else { 0.0 };
                }
            }
        }
        if Self::authority(msr) == CommandAuthority::Torque {
            // The caller's torque is already shaped (rate-limited towards its stop reaction on a
            // NaN state): zeroing it here would be a step.
            let finite = torque.iter().all(|t| t.is_finite());
            for (out, t) in cmd.cmd.add_jnt_trq.iter_mut().zip(torque) {
                *out = if finite { *t as f32 } else { 0.0 };
            }
        }
        // Stiffness 0 in both cases: in monitor mode it prepares the bumpless switch to torque.
        cmd.cmd.jnt_stiffness = [0.0; JOINTS];
        let finite = |h: &&JointHold| h.position.iter().chain(&h.stiffness).all(|x| x.is_finite());
        if let (CommandAuthority::Torque, Some(h)) = (Self::authority(msr), hold.filter(finite)) {
            for i in 0..JOINTS {
                cmd.cmd.jnt_pos[i] = h.position[i] as f32;
                cmd.cmd.jnt_stiffness[i] = h.stiffness[i].clamp(0.0, MAX_HOLD_STIFFNESS) as f32;
            }
        }
        cmd
    }
}
