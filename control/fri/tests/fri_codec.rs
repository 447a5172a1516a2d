//! FRI codec: every field at the byte offset of the reference table, exact sizes, round trips,
//! refusal of wrong sizes and ids, and the remote's answer rules.

// Packets are built field by field on purpose: each line marks one field of the reference table.
#![allow(clippy::field_reassign_with_default)]

use proptest::prelude::*;
use trocar_fri::codec::*;
use trocar_fri::remote::{CommandAuthority, FriRemote, JointHold, MAX_HOLD_STIFFNESS};

fn f32_at(buf: &[u8], off: usize) -> f32 {
    f32::from_le_bytes(buf[off..off + 4].try_into().unwrap())
}
fn u16_at(buf: &[u8], off: usize) -> u16 {
    u16::from_le_bytes(buf[off..off + 2].try_into().unwrap())
}
fn u32_at(buf: &[u8], off: usize) -> u32 {
    u32::from_le_bytes(buf[off..off + 4].try_into().unwrap())
}

/// A measurement whose every field holds a distinct value, so each offset check is meaningful.
fn marked_msr() -> MsrPacket {
    let mut m = MsrPacket::default();
    m.head = Header {
        send_seq: 0x1111,
        refl_seq: 0x2222,
        packet_size: MSR_SIZE as u16,
        datagram_id: MSR_ID,
    };
    for i in 0..16 {
        m.krl.real[i] = 100.0 + i as f32;
        m.krl.int[i] = -1000 - i as i32;
    }
    m.krl.bools = 0xA5A5;
    m.krl.fill = 0x5A5A;
    m.intf = InterfaceState {
        timestamp: 12.5,
        state: 2,
        quality: 3,
        desired_msr_sample_time: 0.001,
        desired_cmd_sample_time: 0.002,
        safety_limits: 1.0,
        stat: InterfaceStatistics {
            answer_rate: 0.99,
            latency: 0.0003,
            jitter: 0.00001,
            miss_rate: 0.01,
            miss_counter: 77,
        },
    };
    m.robot = FriRobotState {
        power: 0x7F,
        control: 3,
        error: 0,
        warning: 9,
        temperature: [30.0, 31.0, 32.0, 33.0, 34.0, 35.0, 36.0],
    };
    let d = &mut m.data;
    let fill = |v: &mut [f32], base: f32| v.iter_mut().enumerate().for_each(|(i, x)| *x = base + i as f32 * 0.01);
    fill(&mut d.msr_jnt_pos, 1.0);
    fill(&mut d.msr_cart_pos, 2.0);
    fill(&mut d.cmd_jnt_pos, 3.0);
    fill(&mut d.cmd_jnt_pos_fri_offset, 4.0);
    fill(&mut d.cmd_cart_pos, 5.0);
    fill(&mut d.cmd_cart_pos_fri_offset, 6.0);
    fill(&mut d.msr_jnt_trq, 7.0);
    fill(&mut d.est_ext_jnt_trq, 8.0);
    fill(&mut d.est_ext_tcp_ft, 9.0);
    fill(&mut d.jacobian, 10.0);
    fill(&mut d.mass_matrix, 11.0);
    fill(&mut d.gravity, 12.0);
    m
}

