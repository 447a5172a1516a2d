//! (f) Vision over UDP whose clock probes nobody answers (the daemon's responder unreachable):
//! no usable offset, so every estimate says `Unsynchronised`; the daemon predicts nothing (the
//! trocar is where the camera saw it), measures no latency it cannot measure, and says so
//! (`clock_unsynchronised`, a warning: the arm keeps teleoperating).

use trocar_pipeline::harness::*;

#[test]
fn without_a_clock_offset_the_daemon_predicts_nothing_and_says_so() {
    // Probes go to a socket this test holds and never reads.
    let sink = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut options = options(
        env!("CARGO_TARGET_TMPDIR"),
        "pipeline-unsynchronised",
        TransportChoice::Udp,
        8.0,
    );
    options.vision_ports = vec![(
        trocar_shared::MessageKind::ClockProbe,
        sink.local_addr().unwrap().port(),
    )];
    let run = Finished::run(&options, programs!()).expect("run the pipeline");
    let s = &run.summary;
    assert_eq!(s.final_mode, "teleop", "{}", run.brief());

    let clock = run.clock_sync().expect("vision's clock statistics");
    assert_eq!(clock.synchronised, 0, "{clock:?}");
    assert!(clock.probes.unanswered > 10, "{clock:?}");

    // Every estimate the daemon used in teleop was unsynchronised: none is in the latency.
    let lat = &run.metrics["loop"]["vision_latency"];
    assert!(lat["unsynchronised"].as_u64().unwrap() > 100, "{lat}");
    assert_eq!(s.latency_capture_to_torque_us.count, 0, "{lat}");
    // Said once, as the teleop began with it.
    assert_eq!(run.events_of("clock_unsynchronised").len(), 1, "{:?}", s.events);
    // Not predicted: the respiratory model and constant velocity give the same trocar (the
    // daemon's own tracker replayed on this run's inputs), and the model was used on no tick.
    let p = s.trocar_prediction.as_ref().expect("the run's replay log");
    assert_eq!(p.model_share, 0.0);
    assert_eq!(p.model_mm.rmse, p.constant_velocity_mm.rmse);
    // The trocar still follows the breathing (measured, only not extrapolated).
    let (true_ptp, slope, corr) = run.breathing_followed();
    assert!(
        true_ptp > 0.008 && corr > 0.98,
        "travel {true_ptp}, slope {slope}, correlation {corr}"
    );
}
