//! A `kill -9`ed iceoryx2 publisher is restarted and the subscriber carries on — three times,
//! more than the service's two publisher slots, so this only passes if the dead publishers'
//! stale resources really are cleaned up.

mod common;

use common::*;
use trocar_shared::iox::MAX_PUBLISHERS;
use trocar_shared::{Config, Message, Transport, TrocarEstimate};

#[test]
fn subscriber_receives_again_after_publisher_is_killed_with_sigkill_and_restarted() {
    let toml = format!("[iceoryx2]\nservice_prefix = \"{}\"\n", unique_prefix("recovery"));
    let path = write_config("recovery", "transport.toml", &toml);
    let config = Config::load(path.as_ref()).unwrap();
    let transport = Transport::new(&config).unwrap();
    let mut sub = transport.subscriber::<TrocarEstimate>().unwrap();

    let restarts = MAX_PUBLISHERS as u64 + 1;
    for life in 0..=restarts {
        // Each life publishes examples with its own base, so we can tell who we hear from.
        let base = 1_000_000 * (life + 1);
        let mut child = Peer::spawn(
            PROBE,
            &args(&[
                "--config",
                &path,
                "--message",
                "trocar_estimate",
                "publish",
                "--rate-hz",
                "1000",
                "--base",
                &base.to_string(),
            ]),
        );
        child.ready();
        let got = poll_until(&format!("a sample from publisher life {life}"), || {
            sub.receive()
                .unwrap_or_else(|e| panic!("receive failed after restart {life}: {e}"))
                .copied()
                .filter(|m| m.frame_seq > base)
        });
        assert_eq!(got.frame_seq, base + got.header().seq, "content of life {life}");
        child.kill9();
    }
    assert_eq!(sub.drops().total(), 0);
}
