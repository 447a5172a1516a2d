//! The control daemon receives inside its 1 ms tick, so after setup the receive path must not
//! allocate: iceoryx2 latest-value receive, and UDP receive + decode + HMAC verify + wall-clock
//! and replay checks + validate into the subscriber's fixed buffer — including every drop path a
//! flood or a replay takes (bad magic, bad tag, HMAC budget spent, before start, expired) and the
//! shared-budget variant. The counting global allocator is the workspace's
//! (`control/test-support/counting_alloc.rs`), counting per thread.

mod common;
#[path = "../../control/test-support/counting_alloc.rs"]
mod counting_alloc;

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use common::*;
use counting_alloc::{allocations, assert_counter_sees_allocations};
use trocar_shared::clock::{monotonic_ns, realtime_us};
use trocar_shared::config::load_key;
use trocar_shared::drops::DropReason;
use trocar_shared::frame::{FrameCodec, HEADER_LEN, MAX_FRAME_LEN};
use trocar_shared::messages::encode;
use trocar_shared::sample::Example;
use trocar_shared::udp::VerifyBudget;
use trocar_shared::{Config, Message, MessageKind, Subscriber, Transport, TrocarEstimate};

/// Receive `want` new samples, counting this thread's allocations; returns (allocations,
/// received). `shared` passes one [`VerifyBudget`] per call, as a tick shares it over its ports.
fn count_allocations_while_receiving(sub: &mut Subscriber<TrocarEstimate>, want: u32, shared: bool) -> (usize, u32) {
    let deadline = Instant::now() + TIMEOUT;
    let mut received = 0;
    let before = allocations();
    while received < want && Instant::now() < deadline {
        let got = if shared {
            let mut budget = VerifyBudget::new(16);
            sub.receive_within(&mut budget)
        } else {
            sub.receive()
        };
        if let Ok(Some(_)) = got {
            received += 1;
        }
        // The tick's staleness check is part of the receive path too.
        let _ = sub.latest().fresh(monotonic_ns());
        std::thread::sleep(Duration::from_micros(300));
    }
    (allocations() - before, received)
}

fn start_publisher(path: &str, port: Option<u16>) -> Peer {
    let mut a = args(&["--config", path, "--message", "trocar_estimate"]);
    if let Some(port) = port {
        a.extend(args(&["--udp-port", &port.to_string()]));
    }
    a.extend(args(&["publish", "--rate-hz", "1000"]));
    let child = Peer::spawn(PROBE, &a);
    child.ready();
    child
}

fn warm_up(sub: &mut Subscriber<TrocarEstimate>) {
    poll_until("first sample", || sub.receive().unwrap().copied());
}

#[test]
fn the_counting_allocator_sees_allocations() {
    assert_counter_sees_allocations();
}

#[test]
fn iceoryx2_latest_value_receive_allocates_nothing() {
    let toml = format!("[iceoryx2]\nservice_prefix = \"{}\"\n", unique_prefix("noalloc_iox"));
    let path = write_config("noalloc_iox", "t.toml", &toml);
    let transport = Transport::new(&Config::load(path.as_ref()).unwrap()).unwrap();
    let mut sub = transport.subscriber::<TrocarEstimate>().unwrap();
    let _child = start_publisher(&path, None);
    warm_up(&mut sub);
    let (allocated, received) = count_allocations_while_receiving(&mut sub, 100, false);
    assert_eq!(received, 100);
    assert_eq!(allocated, 0, "iceoryx2 receive allocated");
}

/// Receive with counting on until `done` says the drops arrived (nothing genuine is sent).
fn count_allocations_until(
    sub: &mut Subscriber<TrocarEstimate>,
    shared: bool,
    done: impl Fn(&Subscriber<TrocarEstimate>) -> bool,
) -> usize {
    let deadline = Instant::now() + TIMEOUT;
    let before = allocations();
    while !done(sub) {
        assert!(Instant::now() < deadline, "the attack frames never arrived");
        if shared {
            let mut budget = VerifyBudget::new(16);
            assert!(sub.receive_within(&mut budget).unwrap().is_none());
        } else {
            assert!(sub.receive().unwrap().is_none());
        }
        let _ = sub.latest().fresh(monotonic_ns());
        std::thread::sleep(Duration::from_micros(300));
    }
    allocations() - before
}

