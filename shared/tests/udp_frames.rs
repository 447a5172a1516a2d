//! The UDP receive pipeline against hand-made bad frames (each header field wrong in turn,
//! truncated, tampered, replayed …) with the expected drop reason for each, and property tests
//! that random or mutated bytes never panic and are never accepted.

use std::net::SocketAddr;

use proptest::prelude::*;
use trocar_shared::drops::DropReason;
use trocar_shared::frame::{FrameCodec, FLAG_TAGGED, HEADER_LEN, MAX_FRAME_LEN};
use trocar_shared::messages::{encode, encoded_len};
use trocar_shared::replay::FrameClock;
use trocar_shared::sample::Example;
use trocar_shared::udp::{FrameFilter, Now, VerifyBudget};
use trocar_shared::{Message, MessageKind, TrocarEstimate};

const KEY: [u8; 32] = *b"0123456789abcdef0123456789abcdef";
const OTHER_KEY: [u8; 32] = *b"fedcba9876543210fedcba9876543210";

/// The tests of the frame checks run with the wall-clock rules off (their sequences are small
/// numbers); `wall_clock_*` tests below turn them on.
const NOW: Now = Now {
    monotonic_ns: 0,
    wall_us: 0,
};

fn filter_for(codec: FrameCodec) -> FrameFilter<TrocarEstimate> {
    FrameFilter::new(codec, FrameClock::disabled())
}

fn sender(port: u16) -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], port))
}

/// A correctly sealed frame of `msg` with frame sequence `seq`.
fn frame_of<T: Message>(codec: &FrameCodec, msg: &T, seq: u64) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode(msg, &mut buf[HEADER_LEN..]).unwrap();
    let len = codec.seal(T::KIND, seq, msg.header().stamp_ns, n, &mut buf);
    buf[..len].to_vec()
}

fn estimate(n: u64) -> TrocarEstimate {
    TrocarEstimate::example(n).stamped(n, 1_000 + n)
}

fn keyed() -> FrameCodec {
    FrameCodec::with_key(&KEY).unwrap()
}

fn good() -> Vec<u8> {
    frame_of(&keyed(), &estimate(5), 10)
}

fn with(mut f: Vec<u8>, edit: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    edit(&mut f);
    f
}

