//! The UDP receive pipeline against hand-made bad frames (each header field wrong in turn,
//! truncated, tampered, replayed …) with the expected drop reason for each, and property tests
//! that random or mutated bytes never panic and are never accepted.

use std::net::SocketAddr;

use proptest::prelude::*;
use trocar_shared::drops::{DropCounters, DropReason, LOG_INTERVAL_NS};
use trocar_shared::frame::{FrameCodec, FLAG_TAGGED, HEADER_LEN, MAX_FRAME_LEN};
use trocar_shared::messages::{encode, encoded_len};
use trocar_shared::sample::Example;
use trocar_shared::udp::FrameFilter;
use trocar_shared::{Message, MessageKind, TrocarEstimate};

const KEY: [u8; 32] = *b"0123456789abcdef0123456789abcdef";
const OTHER_KEY: [u8; 32] = *b"fedcba9876543210fedcba9876543210";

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
        ("version 2", with(good(), |f| f[4] = 2), DropReason::BadVersion),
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
    let mut accepted = FrameFilter::<TrocarEstimate>::new(keyed());
    assert!(
        accepted.accept(&good(), sender(1), 0).is_ok(),
        "the unmodified frame is accepted"
    );
    for (what, datagram, expected) in corpus() {
        let mut filter = FrameFilter::<TrocarEstimate>::new(keyed());
        let got = filter.accept(&datagram, sender(1), 0);
        assert_eq!(got.err(), Some(expected), "{what}");
        assert_eq!(filter.drops().count(expected), 1, "{what}: counted under its reason");
        assert_eq!(filter.drops().total(), 1, "{what}: counted once");
    }
}

#[test]
fn unkeyed_subscriber_drops_tagged_frames_as_unexpected_tag() {
    let mut filter = FrameFilter::<TrocarEstimate>::new(FrameCodec::unauthenticated());
    assert_eq!(
        filter.accept(&good(), sender(1), 0).err(),
        Some(DropReason::UnexpectedTag)
    );
    let plain = frame_of(&FrameCodec::unauthenticated(), &estimate(5), 10);
    assert!(filter.accept(&plain, sender(1), 0).is_ok());
}

#[test]
fn replayed_and_out_of_order_frames_are_dropped_whatever_address_they_come_from() {
    let codec = keyed();
    let mut filter = FrameFilter::<TrocarEstimate>::new(codec.clone());
    let at = |seq| frame_of(&codec, &estimate(seq), seq);
    assert!(filter.accept(&at(100), sender(1), 0).is_ok());
    assert_eq!(
        filter.accept(&at(100), sender(1), 0).err(),
        Some(DropReason::Replayed),
        "exact replay"
    );
    assert_eq!(
        filter.accept(&at(99), sender(1), 0).err(),
        Some(DropReason::OutOfOrder),
        "late, never seen"
    );
    assert_eq!(
        filter.accept(&at(20), sender(1), 0).err(),
        Some(DropReason::Replayed),
        "older than the window"
    );
    assert!(filter.accept(&at(101), sender(1), 0).is_ok(), "the stream goes on");
    assert_eq!(
        filter.accept(&at(100), sender(2), 0).err(),
        Some(DropReason::Replayed),
        "with a key, a replay from another address meets the same window"
    );
    let mut open = FrameFilter::<TrocarEstimate>::new(FrameCodec::unauthenticated());
    let plain = |seq| frame_of(&FrameCodec::unauthenticated(), &estimate(seq), seq);
    assert!(open.accept(&plain(100), sender(1), 0).is_ok());
    assert!(
        open.accept(&plain(100), sender(2), 0).is_ok(),
        "without a key, each address has its own window"
    );
    // A forged frame with a huge sequence must not advance the window and lock the sender out.
    let forged = with(at(1_000_000), |f| f[HEADER_LEN] ^= 1);
    assert_eq!(filter.accept(&forged, sender(1), 0).err(), Some(DropReason::BadTag));
    assert!(
        filter.accept(&at(102), sender(1), 0).is_ok(),
        "forgery did not move the window"
    );
    // An authentic but invalid frame does not advance it either.
    let mut nan = estimate(103);
    nan.position_m[0] = f64::NAN;
    assert_eq!(
        filter.accept(&frame_of(&codec, &nan, 500), sender(1), 0).err(),
        Some(DropReason::Invalid)
    );
    assert!(filter.accept(&at(103), sender(1), 0).is_ok());
    assert_eq!(filter.drops().count(DropReason::Replayed), 3);
    assert_eq!(filter.drops().count(DropReason::OutOfOrder), 1);
}

#[test]
fn drop_log_is_rate_limited_to_once_per_reason_per_second() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;
    use tracing_subscriber::layer::{Context, Layer, SubscriberExt};

    struct CountEvents(Arc<AtomicUsize>);
    impl<S: tracing::Subscriber> Layer<S> for CountEvents {
        fn on_event(&self, _: &tracing::Event<'_>, _: Context<'_, S>) {
            self.0.fetch_add(1, Ordering::Relaxed);
        }
    }
    let lines = Arc::new(AtomicUsize::new(0));
    let subscriber = tracing_subscriber::registry().with(CountEvents(lines.clone()));
    tracing::subscriber::with_default(subscriber, || {
        let mut drops = DropCounters::new("test");
        // 1 kHz of garbage for 2.5 s, two reasons interleaved.
        for ms in 0..2_500u64 {
            drops.record(DropReason::BadMagic, None, ms * 1_000_000);
            drops.record(DropReason::BadTag, None, ms * 1_000_000);
        }
        assert_eq!(drops.count(DropReason::BadMagic), 2_500);
        assert_eq!(drops.last_logged_ns(DropReason::BadMagic), Some(2 * LOG_INTERVAL_NS));
    });
    // t = 0, 1 s, 2 s for each of two reasons.
    assert_eq!(lines.load(Ordering::Relaxed), 6);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2_000))]

    #[test]
    fn random_bytes_never_panic_and_are_never_accepted(bytes in proptest::collection::vec(any::<u8>(), 0..1_600)) {
        let mut filter = FrameFilter::<TrocarEstimate>::new(keyed());
        prop_assert!(filter.accept(&bytes, sender(1), 0).is_err());
        let mut plain = FrameFilter::<TrocarEstimate>::new(FrameCodec::unauthenticated());
        if let Ok((_, msg)) = plain.accept(&bytes, sender(1), 0) {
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
        let mut filter = FrameFilter::<TrocarEstimate>::new(keyed());
        prop_assert!(filter.accept(&bytes, sender(1), 0).is_err());
    }

    #[test]
    fn any_single_byte_change_to_a_tagged_frame_is_rejected(pos in 0usize..1_000, flip in 1u8..=255) {
        let frame = good();
        let pos = pos % frame.len();
        let tampered = with(frame, |f| f[pos] ^= flip);
        let mut filter = FrameFilter::<TrocarEstimate>::new(keyed());
        prop_assert!(filter.accept(&tampered, sender(1), 0).is_err());
    }

    #[test]
    fn accepted_sequences_strictly_increase_per_sender(seqs in proptest::collection::vec(0u64..200, 1..100)) {
        let codec = keyed();
        let mut filter = FrameFilter::<TrocarEstimate>::new(codec.clone());
        let mut highest = 0;
        for seq in seqs {
            let accepted = filter.accept(&frame_of(&codec, &estimate(5), seq), sender(1), 0).is_ok();
            prop_assert_eq!(accepted, seq > highest);
            highest = highest.max(seq);
        }
    }
}
