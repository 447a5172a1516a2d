//! Attacks on the clock exchange (the Breathing issue, item 3: `ClockProbe` / `ClockReply` on
//! the authenticated link), the attacker in its own processes (`trocar-udp-attacker`), over real
//! sockets on 127.0.0.1. The daemon's responder and vision's prober run here, as in the two
//! services (`trocar_shared::clock_link`); both paths go through an attacker's relay, a man in
//! the middle that forwards every genuine datagram and keeps a copy. Mid-run, all at once:
//!
//! * every captured probe replayed to the responder, every captured reply to the prober;
//! * replies forged with the vision key (the family that signs probes, not replies);
//! * a bad-tag flood (every check but the HMAC passes) on both ports.
//!
//! Claims: no replayed or forged frame is answered or enters the filter (a replayed probe the
//! responder answered, or a replayed reply taken, would echo an old probe: `mismatched`); every
//! one is dropped under its reason; the exchange goes on through the attack; every offset the
//! filter publishes as usable stays within 0.2 ms of the truth (one host: 0) and within its own
//! bound of it, though a single exchange delayed by the flood is off by more (measured 1.6–2.3
//! ms); the filter may withdraw its offset under the flood (the daemon then predicts nothing)
//! and has it back once the attack ends.
//!
//! And malformed frames from a peer that holds the right keys (cut inside the header, longer
//! than any frame, a header claiming a longer payload, a correctly sealed payload that fails
//! validation): each dropped under its reason, none answered or taken, the offset unmoved.

mod common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use common::*;
use trocar_shared::clock_link::{ClockProber, ClockResponder, ProbeOutcome};
use trocar_shared::clock_sync::ClockSyncConfig;
use trocar_shared::drops::{DropCounters, DropReason};
use trocar_shared::{Config, Transport};

const TEST: &str = "clock_attacks";
/// Largest accepted offset error of a taken exchange, ns (the 0.2 ms).
const MAX_OFFSET_ERROR_NS: f64 = 200_000.0;
/// Probe period (vision's fast rate while it has no usable offset).
const PERIOD: Duration = Duration::from_millis(20);
const REPLY_TIMEOUT: Duration = Duration::from_millis(50);

fn transport(test: &str, name: &str, keys: &str, probe_port: u16, reply_port: u16) -> Transport {
    let toml = format!(
        "transport = \"udp\"\n[udp]\n{keys}[udp.ports]\nclock_probe = {probe_port}\nclock_reply = {reply_port}\n"
    );
    let path = write_config(test, name, &toml);
    Transport::new(&Config::load(path.as_ref()).unwrap()).unwrap()
}

/// The daemon's responder and vision's prober, each with its (probe, reply) ports.
fn endpoints(test: &str, keys: &str, control: (u16, u16), vision: (u16, u16)) -> (ClockResponder, ClockProber) {
    let control = transport(test, "control.toml", keys, control.0, control.1);
    let vision = transport(test, "vision.toml", keys, vision.0, vision.1);
    (
        ClockResponder::new(&control).unwrap(),
        ClockProber::new(&vision, ClockSyncConfig::default()).unwrap(),
    )
}

/// The daemon's side: answer probes until `stop`, then hand the responder back for its counts.
fn serve_until(mut responder: ClockResponder, stop: &AtomicBool) -> ClockResponder {
    while !stop.load(Ordering::Relaxed) {
        responder.serve_once(Duration::from_millis(20)).unwrap();
    }
    responder
}

/// What the exchanges came to: the offset (ns) of each exchange the filter took, and the
/// filter's usable estimate (offset, bound; ns) after each exchange.
#[derive(Default)]
struct Seen {
    raw: Vec<f64>,
    estimates: Vec<(f64, f64)>,
    usable_at_the_end: bool,
}

/// `n` exchanges at the probe period; (taken, sent, usable after).
fn exchanges(prober: &mut ClockProber, n: usize, seen: &mut Seen) -> (usize, usize, usize) {
    let (mut taken, mut usable) = (0, 0);
    for _ in 0..n {
        if let ProbeOutcome::Taken(e) = prober.exchange(REPLY_TIMEOUT).unwrap() {
            seen.raw.push(e.offset_ns());
            taken += 1;
        }
        let estimate = prober.sync().usable(trocar_shared::clock::monotonic_ns());
        seen.usable_at_the_end = estimate.is_some();
        if let Some(e) = estimate {
            seen.estimates.push((e.offset_ns, e.bound_ns));
            usable += 1;
        }
        std::thread::sleep(PERIOD);
    }
    (taken, n, usable)
}

