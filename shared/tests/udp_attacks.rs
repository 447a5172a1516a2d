//! Attacks on the UDP transport (issue 19 item 3), each with the attacker in its own process
//! (`trocar-udp-attacker`) and the subscriber in another (`trocar-transport-probe`) or in this
//! one, over real sockets on 127.0.0.1:
//!
//! * a captured Command, or a whole MasterState stream, replayed after the subscriber restarts;
//! * a holder of the vision key forging a Command or a MasterState;
//! * a key file readable by group/others, a keyless port off loopback (refused at start-up);
//! * a bad-tag flood at ~100 000 datagrams/s against the daemon's four input ports: HMACs per
//!   receive call stay within the budget and the excess is dropped and counted. (The time that
//!   takes is measured in `benches/flood.rs`, not asserted here.)

mod common;

use std::collections::HashMap;
use std::process::Command as Process;
use std::time::{Duration, Instant};

use common::*;
use trocar_shared::drops::DropReason;
use trocar_shared::sample::Example;
use trocar_shared::udp::{VerifyBudget, VERIFY_BURST, VERIFY_PER_MS};
use trocar_shared::{
    Command, Config, MasterState, Message, MessageKind, Subscriber, TaskPath, Transport, TrocarEstimate,
};

/// A keyed UDP config (one key per family) with `max_clock_offset_ms`; returns its path.
fn keyed_config(test: &str, max_clock_offset_ms: u64) -> String {
    let toml = format!(
        "transport = \"udp\"\n[udp]\nmax_clock_offset_ms = {max_clock_offset_ms}\n{}",
        write_family_keys(test)
    );
    write_config(test, "transport.toml", &toml)
}

/// Read the subscriber's lines until `want` frames were dropped as `reason` or, under a burst,
/// unverified as `over_budget`; panics if it accepts (prints `recv`) anything first. Returns
/// the counters, which hold at least one `reason`.
fn drops_reach(sub: &Peer, reason: &str, want: u64, what: &str) -> HashMap<String, u64> {
    loop {
        let line = sub.line();
        assert!(
            !line.starts_with("recv"),
            "{what}: the subscriber accepted a frame: {line}"
        );
        if line.starts_with("drops") {
            let drops = parse_drops(&line);
            let n = |r: &str| drops.get(r).copied().unwrap_or(0);
            if n(reason) + n("over_budget") >= want {
                assert!(n(reason) >= 1, "{what}: none dropped as {reason}: {drops:?}");
                eprintln!("{what}: {drops:?}");
                return drops;
            }
        }
    }
}

fn subscriber_args(path: &str, name: &str, port: u16, count: u64) -> Vec<String> {
    args(&[
        "--config",
        path,
        "--message",
        name,
        "--udp-port",
        &port.to_string(),
        "subscribe",
        "--count",
        &count.to_string(),
        "--timeout-s",
        "120",
        "--report-drops",
    ])
}

fn publisher(path: &str, name: &str, port: &str, count: Option<u64>, base: u64) -> Peer {
    let mut a = args(&["--config", path, "--message", name, "--udp-port", port, "publish"]);
    a.extend(args(&["--rate-hz", "500", "--base", &base.to_string()]));
    if let Some(c) = count {
        a.extend(args(&["--count", &c.to_string()]));
    }
    let p = Peer::spawn(PROBE, &a);
    p.ready();
    p
}

/// The genuine sender's `frames` messages go through the attacker's relay to a subscriber,
/// which accepts them; the subscriber is SIGKILLed and restarted on the same port; the attacker
/// replays everything it captured. The clock window is a minute wide, so the replayed frames
/// are recent enough and no other rule than "not before this subscriber started" can stop them.
fn captured_frames_replayed_after_a_restart_are_rejected<T: Example>(test: &str, frames: u64) {
    let name = T::KIND.name();
    let path = keyed_config(test, 60_000);
    let port = free_port();
    let mut relay = Peer::spawn(ATTACKER, &args(&["relay", "--to", &port.to_string()]));
    let relay_port = relay.ready();

    let mut before = Peer::spawn(PROBE, &subscriber_args(&path, name, port, 1_000_000));
    before.ready();
    let _sender = publisher(&path, name, &relay_port, Some(frames), 0);
    let first: T = before.recv();
    let h = *first.header();
    assert_eq!(
        first,
        T::example(h.seq).stamped(h.seq, h.stamp_ns),
        "the subscriber accepted the genuine stream"
    );
    loop {
        let n: u64 = relay.line_starting("captured").parse().unwrap();
        if n >= frames {
            break;
        }
    }
    before.kill9();

    let after = Peer::spawn(PROBE, &subscriber_args(&path, name, port, 1));
    after.ready();
    relay.send_line("replay");
    let replayed: u64 = relay.line_starting("replayed").parse().unwrap();
    assert!(replayed >= frames);
    let drops = drops_reach(&after, "before_start", replayed, "replay after restart");
    assert_eq!(drops.get("bad_tag"), None, "the replayed frames are genuine: {drops:?}");

    // The restarted subscriber is not deaf: a genuine sender started now is accepted.
    let _live = publisher(&path, name, &port.to_string(), None, 500);
    let got: T = after.recv();
    let h = *got.header();
    assert_eq!(
        got,
        T::example(500 + h.seq).stamped(h.seq, h.stamp_ns),
        "the live message, not a replay"
    );
}