#[test]
fn measurement_fields_sit_at_the_reference_offsets() {
    let m = marked_msr();
    let mut buf = [0u8; MSR_SIZE];
    m.encode(&mut buf);
    assert_eq!(u16_at(&buf, 0), 0x1111);
    assert_eq!(u16_at(&buf, 2), 0x2222);
    assert_eq!(u16_at(&buf, 4), 916);
    assert_eq!(u16_at(&buf, 6), 0x2006);
    assert_eq!(f32_at(&buf, 8), 100.0);
    assert_eq!(f32_at(&buf, 8 + 15 * 4), 115.0);
    assert_eq!(u32_at(&buf, 72) as i32, -1000);
    assert_eq!(u32_at(&buf, 72 + 15 * 4) as i32, -1015);
    assert_eq!(u16_at(&buf, 136), 0xA5A5);
    assert_eq!(u16_at(&buf, 138), 0x5A5A);
    assert_eq!(f32_at(&buf, 140), 12.5);
    assert_eq!(u16_at(&buf, 144), 2);
    assert_eq!(u16_at(&buf, 146), 3);
    assert_eq!(f32_at(&buf, 148), 0.001);
    assert_eq!(f32_at(&buf, 152), 0.002);
    assert_eq!(f32_at(&buf, 156), 1.0);
    assert_eq!(f32_at(&buf, 160), 0.99);
    assert_eq!(f32_at(&buf, 164), 0.0003);
    assert_eq!(f32_at(&buf, 168), 0.00001);
    assert_eq!(f32_at(&buf, 172), 0.01);
    assert_eq!(u32_at(&buf, 176), 77);
    assert_eq!(u16_at(&buf, 180), 0x7F);
    assert_eq!(u16_at(&buf, 182), 3);
    assert_eq!(u16_at(&buf, 184), 0);
    assert_eq!(u16_at(&buf, 186), 9);
    assert_eq!(f32_at(&buf, 188), 30.0);
    assert_eq!(f32_at(&buf, 188 + 24), 36.0);
    // data block: (offset, first value, element count) per field, from the reference table.
    let table: [(usize, f32, usize); 12] = [
        (216, 1.0, 7),
        (244, 2.0, 12),
        (292, 3.0, 7),
        (320, 4.0, 7),
        (348, 5.0, 12),
        (396, 6.0, 12),
        (444, 7.0, 7),
        (472, 8.0, 7),
        (500, 9.0, 6),
        (524, 10.0, 42),
        (692, 11.0, 49),
        (888, 12.0, 7),
    ];
    for (off, base, n) in table {
        assert_eq!(f32_at(&buf, off), base, "first element at {off}");
        assert_eq!(
            f32_at(&buf, off + (n - 1) * 4),
            base + (n - 1) as f32 * 0.01,
            "last element of the field at {off}"
        );
    }
    assert_eq!(888 + 28, MSR_SIZE);
}

#[test]
fn command_fields_sit_at_the_reference_offsets() {
    let mut c = CmdPacket::default();
    c.head = Header {
        send_seq: 7,
        refl_seq: 8,
        packet_size: CMD_SIZE as u16,
        datagram_id: CMD_ID,
    };
    c.krl.bools = 0x0102;
    c.cmd.cmd_flags = flags::TORQUE_RECIPE;
    c.cmd.jnt_pos = [1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6];
    c.cmd.cart_pos[0] = 2.0;
    c.cmd.cart_pos[11] = 2.11;
    c.cmd.add_jnt_trq = [3.0, 3.1, 3.2, 3.3, 3.4, 3.5, 3.6];
    c.cmd.add_tcp_ft[0] = 4.0;
    c.cmd.add_tcp_ft[5] = 4.5;
    c.cmd.jnt_stiffness[0] = 5.0;
    c.cmd.jnt_stiffness[6] = 5.6;
    c.cmd.jnt_damping[0] = 6.0;
    c.cmd.jnt_damping[6] = 6.6;
    c.cmd.cart_stiffness[0] = 7.0;
    c.cmd.cart_stiffness[5] = 7.5;
    c.cmd.cart_damping[0] = 8.0;
    c.cmd.cart_damping[5] = 8.5;
    let mut buf = [0u8; CMD_SIZE];
    c.encode(&mut buf);
    assert_eq!(
        (u16_at(&buf, 0), u16_at(&buf, 2), u16_at(&buf, 4), u16_at(&buf, 6)),
        (7, 8, 376, 0x1005)
    );
    assert_eq!(u16_at(&buf, 136), 0x0102);
    assert_eq!(u32_at(&buf, 140), 0x0015);
    for (off, v) in [
        (144, 1.0),
        (144 + 24, 1.6),
        (172, 2.0),
        (172 + 44, 2.11),
        (220, 3.0),
        (220 + 24, 3.6),
        (248, 4.0),
        (248 + 20, 4.5),
        (272, 5.0),
        (272 + 24, 5.6),
        (300, 6.0),
        (300 + 24, 6.6),
        (328, 7.0),
        (328 + 20, 7.5),
        (352, 8.0),
        (352 + 20, 8.5),
    ] {
        assert_eq!(f32_at(&buf, off), v as f32, "offset {off}");
    }
    assert_eq!(352 + 24, CMD_SIZE);
}