#[test]
fn replayed_forged_and_flooded_clock_frames_never_move_the_offset() {
    let keys = write_family_keys(TEST);
    let (probe_port, reply_port) = (free_port(), free_port());
    let mut probe_relay = Peer::spawn(ATTACKER, &args(&["relay", "--to", &probe_port.to_string()]));
    let probe_relay_port: u16 = probe_relay.ready().parse().unwrap();
    let mut reply_relay = Peer::spawn(ATTACKER, &args(&["relay", "--to", &reply_port.to_string()]));
    let reply_relay_port: u16 = reply_relay.ready().parse().unwrap();
    // The daemon binds the probe port and replies through the relay; vision probes through the
    // other relay and binds the reply port.
    let (responder, mut prober) = endpoints(
        TEST,
        &keys,
        (probe_port, reply_relay_port),
        (probe_relay_port, reply_port),
    );

    let stop = AtomicBool::new(false);
    let mut seen = Seen::default();
    let (before, during, after, responder) = std::thread::scope(|s| {
        let serving = s.spawn(|| serve_until(responder, &stop));
        let before = exchanges(&mut prober, 40, &mut seen);
        // The relays print a count per frame: read up to one that shows this phase's traffic.
        for relay in [&probe_relay, &reply_relay] {
            while relay.line_starting("captured").parse::<u64>().unwrap() < 20 {}
        }

        // The attack, all at once.
        probe_relay.send_line("replay");
        reply_relay.send_line("replay");
        let mut forger = Peer::spawn(
            ATTACKER,
            &args(&[
                "forge",
                "--key-file",
                &family_key_path(TEST, "vision"),
                "--message",
                "clock_reply",
                "--to",
                &reply_port.to_string(),
                "--count",
                "100",
                "--interval-us",
                "10000",
            ]),
        );
        let mut flooder = Peer::spawn(
            ATTACKER,
            &args(&[
                "flood",
                "--target",
                &format!("clock_probe={probe_port}"),
                "--target",
                &format!("clock_reply={reply_port}"),
                "--rate-pps",
                "20000",
                "--seconds",
                "1.5",
            ]),
        );
        flooder.ready();
        let during = exchanges(&mut prober, 60, &mut seen);
        let replayed_probes: u64 = probe_relay.line_starting("replayed").parse().unwrap();
        let replayed_replies: u64 = reply_relay.line_starting("replayed").parse().unwrap();
        assert!(forger.wait_success() && flooder.wait_success(), "an attacker failed");
        let after = exchanges(&mut prober, 100, &mut seen);
        stop.store(true, Ordering::Relaxed);
        eprintln!("replayed {replayed_probes} probes, {replayed_replies} replies");
        assert!(replayed_probes >= 20 && replayed_replies >= 10);
        (before, during, after, serving.join().unwrap())
    });

    let counts = prober.counts();
    let nonzero = |d: &DropCounters| -> Vec<(&str, u64)> { d.nonzero().map(|(r, n)| (r.name(), n)).collect() };
    eprintln!(
        "exchanges taken / sent: before {before:?}, during the attack {during:?}, after {after:?}; {counts:?}; \
         responder answered {}, drops {:?}; prober drops {:?}",
        responder.answered(),
        nonzero(responder.drops()),
        nonzero(prober.drops())
    );
    // Nothing replayed or forged was answered or taken.
    assert_eq!(counts.mismatched, 0, "{counts:?}");
    assert!(
        responder.answered() <= counts.sent,
        "answered more probes than were sent"
    );
    // Each kind was dropped under its reason (the flood's excess may be unverified, not hashed).
    let stale = |d: &DropCounters| {
        d.count(DropReason::Replayed) + d.count(DropReason::OutOfOrder) + d.count(DropReason::Expired)
    };
    assert!(stale(responder.drops()) >= 1, "no replayed probe dropped as such");
    assert!(stale(prober.drops()) >= 1, "no replayed reply dropped as such");
    assert!(responder.drops().count(DropReason::BadTag) >= 1, "flood");
    assert!(
        prober.drops().count(DropReason::BadTag) >= 1,
        "forged replies and flood"
    );
    // The exchange went on through the attack.
    assert!(before.0 * 10 >= before.1 * 9, "before the attack: {before:?}");
    assert!(during.0 * 2 >= during.1, "during the attack: {during:?}");
    assert!(after.0 * 10 >= after.1 * 9, "after the attack: {after:?}");
    assert!(seen.usable_at_the_end, "the offset is not usable at the end");
    // A flood delays datagrams on one path more than on the other, and a single exchange's
    // offset is then off by up to half its round trip; the filter must not publish that: every
    // usable estimate, from the first to the last, is the truth (0) within 0.2 ms and within its
    // own bound.
    let worst_raw = seen.raw.iter().fold(0.0f64, |m, o| m.max(o.abs()));
    let worst = seen.estimates.iter().fold(0.0f64, |m, e| m.max(e.0.abs()));
    eprintln!(
        "worst exchange {:.1} µs off; worst usable estimate {:.1} µs off, over {} estimates",
        worst_raw * 1e-3,
        worst * 1e-3,
        seen.estimates.len()
    );
    // Under the flood the filter may withdraw its offset (then the daemon predicts nothing, the
    // safe side), and keeps it withdrawn while the flood's exchanges are in its window (their
    // residuals widen the bound); before and after, the offset is usable.
    assert!(
        before.2 >= 20 && after.2 >= 20,
        "usable before {before:?}, after {after:?}"
    );
    assert!(worst <= MAX_OFFSET_ERROR_NS, "an estimate {worst} ns off");
    assert_estimates_hold(&seen);
}

