//! Every message survives both transports between separate processes, in both directions
//! (child publishes → this process receives; this process publishes → child receives), and
//! over UDP with and without an HMAC key.

mod common;

use common::*;
use trocar_shared::clock::monotonic_ns;
use trocar_shared::sample::Example;
use trocar_shared::{with_message_type, Config, MessageKind, Subscriber, Transport};

#[derive(Clone, Copy, Debug)]
enum Wire {
    Iceoryx2,
    Udp,
    UdpKeyed,
}

/// A config for this test and wire; returned as parsed config and as a file for the child.
fn config_for(test: &str, wire: Wire) -> (Config, String) {
    let mut toml = format!(
        "transport = \"{}\"\n[iceoryx2]\nservice_prefix = \"{}\"\n",
        match wire {
            Wire::Iceoryx2 => "iceoryx2",
            _ => "udp",
        },
        unique_prefix(test)
    );
    if let Wire::UdpKeyed = wire {
        toml += &write_family_keys(test);
    }
    let path = write_config(test, "transport.toml", &toml);
    (Config::load(path.as_ref()).expect("test config is valid"), path)
}

fn from_child<T: Example>(test: &str, wire: Wire) {
    let name = T::KIND.name();
    let (config, path) = config_for(&format!("{test}_{name}"), wire);
    let transport = Transport::new(&config).unwrap().with_udp_port(T::KIND, 0);
    let mut sub = transport.subscriber::<T>().unwrap();
    let mut child_args = args(&["--config", &path, "--message", name]);
    if let Subscriber::Udp(s) = &sub {
        child_args.extend(args(&["--udp-port", &s.local_addr().port().to_string()]));
    }
    child_args.extend(args(&["publish", "--rate-hz", "500", "--base", "7"]));
    let child = Peer::spawn(PROBE, &child_args);
    child.ready();
    let got = poll_until(&format!("{name} over {wire:?}"), || sub.receive().unwrap().copied());
    let h = *got.header();
    let expected = T::example(7 + h.seq).stamped(h.seq, h.stamp_ns);
    assert_eq!(got, expected, "{name} over {wire:?} arrived changed");
    assert!(h.stamp_ns <= monotonic_ns() + 1_000_000, "stamp from the child's clock");
    assert!(sub.latest().freshness(monotonic_ns()).is_fresh());
    assert_eq!(sub.drops().total(), 0, "{name} over {wire:?}: nothing dropped");
}

fn to_child<T: Example>(test: &str, wire: Wire) {
    let name = T::KIND.name();
    let (config, path) = config_for(&format!("{test}_{name}"), wire);
    let mut child_args = args(&["--config", &path, "--message", name]);
    if !matches!(wire, Wire::Iceoryx2) {
        child_args.extend(args(&["--udp-port", "0"]));
    }
    child_args.extend(args(&["subscribe", "--count", "1"]));
    let mut child = Peer::spawn(PROBE, &child_args);
    let port = child.ready();
    let mut transport = Transport::new(&config).unwrap();
    if !port.is_empty() {
        transport = transport.with_udp_port(T::KIND, port.parse().unwrap());
    }
    let mut publisher = transport.publisher::<T>().unwrap();
    let mut sent = Vec::new();
    let line = poll_until(&format!("{name} over {wire:?} to child"), || {
        sent.push(publisher.publish(&T::example(sent.len() as u64 + 3)).unwrap());
        child.try_line()
    });
    let hex = line
        .strip_prefix("recv ")
        .unwrap_or_else(|| panic!("unexpected line {line:?}"));
    let got: T = trocar_shared::messages::decode(&unhex(hex)).unwrap();
    let seq = got.header().seq as usize;
    assert_eq!(got, sent[seq - 1], "{name} over {wire:?} arrived changed");
    assert!(child.wait_success(), "child subscriber exits cleanly");
}

#[test]
fn every_message_round_trips_over_iceoryx2_from_a_child_process() {
    for kind in MessageKind::ALL {
        with_message_type!(*kind, T => from_child::<T>("iox_from", Wire::Iceoryx2));
    }
}

#[test]
fn every_message_round_trips_over_iceoryx2_to_a_child_process() {
    for kind in MessageKind::ALL {
        with_message_type!(*kind, T => to_child::<T>("iox_to", Wire::Iceoryx2));
    }
}

#[test]
fn every_message_round_trips_over_udp_from_a_child_process() {
    for kind in MessageKind::ALL {
        with_message_type!(*kind, T => from_child::<T>("udp_from", Wire::Udp));
    }
}

#[test]
fn every_message_round_trips_over_udp_to_a_child_process() {
    for kind in MessageKind::ALL {
        with_message_type!(*kind, T => to_child::<T>("udp_to", Wire::Udp));
    }
}

#[test]
fn every_message_round_trips_over_hmac_udp_in_both_directions() {
    for kind in MessageKind::ALL {
        with_message_type!(*kind, T => {
            from_child::<T>("hmac_from", Wire::UdpKeyed);
            to_child::<T>("hmac_to", Wire::UdpKeyed);
        });
    }
}

#[test]
fn keyed_subscriber_drops_unkeyed_publisher_as_missing_tag() {
    let (config, _) = config_for("mismatch_sub", Wire::UdpKeyed);
    let (_, plain_path) = config_for("mismatch_pub", Wire::Udp);
    let transport = Transport::new(&config)
        .unwrap()
        .with_udp_port(MessageKind::MasterState, 0);
    let mut sub = transport.subscriber::<trocar_shared::MasterState>().unwrap();
    let Subscriber::Udp(s) = &sub else { unreachable!() };
    let port = s.local_addr().port().to_string();
    let child = Peer::spawn(
        PROBE,
        &args(&[
            "--config",
            &plain_path,
            "--message",
            "master_state",
            "--udp-port",
            &port,
            "publish",
        ]),
    );
    child.ready();
    poll_until("missing_tag drops", || {
        assert!(sub.receive().unwrap().is_none(), "an untagged frame was accepted");
        (sub.drops().count(trocar_shared::drops::DropReason::MissingTag) >= 3).then_some(())
    });
    assert!(sub.latest().get().is_none());
}
