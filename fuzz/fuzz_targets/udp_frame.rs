//! Fuzz the UDP receive pipeline (frame checks, HMAC, replay window, decode, validate) with
//! arbitrary datagrams. The first byte picks the message type and whether a key is used, so
//! every type's decoder is reached; an unkeyed filter can be driven past the header checks by
//! inputs that start with a valid header. Invariant: never panics, and anything accepted
//! validates and re-encodes to exactly its payload bytes.
#![no_main]

use std::net::SocketAddr;

use libfuzzer_sys::fuzz_target;
use trocar_shared::frame::{FrameCodec, HEADER_LEN};
use trocar_shared::messages::encode;
use trocar_shared::replay::FrameClock;
use trocar_shared::udp::{FrameFilter, Now};
use trocar_shared::{with_message_type, Message, MessageKind};

const KEY: [u8; 32] = *b"fuzz-key-fuzz-key-fuzz-key-fuzz!";

fn check<T: Message>(keyed: bool, datagram: &[u8]) {
    let codec = if keyed {
        FrameCodec::with_key(&KEY).unwrap()
    } else {
        FrameCodec::unauthenticated()
    };
    // Wall-clock rules off: arbitrary sequences must reach decode and validate (the rules
    // themselves are a comparison, unit-tested in `replay.rs`).
    let mut filter = FrameFilter::<T>::new(codec, FrameClock::disabled());
    let now = Now {
        monotonic_ns: 0,
        wall_us: 0,
    };
    let from = SocketAddr::from(([127, 0, 0, 1], 9));
    // Twice: the second time exercises the replay window with a committed sender.
    for _ in 0..2 {
        if let Ok((header, msg)) = filter.accept(datagram, from, now) {
            assert!(msg.validate().is_ok());
            let mut buf = [0u8; trocar_shared::messages::MAX_PAYLOAD_LEN];
            let n = encode(&msg, &mut buf).unwrap();
            assert_eq!(n, header.payload_len);
            assert_eq!(&buf[..n], &datagram[HEADER_LEN..HEADER_LEN + n]);
        }
    }
    assert!(filter.drops().total() >= 1, "the second copy is always dropped");
}

fuzz_target!(|data: &[u8]| {
    let Some((&selector, datagram)) = data.split_first() else {
        return;
    };
    let kind = MessageKind::ALL[(selector as usize >> 1) % MessageKind::ALL.len()];
    let keyed = selector & 1 == 1;
    with_message_type!(kind, T => check::<T>(keyed, datagram));
});