#[test]
fn udp_receive_decode_verify_and_drop_allocate_nothing() {
    let test = "noalloc_udp";
    // A wide clock window so that the frame from before the start is counted as such however
    // long the test took to get there (the expired one is 100 s old).
    let toml = format!(
        "transport = \"udp\"\n[udp]\nkey_file = \"{}\"\nmax_clock_offset_ms = 60000\n",
        write_key(test)
    );
    let path = write_config(test, "t.toml", &toml);
    let transport = Transport::new(&Config::load(path.as_ref()).unwrap())
        .unwrap()
        .with_udp_port(trocar_shared::MessageKind::TrocarEstimate, 0);
    let mut sub = transport.subscriber::<TrocarEstimate>().unwrap();
    let Subscriber::Udp(udp) = &mut sub else { unreachable!() };
    // A small bucket, so that the burst below overruns it within one call.
    udp.set_verify_rate(8, 8);
    let addr = udp.local_addr();
    let started_us = udp.accepts_from_us();
    let key = load_key(write_key(test).as_ref()).unwrap();
    let codec = FrameCodec::for_message(&key, MessageKind::TrocarEstimate).unwrap();
    let sealed = |seq: u64, scramble: bool| {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let msg = TrocarEstimate::example(9).stamped(1, monotonic_ns());
        let n = encode(&msg, &mut buf[HEADER_LEN..]).unwrap();
        let len = codec.seal(MessageKind::TrocarEstimate, seq, 1, n, &mut buf);
        if scramble {
            buf[len - 1] ^= 1;
        }
        buf[..len].to_vec()
    };
    let attacker = UdpSocket::bind("127.0.0.1:0").unwrap();

    // 1. The drop paths, before any genuine sender exists: garbage, a bad-tag burst beyond the
    //    HMAC budget, then (newest, so within the budget) a genuine frame from before the
    //    subscriber started and an expired one — all queued when the counted receive runs.
    for (round, shared) in [false, true].into_iter().enumerate() {
        for i in 0..20u8 {
            attacker.send_to(&[i; 100], addr).unwrap();
        }
        for _ in 0..40 {
            attacker.send_to(&sealed(realtime_us(), true), addr).unwrap();
        }
        attacker.send_to(&sealed(started_us - 1, false), addr).unwrap();
        attacker
            .send_to(&sealed(realtime_us() - 100_000_000, false), addr)
            .unwrap();
        let want = round as u64 + 1;
        let allocated = count_allocations_until(&mut sub, shared, |s| {
            s.drops().count(DropReason::Expired) >= want
                && s.drops().count(DropReason::BeforeStart) >= want
                && s.drops().count(DropReason::BadMagic) >= 20 * want
                && s.drops().count(DropReason::BadTag) + s.drops().count(DropReason::OverBudget) >= 40 * want
        });
        assert_eq!(allocated, 0, "UDP drop paths allocated (shared budget: {shared})");
    }
    let d = sub.drops();
    assert!(d.count(DropReason::BadTag) >= 1, "bad tags were verified");
    assert!(
        d.count(DropReason::OverBudget) >= 1,
        "the budget ran out: {:?}",
        d.nonzero().collect::<Vec<_>>()
    );

    // 2. The accept path: a genuine 1 kHz publisher.
    let _child = start_publisher(&path, Some(addr.port()));
    warm_up(&mut sub);
    for shared in [false, true] {
        let (allocated, received) = count_allocations_while_receiving(&mut sub, 100, shared);
        assert_eq!(received, 100);
        assert_eq!(allocated, 0, "UDP receive allocated (shared budget: {shared})");
    }
}