#[test]
fn byte_order_check_value_reads_as_pi() {
    assert_eq!(BYTE_ORDER_CHECK.to_le_bytes(), [0xDB, 0x0F, 0x49, 0x40]);
    assert!((f32::from_bits(BYTE_ORDER_CHECK) - std::f32::consts::PI).abs() < 1e-7);
    // The codec writes floats in that byte order.
    let mut m = MsrPacket::default();
    m.head = Header {
        packet_size: MSR_SIZE as u16,
        datagram_id: MSR_ID,
        ..Header::default()
    };
    m.data.msr_jnt_pos[0] = std::f32::consts::PI;
    let mut buf = [0u8; MSR_SIZE];
    m.encode(&mut buf);
    assert_eq!(&buf[216..220], &[0xDB, 0x0F, 0x49, 0x40]);
}

#[test]
fn round_trips_are_exact() {
    let m = marked_msr();
    let mut buf = [0u8; MSR_SIZE];
    m.encode(&mut buf);
    assert_eq!(MsrPacket::decode(&buf).unwrap(), m);
}

#[test]
fn wrong_sizes_ids_and_packet_sizes_are_refused() {
    let mut buf = [0u8; MSR_SIZE];
    marked_msr().encode(&mut buf);
    assert_eq!(
        MsrPacket::decode(&buf[..915]),
        Err(FriDecodeError::WrongSize {
            kind: "MSR",
            expected: 916,
            found: 915
        })
    );
    let mut longer = buf.to_vec();
    longer.push(0);
    assert!(matches!(
        MsrPacket::decode(&longer),
        Err(FriDecodeError::WrongSize { found: 917, .. })
    ));
    let mut wrong_id = buf;
    wrong_id[6..8].copy_from_slice(&CMD_ID.to_le_bytes());
    assert_eq!(
        MsrPacket::decode(&wrong_id),
        Err(FriDecodeError::WrongId {
            kind: "MSR",
            expected: MSR_ID,
            found: CMD_ID
        })
    );
    let mut wrong_size_field = buf;
    wrong_size_field[4..6].copy_from_slice(&376u16.to_le_bytes());
    assert!(matches!(
        MsrPacket::decode(&wrong_size_field),
        Err(FriDecodeError::WrongPacketSize { found: 376, .. })
    ));
    // A measurement is not a command and vice versa.
    assert!(matches!(
        CmdPacket::decode(&buf),
        Err(FriDecodeError::WrongSize { kind: "CMD", .. })
    ));
    let text = MsrPacket::decode(&wrong_id).unwrap_err().to_string();
    assert!(text.contains("byte 6") && text.contains("0x1005"), "{text}");
}

proptest! {
    #[test]
    fn decoder_never_panics_on_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..1200)) {
        let _ = MsrPacket::decode(&bytes);
        let _ = CmdPacket::decode(&bytes);
    }

    #[test]
    fn command_round_trip(flags_value in any::<u32>(), seq in any::<u16>(), trq in proptest::array::uniform7(-200.0f32..200.0)) {
        let mut c = CmdPacket::default();
        c.head = Header { send_seq: seq, refl_seq: seq.wrapping_add(3), packet_size: CMD_SIZE as u16, datagram_id: CMD_ID };
        c.cmd.cmd_flags = flags_value;
        c.cmd.add_jnt_trq = trq;
        let mut buf = [0u8; CMD_SIZE];
        c.encode(&mut buf);
        prop_assert_eq!(CmdPacket::decode(&buf).unwrap(), c);
    }
}

