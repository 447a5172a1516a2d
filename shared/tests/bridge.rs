//! `trocar-bridge` forwards iceoryx2 → UDP and UDP → iceoryx2, so local processes only ever
//! use iceoryx2 and the wire between machines is UDP. Here both "machines" are this one, with
//! different iceoryx2 prefixes standing in for the two hosts.

mod common;

use common::*;
use trocar_shared::clock::monotonic_ns;
use trocar_shared::sample::Example;
use trocar_shared::{Command, Config, ControlTelemetry, Message, Transport, TransportKind, TrocarEstimate};

#[test]
fn bridge_forwards_trocar_estimate_to_udp_and_telemetry_from_udp_with_hmac() {
    let test = "bridge";
    let key = write_key(test);
    let (estimate_port, telemetry_port) = (free_port(), free_port());
    let prefix = unique_prefix(test);
    let toml = format!(
        "[iceoryx2]\nservice_prefix = \"{prefix}\"\n\
         [udp]\nkey_file = \"{key}\"\n\
         [udp.ports]\ntrocar_estimate = {estimate_port}\ncontrol_telemetry = {telemetry_port}\n\
         [bridge]\nto_udp = [\"trocar_estimate\"]\nfrom_udp = [\"control_telemetry\"]\n"
    );
    let path = write_config(test, "bridge.toml", &toml);
    let config = Config::load(path.as_ref()).unwrap();
    let transport = Transport::new(&config).unwrap();

    // The remote end of the wire: UDP subscriber for the estimate, UDP publisher of telemetry.
    let mut udp_estimates = transport.subscriber_on::<TrocarEstimate>(TransportKind::Udp).unwrap();
    let mut udp_telemetry = transport.publisher_on::<ControlTelemetry>(TransportKind::Udp).unwrap();
    // The local processes: iceoryx2 only.
    let mut iox_estimates = transport
        .publisher_on::<TrocarEstimate>(TransportKind::Iceoryx2)
        .unwrap();
    let mut iox_telemetry = transport
        .subscriber_on::<ControlTelemetry>(TransportKind::Iceoryx2)
        .unwrap();

    let bridge = Peer::spawn(BRIDGE, &args(&["--config", &path, "--poll-us", "100"]));
    bridge.ready();

    let mut n = 0;
    let estimate = poll_until("estimate through the bridge to UDP", || {
        n += 1;
        // Every third example is a local (`SameHost`) one: send those.
        iox_estimates.publish(&TrocarEstimate::example(3 * n)).unwrap();
        udp_estimates.receive().unwrap().copied()
    });
    assert_eq!(
        TrocarEstimate::example(estimate.frame_seq).clock(),
        Some(trocar_shared::CaptureClock::SameHost)
    );
    let mut expected = TrocarEstimate::example(estimate.frame_seq);
    *expected.header_mut() = *estimate.header();
    // The payload is unchanged except that a capture stamped on this host's clock is marked as
    // unreadable on the far side (the daemon then predicts nothing and says so).
    expected.leaving_host();
    assert_eq!(estimate, expected, "payload across iceoryx2 → UDP");
    assert_eq!(estimate.clock(), Some(trocar_shared::CaptureClock::Unsynchronised));

    let mut m = 0;
    let telemetry = poll_until("telemetry from UDP through the bridge", || {
        m += 1;
        udp_telemetry.publish(&ControlTelemetry::example(m)).unwrap();
        iox_telemetry.receive().unwrap().copied()
    });
    let mut expected = ControlTelemetry::example(telemetry.timing.ticks);
    *expected.header_mut() = *telemetry.header();
    assert_eq!(telemetry, expected, "payload unchanged across UDP → iceoryx2");
    // The bridge restamps on arrival: the age downstream is measured on this machine's clock.
    assert!(iox_telemetry.latest().freshness(monotonic_ns()).is_fresh());
    assert_eq!(udp_estimates.drops().total(), 0);
}

#[test]
fn a_restarted_bridge_rejects_commands_captured_before_its_restart() {
    let test = "bridge_restart";
    let port = free_port();
    let prefix = unique_prefix(test);
    let keys = write_family_keys(test);
    // A minute-wide clock window: only "not before this bridge started" can stop the replay.
    let toml = format!(
        "[iceoryx2]\nservice_prefix = \"{prefix}\"\n[udp]\nmax_clock_offset_ms = 60000\n{keys}\
         [udp.ports]\ncommand = {port}\n[bridge]\nfrom_udp = [\"command\"]\n"
    );
    let path = write_config(test, "bridge.toml", &toml);
    let transport = Transport::new(&Config::load(path.as_ref()).unwrap()).unwrap();
    let mut commands = transport.subscriber_on::<Command>(TransportKind::Iceoryx2).unwrap();
    let bridge_args = args(&["--config", &path, "--poll-us", "100", "--report-drops"]);

    let mut relay = Peer::spawn(ATTACKER, &args(&["relay", "--to", &port.to_string()]));
    let relay_port = relay.ready();
    let mut first = Peer::spawn(BRIDGE, &bridge_args);
    first.ready();
    let operator = Peer::spawn(
        PROBE,
        &args(&[
            "--config",
            &path,
            "--transport",
            "udp",
            "--message",
            "command",
            "--udp-port",
            &relay_port,
            "publish",
            "--rate-hz",
            "100",
            "--count",
            "5",
        ]),
    );
    operator.ready();
    let genuine = poll_until("a command through the bridge", || commands.receive().unwrap().copied());
    assert!(
        (1..=5).any(|i| Command::example(i).request_id == genuine.request_id),
        "a genuine command"
    );
    loop {
        let n: u64 = relay.line_starting("captured").parse().unwrap();
        if n >= 5 {
            break;
        }
    }
    first.kill9();
    // What the first bridge forwarded before it died is not the question: drain it.
    while commands.receive().unwrap().is_some() {}

    let second = Peer::spawn(BRIDGE, &bridge_args);
    second.ready();
    relay.send_line("replay");
    let replayed: u64 = relay.line_starting("replayed").parse().unwrap();
    loop {
        let rest = second.line_starting("drops command");
        let d = parse_drops(&rest);
        let n = |r: &str| d.get(r).copied().unwrap_or(0);
        if n("before_start") + n("over_budget") >= replayed {
            assert!(n("before_start") >= 1, "{d:?}");
            break;
        }
    }
    // Had the bridge accepted a replay, it would have published it before counting the later
    // drops: nothing new is on iceoryx2.
    let mut drained = Vec::new();
    while let Some(c) = commands.receive().unwrap() {
        drained.push(*c);
    }
    assert!(
        drained.is_empty(),
        "the restarted bridge forwarded a replayed command: {drained:?}"
    );
}