/// `(what is wrong, datagram, expected reason)`, each sent to a fresh keyed filter.
fn corpus() -> Vec<(&'static str, Vec<u8>, DropReason)> {
    let payload_len = encoded_len::<TrocarEstimate>();
    let body = HEADER_LEN + payload_len;
    let mut nan = estimate(5);
    nan.position_m[1] = f64::NAN;
    let mut inf = estimate(5);
    inf.velocity_mps[0] = f64::INFINITY;
    let mut far = estimate(5);
    far.position_m[2] = 12.0;
    vec![
        ("empty datagram", vec![], DropReason::Truncated),
        (
            "header cut by one byte",
            good()[..HEADER_LEN - 1].to_vec(),
            DropReason::Truncated,
        ),
        ("header only", good()[..HEADER_LEN].to_vec(), DropReason::Truncated),
        (
            "tag cut by one byte",
            with(good(), |f| {
                f.pop();
            }),
            DropReason::Truncated,
        ),
        ("payload cut", good()[..body - 3].to_vec(), DropReason::Truncated),
        ("one trailing byte", with(good(), |f| f.push(0)), DropReason::BadLength),
        (
            "oversized datagram",
            vec![0u8; MAX_FRAME_LEN + 1],
            DropReason::Oversized,
        ),
        ("wrong magic", with(good(), |f| f[0] = b'X'), DropReason::BadMagic),
        (
            "magic of another protocol",
            with(good(), |f| f[..4].copy_from_slice(b"FRI1")),
            DropReason::BadMagic,
        ),
        ("version 0", with(good(), |f| f[4] = 0), DropReason::BadVersion),
        (
            "version 1 (before issue 19)",
            with(good(), |f| f[4] = 1),
            DropReason::BadVersion,
        ),
        ("version 3", with(good(), |f| f[4] = 3), DropReason::BadVersion),
        ("type 0", with(good(), |f| f[5] = 0), DropReason::BadType),
        ("type 200", with(good(), |f| f[5] = 200), DropReason::BadType),
        (
            "valid type, wrong subscriber",
            with(good(), |f| f[5] = MessageKind::MasterState.code() as u8),
            DropReason::BadType,
        ),
        ("unknown flag", with(good(), |f| f[6] |= 0x80), DropReason::BadFlags),
        ("reserved byte set", with(good(), |f| f[7] = 1), DropReason::BadFlags),
        (
            "payload length + 1",
            with(good(), |f| f[24] = f[24].wrapping_add(1)),
            DropReason::BadLength,
        ),
        (
            "payload length huge",
            with(good(), |f| f[24..28].copy_from_slice(&u32::MAX.to_le_bytes())),
            DropReason::BadLength,
        ),
        (
            "tag flag cleared",
            with(good(), |f| f[6] &= !FLAG_TAGGED),
            DropReason::MissingTag,
        ),
        (
            "untagged frame",
            frame_of(&FrameCodec::unauthenticated(), &estimate(5), 10),
            DropReason::MissingTag,
        ),
        ("tag bit flipped", with(good(), |f| f[body] ^= 1), DropReason::BadTag),
        ("tag zeroed", with(good(), |f| f[body..].fill(0)), DropReason::BadTag),
        (
            "payload byte tampered",
            with(good(), |f| f[HEADER_LEN + 20] ^= 0x40),
            DropReason::BadTag,
        ),
        ("sequence tampered", with(good(), |f| f[8] ^= 1), DropReason::BadTag),
        ("timestamp tampered", with(good(), |f| f[16] ^= 1), DropReason::BadTag),
        (
            "wrong key",
            frame_of(&FrameCodec::with_key(&OTHER_KEY).unwrap(), &estimate(5), 10),
            DropReason::BadTag,
        ),
        (
            "authentic NaN position",
            frame_of(&keyed(), &nan, 10),
            DropReason::Invalid,
        ),
        (
            "authentic infinite velocity",
            frame_of(&keyed(), &inf, 10),
            DropReason::Invalid,
        ),
        (
            "authentic position 12 m away",
            frame_of(&keyed(), &far, 10),
            DropReason::Invalid,
        ),
        (
            "authentic unpublished header",
            frame_of(&keyed(), &TrocarEstimate::example(5), 10),
            DropReason::Invalid,
        ),
        (
            "authentic frame sequence 0",
            frame_of(&keyed(), &estimate(5), 0),
            DropReason::Replayed,
        ),
    ]
}

#[test]
fn hand_made_bad_frames_are_dropped_with_the_expected_reason() {
    let mut accepted = filter_for(keyed());
    assert!(
        accepted.accept(&good(), sender(1), NOW).is_ok(),
        "the unmodified frame is accepted"
    );
    for (what, datagram, expected) in corpus() {
        let mut filter = filter_for(keyed());
        let got = filter.accept(&datagram, sender(1), NOW);
        assert_eq!(got.err(), Some(expected), "{what}");
        assert_eq!(filter.drops().count(expected), 1, "{what}: counted under its reason");
        assert_eq!(filter.drops().total(), 1, "{what}: counted once");
    }
}

#[test]
fn unkeyed_subscriber_drops_tagged_frames_as_unexpected_tag() {
    let mut filter = filter_for(FrameCodec::unauthenticated());
    assert_eq!(
        filter.accept(&good(), sender(1), NOW).err(),
        Some(DropReason::UnexpectedTag)
    );
    let plain = frame_of(&FrameCodec::unauthenticated(), &estimate(5), 10);
    assert!(filter.accept(&plain, sender(1), NOW).is_ok());
}

