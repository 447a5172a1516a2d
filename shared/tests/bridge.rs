//! `trocar-bridge` forwards iceoryx2 → UDP and UDP → iceoryx2, so local processes only ever
//! use iceoryx2 and the wire between machines is UDP. Here both "machines" are this one, with
//! different iceoryx2 prefixes standing in for the two hosts.

mod common;

use common::*;
use trocar_shared::clock::monotonic_ns;
use trocar_shared::sample::Example;
use trocar_shared::{Config, ControlTelemetry, Message, Transport, TransportKind, TrocarEstimate};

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
        iox_estimates.publish(&TrocarEstimate::example(n)).unwrap();
        udp_estimates.receive().unwrap().copied()
    });
    let mut expected = TrocarEstimate::example(estimate.frame_seq);
    *expected.header_mut() = *estimate.header();
    assert_eq!(estimate, expected, "payload unchanged across iceoryx2 → UDP");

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