#[test]
fn a_captured_command_replayed_after_a_subscriber_restart_is_rejected() {
    captured_frames_replayed_after_a_restart_are_rejected::<Command>("replay_command", 5);
}

#[test]
fn a_captured_master_state_stream_replayed_after_a_subscriber_restart_is_rejected() {
    captured_frames_replayed_after_a_restart_are_rejected::<MasterState>("replay_master", 200);
}

#[test]
fn a_vision_key_holder_cannot_forge_a_command_or_a_master_state() {
    let test = "forge";
    let path = keyed_config(test, 500);
    let vision_key = family_key_path(test, "vision");
    for (message, derive_as) in [
        ("command", "command"),
        ("command", "trocar_estimate"),
        ("reply", "reply"),
        ("master_state", "master_state"),
        ("master_state", "task_path"),
    ] {
        let what = format!("{message} signed with the vision key derived as {derive_as}");
        let sub = Peer::spawn(
            PROBE,
            &args(&[
                "--config",
                &path,
                "--message",
                message,
                "--udp-port",
                "0",
                "subscribe",
                "--count",
                "1",
                "--report-drops",
            ]),
        );
        let port = sub.ready();
        let forger = Peer::spawn(
            ATTACKER,
            &args(&[
                "forge",
                "--key-file",
                &vision_key,
                "--message",
                message,
                "--derive-as",
                derive_as,
                "--to",
                &port,
                "--count",
                "50",
            ]),
        );
        assert_eq!(forger.line(), "sent 50");
        let drops = drops_reach(&sub, "bad_tag", 50, &what);
        assert!(
            drops.keys().all(|k| k == "bad_tag" || k == "over_budget"),
            "{what}: only bad_tag (or unverified) drops: {drops:?}"
        );
        // The genuine key holder still gets through.
        let _genuine = publisher(&path, message, &port, None, 0);
        let line = sub.line_starting("recv");
        assert!(!line.is_empty(), "{what}: genuine message accepted");
    }
}

#[test]
fn a_key_file_readable_by_group_or_others_is_refused_at_start_up() {
    let test = "key_mode";
    let path = keyed_config(test, 500);
    let command_key = family_key_path(test, "command");
    set_mode(command_key.as_ref(), 0o640);
    for program in [PROBE, BRIDGE] {
        let a = if program == PROBE {
            args(&["--config", &path, "--message", "command", "subscribe"])
        } else {
            args(&["--config", &path])
        };
        let out = Process::new(program).args(&a).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{program} started with a group-readable key");
        let want = format!(
            "udp.keys.command: {command_key}: mode 0640 gives group/others access to the key; a key file \
             must be readable by its owner only (mode & 0o077 == 0): chmod 600 {command_key}"
        );
        assert!(stderr.contains(&want), "{program}: {stderr}");
        assert!(stderr.contains(&path), "{program} names the config file: {stderr}");
    }
}