#[test]
fn replayed_and_out_of_order_frames_are_dropped_whatever_address_they_come_from() {
    let codec = keyed();
    let mut filter = filter_for(codec.clone());
    let at = |seq| frame_of(&codec, &estimate(seq), seq);
    assert!(filter.accept(&at(100), sender(1), NOW).is_ok());
    assert_eq!(
        filter.accept(&at(100), sender(1), NOW).err(),
        Some(DropReason::Replayed),
        "exact replay"
    );
    assert_eq!(
        filter.accept(&at(99), sender(1), NOW).err(),
        Some(DropReason::OutOfOrder),
        "late, never seen"
    );
    assert_eq!(
        filter.accept(&at(20), sender(1), NOW).err(),
        Some(DropReason::Replayed),
        "older than the window"
    );
    assert!(filter.accept(&at(101), sender(1), NOW).is_ok(), "the stream goes on");
    assert_eq!(
        filter.accept(&at(100), sender(2), NOW).err(),
        Some(DropReason::Replayed),
        "with a key, a replay from another address meets the same window"
    );
    let mut open = filter_for(FrameCodec::unauthenticated());
    let plain = |seq| frame_of(&FrameCodec::unauthenticated(), &estimate(seq), seq);
    assert!(open.accept(&plain(100), sender(1), NOW).is_ok());
    assert!(
        open.accept(&plain(100), sender(2), NOW).is_ok(),
        "without a key, each address has its own window"
    );
    // A forged frame with a huge sequence must not advance the window and lock the sender out.
    let forged = with(at(1_000_000), |f| f[HEADER_LEN] ^= 1);
    assert_eq!(filter.accept(&forged, sender(1), NOW).err(), Some(DropReason::BadTag));
    assert!(
        filter.accept(&at(102), sender(1), NOW).is_ok(),
        "forgery did not move the window"
    );
    // An authentic but invalid frame does not advance it either.
    let mut nan = estimate(103);
    nan.position_m[0] = f64::NAN;
    assert_eq!(
        filter.accept(&frame_of(&codec, &nan, 500), sender(1), NOW).err(),
        Some(DropReason::Invalid)
    );
    assert!(filter.accept(&at(103), sender(1), NOW).is_ok());
    assert_eq!(filter.drops().count(DropReason::Replayed), 3);
    assert_eq!(filter.drops().count(DropReason::OutOfOrder), 1);
}

#[test]
fn wall_clock_rules_drop_frames_from_before_the_start_too_old_or_from_the_future() {
    let codec = keyed();
    let start_us = 1_800_000_000_000_000; // 2027, µs since the epoch
    let offset_us = 500_000;
    let mut f = FrameFilter::<TrocarEstimate>::new(codec.clone(), FrameClock::new(start_us, offset_us));
    let at = |seq| frame_of(&codec, &estimate(5), seq);
    let now = |wall_us| Now {
        monotonic_ns: 1,
        wall_us,
    };
    // Captured 100 ms before this subscriber started, replayed 50 ms after: within the clock
    // offset, so only the start rule catches it.
    assert_eq!(
        f.accept(&at(start_us - 100_000), sender(1), now(start_us + 50_000))
            .err(),
        Some(DropReason::BeforeStart)
    );
    assert_eq!(
        f.accept(&at(start_us + 1_000), sender(1), now(start_us + 501_001))
            .err(),
        Some(DropReason::Expired)
    );
    assert_eq!(
        f.accept(&at(start_us + 2_000_000), sender(1), now(start_us + 1_000_000))
            .err(),
        Some(DropReason::FromFuture),
        "a sender 1 s ahead"
    );
    // None of them moved the window: the genuine stream is accepted.
    assert!(f.accept(&at(start_us + 10), sender(1), now(start_us + 20)).is_ok());
    // The tag is checked before the (unauthenticated until then) sequence.
    let forged_old = with(at(start_us - 100_000), |fr| fr[HEADER_LEN + 3] ^= 1);
    assert_eq!(
        f.accept(&forged_old, sender(1), now(start_us + 30)).err(),
        Some(DropReason::BadTag)
    );
    for r in [
        DropReason::BeforeStart,
        DropReason::Expired,
        DropReason::FromFuture,
        DropReason::BadTag,
    ] {
        assert_eq!(f.drops().count(r), 1, "{}", r.name());
    }
}