fn msr_in(state: FriState, power: u16, quality: FriQuality) -> MsrPacket {
    let mut m = marked_msr();
    m.intf.state = state.to_wire();
    m.intf.quality = quality.to_wire();
    m.robot.power = power;
    m
}

#[test]
fn monitor_mode_mirrors_the_krc_command_with_torque_recipe_flags() {
    let mut remote = FriRemote::new();
    let m = msr_in(FriState::Monitor, 0x7F, FriQuality::Perfect);
    let c = remote.answer(&m, &[5.0; 7]);
    assert_eq!(FriRemote::authority(&m), CommandAuthority::Mirror);
    for i in 0..7 {
        assert_eq!(
            c.cmd.jnt_pos[i],
            m.data.cmd_jnt_pos[i] + m.data.cmd_jnt_pos_fri_offset[i]
        );
        assert_eq!(c.cmd.add_jnt_trq[i], 0.0, "no torque outside command mode");
        assert_eq!(c.cmd.jnt_stiffness[i], 0.0);
    }
    assert_eq!(c.cmd.cmd_flags, flags::JNTPOS | flags::JNTSTIFF | flags::JNTTRQ);
}

#[test]
fn command_mode_sends_the_torque_recipe_and_mirrors_sequence_counters() {
    let mut remote = FriRemote::new();
    let mut m = msr_in(FriState::Command, 0x7F, FriQuality::Ok);
    let tau = [1.0, -2.0, 3.0, -4.0, 5.0, -6.0, 7.0];
    let c1 = remote.answer(&m, &tau);
    assert_eq!(c1.head.refl_seq, m.head.send_seq);
    assert_eq!((c1.head.packet_size, c1.head.datagram_id), (376, 0x1005));
    assert_eq!(c1.cmd.jnt_pos, m.data.msr_jnt_pos);
    assert_eq!(c1.cmd.add_jnt_trq, tau.map(|t| t as f32));
    m.head.send_seq = m.head.send_seq.wrapping_add(1);
    let c2 = remote.answer(&m, &tau);
    assert_eq!(c2.head.send_seq, c1.head.send_seq.wrapping_add(1));
    // Non-finite torque never reaches the wire.
    let c3 = remote.answer(&m, &[f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert!(c3.cmd.add_jnt_trq.iter().all(|t| *t == 0.0));
    // Drives off or unacceptable quality: mirror.
    assert_eq!(
        FriRemote::authority(&msr_in(FriState::Command, 0, FriQuality::Perfect)),
        CommandAuthority::Mirror
    );
    assert_eq!(
        FriRemote::authority(&msr_in(FriState::Command, 0x7F, FriQuality::Unacceptable)),
        CommandAuthority::Mirror
    );
}

#[test]
fn link_stats_count_gaps_duplicates_and_wrap() {
    let mut remote = FriRemote::new();
    let mut m = marked_msr();
    for seq in [65533u16, 65534, 65535, 0, 3, 3, 4] {
        m.head.send_seq = seq;
        remote.observe(&m);
    }
    assert_eq!(remote.stats.received, 7);
    assert_eq!(remote.stats.lost, 2, "1 and 2 missing after the wrap");
    assert_eq!(remote.stats.duplicates, 1);
    assert_eq!(remote.stats.krc_miss_counter, 77);
}

#[test]
fn a_measurement_whose_sequence_goes_backwards_is_regressed_and_changes_nothing() {
    use trocar_fri::remote::SequenceStep;
    let mut remote = FriRemote::new();
    let mut m = marked_msr();
    let mut steps = Vec::new();
    for seq in [100u16, 101, 90, 102, 102, 65535] {
        m.head.send_seq = seq;
        steps.push(remote.observe(&m));
    }
    assert_eq!(
        steps,
        [
            SequenceStep::First,
            SequenceStep::Advanced { lost: 0 },
            SequenceStep::Regressed,
            // 90 did not become the reference: 102 follows 101.
            SequenceStep::Advanced { lost: 0 },
            SequenceStep::Duplicate,
            // 65535 is 103 steps behind 102 (mod 2^16): backwards.
            SequenceStep::Regressed,
        ]
    );
    assert_eq!(remote.stats.regressed, 2);
    assert_eq!(remote.stats.lost, 0);
}

#[test]
fn an_undefined_quality_never_allows_commanding() {
    for wire in [4u16, 7, 0xFFFF] {
        assert!(!FriQuality::is_defined(wire));
        assert_eq!(FriQuality::from_wire(wire), FriQuality::Unacceptable);
        let mut m = msr_in(FriState::Command, 0x7F, FriQuality::Perfect);
        m.intf.quality = wire;
        assert_eq!(FriRemote::authority(&m), CommandAuthority::Mirror, "quality {wire}");
    }
}

#[test]
fn a_nan_joint_position_from_the_wire_is_never_echoed() {
    let mut remote = FriRemote::new();
    let good = msr_in(FriState::Command, 0x7F, FriQuality::Perfect);
    let first = remote.answer(&good, &[1.0; 7]);
    assert!(first.cmd.add_jnt_trq.iter().all(|t| *t == 1.0));
    let mut bad = good;
    bad.data.msr_jnt_pos[3] = f32::NAN;
    let cmd = remote.answer(&bad, &[1.0; 7]);
    assert!(cmd.cmd.jnt_pos.iter().all(|x| x.is_finite()), "{:?}", cmd.cmd.jnt_pos);
    assert_eq!(cmd.cmd.jnt_pos, first.cmd.jnt_pos, "the last finite set point goes out");
    // The torque is the supervisor's (already ramping on a NaN state): passed on, no step.
    assert!(cmd.cmd.add_jnt_trq.iter().all(|t| *t == 1.0));
    let nan_torque = remote.answer(&good, &[f64::NAN; 7]);
    assert!(
        nan_torque.cmd.add_jnt_trq.iter().all(|t| *t == 0.0),
        "a non-finite torque is never sent"
    );
}

#[test]
fn a_joint_hold_goes_out_in_command_mode_only_finite_and_within_the_krl_range() {
    let mut remote = FriRemote::new();
    let command = msr_in(FriState::Command, 0x7F, FriQuality::Perfect);
    let hold = JointHold {
        position: [0.1, 0.2, 0.3, -1.0, 0.5, 0.6, 0.7],
        stiffness: [500.0, 500.0, 500.0, 500.0, 500.0, 9_000.0, -1.0],
    };
    let c = remote.answer_holding(&command, &[1.0; 7], Some(&hold));
    assert_eq!(c.cmd.jnt_pos, hold.position.map(|x| x as f32));
    assert_eq!(c.cmd.jnt_stiffness[..5], [500.0; 5]);
    assert_eq!(
        c.cmd.jnt_stiffness[5], MAX_HOLD_STIFFNESS as f32,
        "clamped to the KRL range"
    );
    assert_eq!(c.cmd.jnt_stiffness[6], 0.0, "never negative");
    assert_eq!(c.cmd.add_jnt_trq, [1.0; 7], "the torque goes with it");
    assert_eq!(
        c.cmd.cmd_flags,
        flags::TORQUE_RECIPE,
        "the same recipe: flags change only in monitor"
    );
    // In monitor mode the KRC is mirrored, hold or not.
    let monitor = msr_in(FriState::Monitor, 0x7F, FriQuality::Perfect);
    let m = remote.answer_holding(&monitor, &[1.0; 7], Some(&hold));
    assert_eq!(m.cmd.jnt_stiffness, [0.0; 7]);
    // A hold with a NaN is not sent at all: the plain torque recipe goes out.
    let mut bad = hold;
    bad.position[3] = f64::NAN;
    let n = remote.answer_holding(&command, &[1.0; 7], Some(&bad));
    assert_eq!(
        (n.cmd.jnt_pos, n.cmd.jnt_stiffness),
        (command.data.msr_jnt_pos, [0.0; 7])
    );
}