/// Start a probe subscribing to commands with `config`; it must fail. Returns its stderr.
fn refused_start(config: &str) -> String {
    let out = Process::new(PROBE)
        .args(args(&["--config", config, "--message", "command", "subscribe"]))
        .output()
        .unwrap();
    assert!(!out.status.success(), "the probe started with {config}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_keyless_udp_port_off_loopback_is_refused_at_start_up() {
    let test = "keyless";
    let open = write_config(
        test,
        "open.toml",
        "transport = \"udp\"\n[udp]\nbind_address = \"0.0.0.0\"\n",
    );
    let stderr = refused_start(&open);
    assert!(
        stderr.contains(
            "udp.bind_address: 0.0.0.0 is not loopback and no key is configured (udp.keys, udp.key_file): \
             keyless UDP is refused off loopback"
        ),
        "{stderr}"
    );
    // Keyed for vision only: the command port has no key and is refused, naming the field.
    let vision = write_key_named(test, "vision.key", 7);
    let partial = write_config(
        test,
        "partial.toml",
        &format!("transport = \"udp\"\n[udp]\nbind_address = \"0.0.0.0\"\n[udp.keys]\nvision = \"{vision}\"\n"),
    );
    let stderr = refused_start(&partial);
    assert!(
        stderr.contains("udp.bind_address: 0.0.0.0 is not loopback and this port has no key"),
        "{stderr}"
    );
}

/// The daemon's four UDP inputs, in this process.
struct Inputs {
    trocar: Subscriber<TrocarEstimate>,
    path: Subscriber<TaskPath>,
    master: Subscriber<MasterState>,
    command: Subscriber<Command>,
}

impl Inputs {
    fn udp<T: Message>(s: &Subscriber<T>) -> &trocar_shared::udp::UdpSubscriber<T> {
        match s {
            Subscriber::Udp(u) => u,
            Subscriber::Iceoryx2(_) => unreachable!(),
        }
    }

    fn targets(&self) -> Vec<String> {
        vec![
            format!("trocar_estimate={}", Self::udp(&self.trocar).local_addr().port()),
            format!("task_path={}", Self::udp(&self.path).local_addr().port()),
            format!("master_state={}", Self::udp(&self.master).local_addr().port()),
            format!("command={}", Self::udp(&self.command).local_addr().port()),
        ]
    }

    fn verifications(&self) -> u64 {
        Self::udp(&self.trocar).verifications()
            + Self::udp(&self.path).verifications()
            + Self::udp(&self.master).verifications()
            + Self::udp(&self.command).verifications()
    }

    fn count(&self, r: DropReason) -> u64 {
        self.trocar.drops().count(r)
            + self.path.drops().count(r)
            + self.master.drops().count(r)
            + self.command.drops().count(r)
    }

    fn max_per_call(&self) -> [u32; 4] {
        [
            Self::udp(&self.trocar).max_verifications_per_call(),
            Self::udp(&self.path).max_verifications_per_call(),
            Self::udp(&self.master).max_verifications_per_call(),
            Self::udp(&self.command).max_verifications_per_call(),
        ]
    }

    /// One tick's receive of all four; `shared` = one budget for the four.
    fn receive(&mut self, shared: Option<u32>) {
        match shared {
            None => {
                assert!(self.trocar.receive().unwrap().is_none(), "a flood frame was accepted");
                assert!(self.path.receive().unwrap().is_none());
                assert!(self.master.receive().unwrap().is_none());
                assert!(self.command.receive().unwrap().is_none());
            }
            Some(n) => {
                let mut b = VerifyBudget::new(n);
                assert!(self.trocar.receive_within(&mut b).unwrap().is_none());
                assert!(self.path.receive_within(&mut b).unwrap().is_none());
                assert!(self.master.receive_within(&mut b).unwrap().is_none());
                assert!(self.command.receive_within(&mut b).unwrap().is_none());
            }
        }
    }
}

#[test]
fn a_bad_tag_flood_at_100k_datagrams_per_second_stays_within_the_hmac_budget_and_is_counted() {
    let test = "flood";
    let path = keyed_config(test, 500);
    for shared in [None, Some(2 * VERIFY_PER_MS)] {
        let transport = Transport::new(&Config::load(path.as_ref()).unwrap())
            .unwrap()
            .with_udp_port(MessageKind::TrocarEstimate, 0)
            .with_udp_port(MessageKind::TaskPath, 0)
            .with_udp_port(MessageKind::MasterState, 0)
            .with_udp_port(MessageKind::Command, 0);
        let mut inputs = Inputs {
            trocar: transport.subscriber().unwrap(),
            path: transport.subscriber().unwrap(),
            master: transport.subscriber().unwrap(),
            command: transport.subscriber().unwrap(),
        };
        let mut a = args(&["flood", "--rate-pps", "100000", "--seconds", "2"]);
        for t in inputs.targets() {
            a.extend(args(&["--target", &t]));
        }
        let attacker = Peer::spawn(ATTACKER, &a);
        assert_eq!(attacker.line(), "ready");
        // Shared: the tick's budget. Per port: a token bucket, 8 per elapsed ms, ≤ 64 per call
        // (a late tick may catch up); checked per tick against the burst and over the run
        // against the rate below.
        let per_tick_limit = shared.unwrap_or(4 * VERIFY_BURST) as u64;
        let start = Instant::now();
        let mut ticks = 0u32;
        let sent = loop {
            if let Some(line) = attacker.try_line() {
                break line;
            }
            assert!(start.elapsed() < TIMEOUT, "the attacker never finished");
            let before = inputs.verifications();
            inputs.receive(shared);
            let spent = inputs.verifications() - before;
            assert!(
                spent <= per_tick_limit,
                "{spent} HMACs in one tick (limit {per_tick_limit})"
            );
            ticks += 1;
            // Pacing to the next 1 ms tick, as the daemon's loop does (not synchronisation).
            if let Some(wait) = (start + Duration::from_millis(ticks as u64)).checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        };
        // What was still queued when the attacker finished: a few more ticks drain it.
        for _ in 0..50 {
            inputs.receive(shared);
        }
        let (verified, bad_tag, over) = (
            inputs.verifications(),
            inputs.count(DropReason::BadTag),
            inputs.count(DropReason::OverBudget),
        );
        eprintln!(
            "flood ({}): attacker {sent}; {ticks} ticks; {verified} HMACs, bad_tag {bad_tag}, over_budget {over}, \
             max per call {:?}",
            shared.map_or("per-port budget".to_string(), |n| format!("shared budget {n}")),
            inputs.max_per_call()
        );
        if shared.is_none() {
            let elapsed_ms = start.elapsed().as_millis() as u64 + 1;
            for m in inputs.max_per_call() {
                assert!(m <= VERIFY_BURST, "{m} HMACs in one receive call");
            }
            let rate_limit = 4 * (VERIFY_PER_MS as u64 * elapsed_ms + VERIFY_BURST as u64);
            assert!(
                verified <= rate_limit,
                "{verified} HMACs in {elapsed_ms} ms over 4 ports (limit {rate_limit})"
            );
        }
        assert_eq!(bad_tag, verified, "every verified flood frame failed its tag");
        assert!(bad_tag > 1000, "the flood reached the HMAC check: {bad_tag}");
        assert!(over > 1000, "the excess was dropped unhashed and counted: {over}");
        // Nothing else was dropped (the flood's headers are valid): the counts are the flood,
        // with what the kernel dropped from a full socket buffer before it could be read.
        let overflow = inputs.count(DropReason::SocketOverflow);
        let total: u64 = [
            &inputs.trocar.drops(),
            &inputs.path.drops(),
            &inputs.master.drops(),
            &inputs.command.drops(),
        ]
        .iter()
        .map(|d| d.total())
        .sum();
        assert_eq!(total, bad_tag + over + overflow, "socket_overflow {overflow}");
    }
}

#[test]
fn a_slow_reader_verifies_a_1khz_backlog_within_its_burst_and_keeps_the_newest() {
    use trocar_shared::frame::FrameCodec;
    use trocar_shared::udp::{UdpPublisher, UdpSubscriber};
    let key = [0x3c; 32];
    let codec = FrameCodec::for_message(&key, MessageKind::ControlTelemetry).unwrap();
    let mut sub = UdpSubscriber::<trocar_shared::ControlTelemetry>::bind(
        "127.0.0.1:0".parse().unwrap(),
        codec.clone(),
        trocar_shared::AgeLimit::from_ms(100),
        500_000,
    )
    .unwrap();
    let mut publisher = UdpPublisher::new(sub.local_addr(), codec).unwrap();
    // A 30 Hz reader (vision) finds the 33 telemetry frames a 1 kHz stream sent since its last
    // call; loopback delivers each into the socket before `send_to` returns.
    let mut last = None;
    for i in 1..=33 {
        last = Some(publisher.publish(&trocar_shared::ControlTelemetry::example(i)).unwrap());
    }
    let got = *sub.receive().unwrap().expect("the newest frame");
    assert_eq!(got, last.unwrap(), "the newest of the backlog");
    assert_eq!(sub.verifications(), 33, "all verified, in order");
    assert_eq!(sub.drops().total(), 0, "genuine traffic is never over budget");
}
