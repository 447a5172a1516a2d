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
//!   compensation to addJntTrq.

use super::codec::{flags, CmdPacket, FriQuality, FriState, Header, MsrPacket, CMD_ID, CMD_SIZE, JOINTS};

/// What a measurement means for commanding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandAuthority {
    /// Command mode, drives on, quality allows commanding: the torque is applied.
    Torque,
    /// Monitor mode, drives off or quality unacceptable: mirror the KRC.
    Mirror,
}

/// Link statistics seen from the PC side (the KRC's own are in `intf.stat`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkStats {
    pub received: u64,
    /// Measurements missing from the KRC's sequence (gaps in `sendSeqCount`).
    pub lost: u64,
    /// Repeated `sendSeqCount`.
    pub duplicates: u64,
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

    /// Account for a received measurement (sequence gaps, duplicates, KRC statistics).
    pub fn observe(&mut self, msr: &MsrPacket) {
        let seq = msr.head.send_seq;
        self.stats.received += 1;
        if let Some(last) = self.last_msr_seq {
            let step = seq.wrapping_sub(last);
            if step == 0 {
                self.stats.duplicates += 1;
            } else if step < 0x8000 {
                self.stats.lost += u64::from(step - 1);
            }
        }
        self.last_msr_seq = Some(seq);
        let s = &msr.intf.stat;
        self.stats.krc_answer_rate = s.answer_rate;
        self.stats.krc_latency_s = s.latency;
        self.stats.krc_jitter_s = s.jitter;
        self.stats.krc_miss_rate = s.miss_rate;
        self.stats.krc_miss_counter = s.miss_counter;
    }

    /// The command answering `msr`. `torque` is the additional joint torque τ (Nm) the controller
    /// wants; it is only sent with [`CommandAuthority::Torque`], otherwise the KRC is mirrored.
    /// Non-finite torques are never sent: the caller's supervisor must have caught them, and a
    /// zero torque (gravity compensation by the KRC) goes out instead.
    pub fn answer(&mut self, msr: &MsrPacket, torque: &[f64; JOINTS]) -> CmdPacket {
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
        match Self::authority(msr) {
            CommandAuthority::Mirror => {
                for i in 0..JOINTS {
                    cmd.cmd.jnt_pos[i] = d.cmd_jnt_pos[i] + d.cmd_jnt_pos_fri_offset[i];
                }
            }
            CommandAuthority::Torque => {
                let finite = torque.iter().all(|t| t.is_finite());
                cmd.cmd.jnt_pos = d.msr_jnt_pos;
                for (out, t) in cmd.cmd.add_jnt_trq.iter_mut().zip(torque) {
                    *out = if finite { *t as f32 } else { 0.0 };
                }
            }
        }
        // Stiffness 0 in both cases: in monitor mode it prepares the bumpless switch to torque.
        cmd.cmd.jnt_stiffness = [0.0; JOINTS];
        cmd
    }
}