#[test]
fn a_tag_made_with_another_familys_key_never_verifies() {
    use trocar_shared::Command;
    let (command_key, vision_key) = ([0xc0; 32], [0x51; 32]);
    let mut sub = FrameFilter::<Command>::new(
        FrameCodec::for_message(&command_key, MessageKind::Command).unwrap(),
        FrameClock::disabled(),
    );
    let cmd = Command::example(3).stamped(1, 1);
    // The vision key used as if it were the command key, or derived as the vision messages'.
    for derive_as in [MessageKind::Command, MessageKind::TrocarEstimate, MessageKind::TaskPath] {
        let forger = FrameCodec::for_message(&vision_key, derive_as).unwrap();
        assert_eq!(
            sub.accept(&frame_of(&forger, &cmd, 10), sender(1), NOW).err(),
            Some(DropReason::BadTag)
        );
    }
    // Even the right key, derived for another message type, fails: the tag binds the type.
    let other_type = FrameCodec::for_message(&command_key, MessageKind::Reply).unwrap();
    assert_eq!(
        sub.accept(&frame_of(&other_type, &cmd, 11), sender(1), NOW).err(),
        Some(DropReason::BadTag)
    );
    assert_eq!(sub.drops().count(DropReason::BadTag), 4);
    let genuine = FrameCodec::for_message(&command_key, MessageKind::Command).unwrap();
    assert!(sub.accept(&frame_of(&genuine, &cmd, 12), sender(1), NOW).is_ok());
}

#[test]
fn a_spent_verification_budget_drops_the_rest_unhashed_and_counts_it() {
    let mut f = filter_for(keyed());
    let bad = with(good(), |fr| fr[HEADER_LEN + 1] ^= 1);
    let mut budget = VerifyBudget::new(3);
    for _ in 0..10 {
        let _ = f.accept_within(&bad, sender(1), NOW, &mut budget);
    }
    // Header failures cost no hashing and no budget.
    let mut fresh = VerifyBudget::new(3);
    let _ = f.accept_within(&with(good(), |fr| fr[0] = b'X'), sender(1), NOW, &mut fresh);
    assert_eq!(fresh.used(), 0);
    assert_eq!(f.verifications(), 3);
    assert_eq!(budget.remaining(), 0);
    assert_eq!(f.drops().count(DropReason::BadTag), 3);
    assert_eq!(f.drops().count(DropReason::OverBudget), 7);
    // Without a key nothing is hashed and the budget is not spent.
    let mut plain = filter_for(FrameCodec::unauthenticated());
    let mut none = VerifyBudget::new(0);
    let frame = frame_of(&FrameCodec::unauthenticated(), &estimate(5), 10);
    assert!(plain.accept_within(&frame, sender(1), NOW, &mut none).is_ok());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2_000))]

    #[test]
    fn random_bytes_never_panic_and_are_never_accepted(bytes in proptest::collection::vec(any::<u8>(), 0..1_600)) {
        let mut filter = filter_for(keyed());
        prop_assert!(filter.accept(&bytes, sender(1), NOW).is_err());
        let mut plain = filter_for(FrameCodec::unauthenticated());
        if let Ok((_, msg)) = plain.accept(&bytes, sender(1), NOW) {
            prop_assert!(msg.validate().is_ok());
        }
    }

    #[test]
    fn random_bytes_after_a_valid_header_never_panic(
        tail in proptest::collection::vec(any::<u8>(), 0..1_400),
        kind in 0u8..8,
    ) {
        let mut bytes = good()[..HEADER_LEN].to_vec();
        bytes[5] = kind;
        bytes.extend(tail);
        let mut filter = filter_for(keyed());
        prop_assert!(filter.accept(&bytes, sender(1), NOW).is_err());
    }

    #[test]
    fn any_single_byte_change_to_a_tagged_frame_is_rejected(pos in 0usize..1_000, flip in 1u8..=255) {
        let frame = good();
        let pos = pos % frame.len();
        let tampered = with(frame, |f| f[pos] ^= flip);
        let mut filter = filter_for(keyed());
        prop_assert!(filter.accept(&tampered, sender(1), NOW).is_err());
    }

    #[test]
    fn accepted_sequences_strictly_increase_per_sender(seqs in proptest::collection::vec(0u64..200, 1..100)) {
        let codec = keyed();
        let mut filter = filter_for(codec.clone());
        let mut highest = 0;
        for seq in seqs {
            let accepted = filter.accept(&frame_of(&codec, &estimate(5), seq), sender(1), NOW).is_ok();
            prop_assert_eq!(accepted, seq > highest);
            highest = highest.max(seq);
        }
    }
}