/// Every usable estimate is the truth (one host: 0) within 0.2 ms and within its own bound.
fn assert_estimates_hold(seen: &Seen) {
    for &(offset, bound) in &seen.estimates {
        assert!(
            offset.abs() <= bound && bound <= MAX_OFFSET_ERROR_NS,
            "offset {offset} ns, bound {bound} ns"
        );
    }
}

#[test]
fn malformed_clock_frames_from_a_key_holder_are_dropped_under_their_reason_and_the_offset_holds() {
    const TEST: &str = "clock_attacks_malformed";
    /// Rounds of four malformed datagrams per port.
    const ROUNDS: u64 = 150;
    let keys = write_family_keys(TEST);
    let (probe_port, reply_port) = (free_port(), free_port());
    let ports = (probe_port, reply_port);
    let (responder, mut prober) = endpoints(TEST, &keys, ports, ports);

    let stop = AtomicBool::new(false);
    let mut seen = Seen::default();
    let (before, during, sent, responder) = std::thread::scope(|s| {
        let serving = s.spawn(|| serve_until(responder, &stop));
        let before = exchanges(&mut prober, 30, &mut seen);
        // Each port gets frames sealed with the key of its own message's family.
        let attack = |message: &str, family: &str, port: u16| {
            Peer::spawn(
                ATTACKER,
                &args(&[
                    "malformed",
                    "--key-file",
                    &family_key_path(TEST, family),
                    "--message",
                    message,
                    "--to",
                    &port.to_string(),
                    "--count",
                    &ROUNDS.to_string(),
                    "--interval-us",
                    "3000",
                ]),
            )
        };
        let mut on_probes = attack("clock_probe", "vision", probe_port);
        let mut on_replies = attack("clock_reply", "telemetry", reply_port);
        let during = exchanges(&mut prober, 30, &mut seen);
        let sent: Vec<u64> = [&on_probes, &on_replies]
            .iter()
            .map(|a| a.line_starting("sent").parse().unwrap())
            .collect();
        assert!(
            on_probes.wait_success() && on_replies.wait_success(),
            "an attacker failed"
        );
        stop.store(true, Ordering::Relaxed);
        (before, during, sent, serving.join().unwrap())
    });

    let counts = prober.counts();
    let shown = |d: &DropCounters| -> Vec<(&str, u64)> { d.nonzero().map(|(r, n)| (r.name(), n)).collect() };
    eprintln!(
        "exchanges taken / sent: before {before:?}, during {during:?}; {counts:?}; sent {sent:?}; \
         responder answered {}, drops {:?}; prober drops {:?}",
        responder.answered(),
        shown(responder.drops()),
        shown(prober.drops())
    );
    assert_eq!(sent, vec![4 * ROUNDS, 4 * ROUNDS]);
    // Nothing malformed was answered or taken.
    assert_eq!(counts.mismatched, 0, "{counts:?}");
    assert!(
        responder.answered() <= counts.sent,
        "answered more probes than were sent"
    );
    // Each kind under its reason, on both ports, every datagram accounted for (any the kernel
    // dropped from a full receive buffer is counted as such).
    let malformed = [
        DropReason::Truncated,
        DropReason::Oversized,
        DropReason::BadLength,
        DropReason::Invalid,
    ];
    for (side, drops) in [("responder", responder.drops()), ("prober", prober.drops())] {
        for reason in malformed {
            let n = drops.count(reason);
            assert!(
                (1..=ROUNDS).contains(&n),
                "{side}: {} {n}, drops {:?}",
                reason.name(),
                shown(drops)
            );
        }
        let accounted: u64 =
            malformed.iter().map(|&r| drops.count(r)).sum::<u64>() + drops.count(DropReason::SocketOverflow);
        assert_eq!(accounted, 4 * ROUNDS, "{side}: drops {:?}", shown(drops));
    }
    // The exchange went on, and the offset held.
    assert!(before.0 * 10 >= before.1 * 9, "before: {before:?}");
    assert!(during.0 * 10 >= during.1 * 9, "during: {during:?}");
    assert!(seen.usable_at_the_end, "the offset is not usable at the end");
    assert_estimates_hold(&seen);
}
