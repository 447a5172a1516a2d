//! The control daemon receives inside its 1 ms tick, so after setup the receive path must not
//! allocate: iceoryx2 latest-value receive, and UDP receive + decode + HMAC verify + replay
//! check + validate into the subscriber's fixed buffer — including the drop path for bad
//! datagrams. A counting global allocator (this file only) counts every allocation made on
//! the test thread while "armed".

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::net::UdpSocket;
use std::time::{Duration, Instant};

use common::*;
use trocar_shared::clock::monotonic_ns;
use trocar_shared::drops::DropReason;
use trocar_shared::{Config, Subscriber, Transport, TrocarEstimate};

struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn note() {
    // `try_with`: the allocator also runs during thread teardown.
    let _ = ARMED.try_with(|armed| {
        if armed.get() {
            let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        }
    });
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Receive `want` new samples with allocation counting armed; returns (allocations, received).
fn count_allocations_while_receiving(sub: &mut Subscriber<TrocarEstimate>, want: u32) -> (u64, u32) {
    let deadline = Instant::now() + TIMEOUT;
    let mut received = 0;
    ALLOCATIONS.with(|n| n.set(0));
    ARMED.with(|a| a.set(true));
    while received < want && Instant::now() < deadline {
        if let Ok(Some(_)) = sub.receive() {
            received += 1;
        }
        // The tick's staleness check is part of the receive path too.
        let _ = sub.latest().fresh(monotonic_ns());
        std::thread::sleep(Duration::from_micros(300));
    }
    ARMED.with(|a| a.set(false));
    (ALLOCATIONS.with(|n| n.get()), received)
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
    ARMED.with(|a| a.set(true));
    let v = std::hint::black_box(vec![1u8; 10]);
    ARMED.with(|a| a.set(false));
    assert!(
        ALLOCATIONS.with(|n| n.get()) >= 1,
        "the allocator must count, or the tests below prove nothing"
    );
    drop(v);
}

#[test]
fn iceoryx2_latest_value_receive_allocates_nothing() {
    let toml = format!("[iceoryx2]\nservice_prefix = \"{}\"\n", unique_prefix("noalloc_iox"));
    let path = write_config("noalloc_iox", "t.toml", &toml);
    let transport = Transport::new(&Config::load(path.as_ref()).unwrap()).unwrap();
    let mut sub = transport.subscriber::<TrocarEstimate>().unwrap();
    let _child = start_publisher(&path, None);
    warm_up(&mut sub);
    let (allocations, received) = count_allocations_while_receiving(&mut sub, 100);
    assert_eq!(received, 100);
    assert_eq!(allocations, 0, "iceoryx2 receive allocated");
}

#[test]
fn udp_receive_decode_verify_and_drop_allocate_nothing() {
    let test = "noalloc_udp";
    let toml = format!("transport = \"udp\"\n[udp]\nkey_file = \"{}\"\n", write_key(test));
    let path = write_config(test, "t.toml", &toml);
    let transport = Transport::new(&Config::load(path.as_ref()).unwrap())
        .unwrap()
        .with_udp_port(trocar_shared::MessageKind::TrocarEstimate, 0);
    let mut sub = transport.subscriber::<TrocarEstimate>().unwrap();
    let Subscriber::Udp(udp) = &sub else { unreachable!() };
    let addr = udp.local_addr();
    let _child = start_publisher(&path, Some(addr.port()));
    warm_up(&mut sub);

    // Garbage waiting in the socket: the drop path (counting, rate-limited log) runs armed too.
    let junk = UdpSocket::bind("127.0.0.1:0").unwrap();
    for i in 0..20u8 {
        junk.send_to(&[i; 100], addr).unwrap();
    }
    let (allocations, received) = count_allocations_while_receiving(&mut sub, 100);
    assert_eq!(received, 100);
    assert_eq!(allocations, 0, "UDP receive allocated");
    assert!(
        sub.drops().count(DropReason::BadMagic) >= 20,
        "the junk went through the drop path"
    );
}
