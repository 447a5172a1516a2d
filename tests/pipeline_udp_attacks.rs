//! (d) Forged and replayed UDP datagrams never move the trocar. The pipeline runs over UDP with
//! HMAC; vision's trocar estimates pass through a relay in this test (a man in the middle on
//! 127.0.0.1), which forwards every genuine frame and keeps copies. Mid-run it injects, among
//! the genuine traffic: replays of frames captured seconds earlier (the trocar was elsewhere in
//! its breathing cycle then), frames signed with a wrong key and frames without a tag (both
//! claiming a trocar 5 cm away), and genuine frames with one payload byte flipped. The daemon
//! must drop every one under its reason, and its trocar must stay on the true one throughout.

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, AtomicU16, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use trocar_pipeline::harness::*;
use trocar_shared::{EstimateStatus, TrocarEstimate};

const EACH: usize = 100;

/// Forwards datagrams from its port to `target` (0: not yet known) and keeps a copy of each.
struct Relay {
    captured: Arc<Mutex<Vec<Vec<u8>>>>,
    forwarded: Arc<AtomicUsize>,
    target: Arc<AtomicU16>,
    stop: Arc<AtomicBool>,
    port: u16,
}

impl Relay {
    fn start() -> Relay {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        let relay = Relay {
            captured: Arc::default(),
            forwarded: Arc::default(),
            target: Arc::default(),
            stop: Arc::default(),
            port: socket.local_addr().unwrap().port(),
        };
        let (captured, forwarded, target, stop) = (
            relay.captured.clone(),
            relay.forwarded.clone(),
            relay.target.clone(),
            relay.stop.clone(),
        );
        std::thread::spawn(move || {
            let mut buf = [0u8; 2048];
            while !stop.load(Ordering::Relaxed) {
                let Ok((n, _)) = socket.recv_from(&mut buf) else {
                    continue;
                };
                let port = target.load(Ordering::Relaxed);
                if port != 0 {
                    let _ = socket.send_to(&buf[..n], ("127.0.0.1", port));
                    forwarded.fetch_add(1, Ordering::Relaxed);
                }
                captured.lock().unwrap().push(buf[..n].to_vec());
            }
        });
        relay
    }
}

fn send_estimates(config: &trocar_shared::Config, position: [f64; 3], n: usize) {
    let t = trocar_shared::Transport::new(config).expect("attacker transport");
    let mut p = t.publisher::<TrocarEstimate>().expect("attacker publisher");
    for i in 0..n {
        let msg = TrocarEstimate {
            capture_ns: trocar_shared::clock::monotonic_ns(),
            frame_seq: 1_000_000 + i as u64,
            position_m: position,
            position_std_m: [0.0005; 3],
            markers_used: 20,
            status: EstimateStatus::Tracking.code(),
            ..TrocarEstimate::default()
        };
        p.publish(&msg).expect("send");
        // Paced among the genuine 30 fps traffic (an attacker's rate, not synchronisation).
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn forged_and_replayed_udp_datagrams_never_move_the_trocar() {
    let relay = Relay::start();
    let mut o = options(
        env!("CARGO_TARGET_TMPDIR"),
        "pipeline-udp-attacks",
        TransportChoice::Udp,
        15.0,
    );
    o.vision_ports = vec![(trocar_shared::MessageKind::TrocarEstimate, relay.port)];
    let pipeline = Pipeline::start(&o, programs!()).expect("start");
    let daemon_config = pipeline.folder.transport.clone();
    let daemon_port = daemon_config.udp.ports.trocar_estimate;
    relay.target.store(daemon_port, Ordering::Relaxed);

    // Genuine traffic has flowed for ~5 s (150 frames at 30 fps): teleop is running.
    let deadline = Instant::now() + Duration::from_secs(60);
    while relay.forwarded.load(Ordering::Relaxed) < 150 {
        assert!(Instant::now() < deadline, "vision sent no traffic through the relay");
        std::thread::sleep(Duration::from_millis(10));
    }
    let (old, recent) = {
        let c = relay.captured.lock().unwrap();
        (c[5..5 + EACH].to_vec(), c[c.len() - 1].clone())
    };
    let tp = pipeline.folder.transport.clone();
    let elsewhere = {
        let scenario = trocar_sim::Scenario::from_file(&pipeline.folder.scenario).unwrap();
        let p = scenario.trocar_position();
        [p.x + 0.05, p.y, p.z]
    };

    // Replays of frames captured seconds ago.
    let attacker = UdpSocket::bind("127.0.0.1:0").unwrap();
    for frame in &old {
        attacker.send_to(frame, ("127.0.0.1", daemon_port)).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    // Signed with the wrong key.
    let wrong_key = pipeline.folder.dir.join("wrong.hex");
    std::fs::write(&wrong_key, "ab".repeat(32)).unwrap();
    // Owner-only, as the transport requires of every key file.
    std::fs::set_permissions(&wrong_key, std::os::unix::fs::PermissionsExt::from_mode(0o600)).unwrap();
    let mut forged = tp.clone();
    forged.udp.key_file = Some(wrong_key);
    send_estimates(&forged, elsewhere, EACH);
    // No tag at all.
    let mut untagged = tp.clone();
    untagged.udp.key_file = None;
    send_estimates(&untagged, elsewhere, EACH);
    // A genuine frame with one payload byte flipped (its tag no longer matches).
    for i in 0..EACH {
        let mut f = recent.clone();
        let k = trocar_shared::frame::HEADER_LEN + 8 + (i % 16);
        f[k] ^= 0x40;
        attacker.send_to(&f, ("127.0.0.1", daemon_port)).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }

    let folder = pipeline.finish().expect("finish");
    relay.stop.store(true, Ordering::Relaxed);
    let run = Finished::read(&folder).expect("read");
    let drops = &run.metrics["transport_drops"]["trocar_estimate"];
    let count = |k: &str| drops[k].as_u64().unwrap_or(0);
    assert!(
        // Captured seconds earlier, a replay is also older than the clock window (`expired`).
        count("replayed") + count("out_of_order") + count("expired") >= EACH as u64,
        "replays not all dropped: {drops}"
    );
    assert!(
        count("bad_tag") >= 2 * EACH as u64,
        "forged/tampered not all dropped: {drops}"
    );
    assert!(count("missing_tag") >= EACH as u64, "untagged not all dropped: {drops}");

    // The trocar never left the true one: a forged estimate would have put it 5 cm away. The
    // genuine estimate's own worst case is 1.5–3.7 mm (the constant-velocity prediction
    // overshoots at the sharp inhale, more when the loaded machine delays frames), so the bound
    // sits between the two: 10 mm, five times below a forgery's offset. (Replays are checked by
    // the counts above: every one was dropped.)
    assert_eq!(run.summary.final_mode, "teleop", "{}", run.brief());
    let errors = report::trocar_errors(&run.cycles, &run.truth);
    let worst = errors.iter().cloned().fold(0.0, f64::max);
    assert!(
        errors.len() > 1500,
        "{} logged teleop cycles compared (200 Hz)",
        errors.len()
    );
    assert!(
        worst < 0.010,
        "the daemon's trocar was {worst} m from the true one; {}",
        run.brief()
    );
    assert!(
        run.summary.rcm_true_mm.max <= report::GOAL_RCM_MAX_MM,
        "{}",
        run.brief()
    );
}
