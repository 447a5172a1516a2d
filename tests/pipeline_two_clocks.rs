//! (e) One clock across two PCs (the Breathing issue, item 3), as two machines on one: vision in
//! a network namespace of its own (a veth pair to ours, UDP + HMAC across it) and a time
//! namespace of its own whose `CLOCK_MONOTONIC` runs 300 s ahead. Vision learns the daemon's
//! clock from the authenticated probe/reply exchange and says, with every estimate, how its
//! capture stamp reads there; the daemon then measures the horizon and the latency on its own
//! clock. Needs root and iproute2 (`scripts/test-all.sh` installs it).

use trocar_pipeline::harness::*;
use trocar_pipeline::two_hosts::TwoHosts;

/// Vision's clock − the daemon's: exact, the time namespace's offset.
const OFFSET_S: i64 = 300;

#[test]
fn vision_on_a_host_with_another_clock_is_translated_to_the_daemons_within_0_2_ms() {
    let hosts = TwoHosts::create(OFFSET_S * 1_000_000_000).expect("two hosts on one (run as root, with iproute2)");
    let mut options = options(
        env!("CARGO_TARGET_TMPDIR"),
        "pipeline-two-clocks",
        TransportChoice::Udp,
        15.0,
    );
    options.vision_host = Some(hosts.host.clone());
    let run = Finished::run(&options, programs!()).expect("run the pipeline");
    let s = &run.summary;
    assert_eq!(s.final_mode, "teleop", "{}", run.brief());

    // Vision's clock really is another one, and the offset it published is the true one within
    // the 0.2 ms the issue asks (θ = daemon − vision = −300 s).
    let clock = run.clock_sync().expect("vision's clock statistics");
    let truth_ns = -OFFSET_S as f64 * 1e9;
    let (lo, hi) = (
        clock.offset_min_ns.expect("an offset was published") as f64,
        clock.offset_max_ns.expect("an offset was published") as f64,
    );
    assert!(
        (lo - truth_ns).abs() <= 200_000.0 && (hi - truth_ns).abs() <= 200_000.0,
        "published offsets {:.1} … {:.1} µs from the true one: {clock:?}",
        (lo - truth_ns) * 1e-3,
        (hi - truth_ns) * 1e-3
    );
    assert!(clock.synchronised > 200, "{clock:?}");

    // The latency is measured on the daemon's clock for the estimates of the teleop window,
    // and its transport hop (translated publish → arrival) is a LAN hop, not ±300 s.
    let lat = &run.metrics["loop"]["vision_latency"];
    let n = s.latency_capture_to_torque_us.count;
    assert!(n > 100, "only {n} estimates measured: {lat}");
    assert_eq!(lat["future_stamps"], 0, "{lat}");
    assert!(lat["unsynchronised"].as_u64().unwrap() <= 5, "{lat}");
    let hop = &s.latency_publish_to_tick_us;
    assert!(hop.p50_us > 0.0 && hop.p50_us < 2_000.0, "publish → tick {hop:?}");
    // Capture → torque is vision's processing plus the hop plus up to a tick: within 5 ms of
    // capture → publish + publish → tick at the median.
    let parts = s.latency_capture_to_publish_us.p50_us + hop.p50_us;
    assert!(
        (s.latency_capture_to_torque_us.p50_us - parts).abs() < 5_000.0,
        "capture → torque {:?} vs its hops {parts} µs",
        s.latency_capture_to_torque_us
    );

    // And the demo's goals hold across the two "machines".
    assert!(s.rcm_true_mm.rmse <= report::GOAL_RCM_RMSE_MM, "{}", run.brief());
    assert!(s.rcm_true_mm.max <= report::GOAL_RCM_MAX_MM, "{}", run.brief());
    assert!(s.wall_force_n.rmse <= report::GOAL_FORCE_RMS_N, "{}", run.brief());
    let path = s.path_deviation_mm.as_ref().expect("the daemon received the AR path");
    assert!(path.rmse <= report::GOAL_TIP_RMSE_MM, "{}", run.brief());
    drop(hosts);
}
