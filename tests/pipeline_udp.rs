//! (b) The same over UDP with HMAC (a fresh pre-shared key in the run folder), as if vision ran
//! on a second machine: every accepted datagram was authenticated, none was dropped.

use trocar_pipeline::harness::*;

#[test]
fn vision_over_authenticated_udp_tracks_the_breathing_trocar_within_the_goals() {
    let options = options(env!("CARGO_TARGET_TMPDIR"), "pipeline-udp", TransportChoice::Udp, 15.0);
    let pipeline = Pipeline::start(&options, programs!()).expect("start the pipeline");
    assert!(pipeline.folder.transport.udp.key_file.is_some(), "UDP without a key");
    let folder = pipeline.finish().expect("run the pipeline");
    let run = Finished::read(&folder).expect("read the run");
    let s = &run.summary;
    assert_eq!(s.transport, "udp");
    assert_eq!(s.final_mode, "teleop", "{}", run.brief());
    let (true_ptp, slope, corr) = run.breathing_followed();
    assert!(
        true_ptp > 0.008 && (0.9..1.1).contains(&slope) && corr > 0.98,
        "true travel {true_ptp} m, slope {slope}, correlation {corr}"
    );
    assert!(s.rcm_true_mm.rmse <= report::GOAL_RCM_RMSE_MM, "{}", run.brief());
    assert!(s.rcm_true_mm.max <= report::GOAL_RCM_MAX_MM, "{}", run.brief());
    assert!(s.wall_force_n.rmse <= report::GOAL_FORCE_RMS_N, "{}", run.brief());
    let path = s.path_deviation_mm.as_ref().expect("the daemon received the AR path");
    assert!(path.rmse <= report::GOAL_TIP_RMSE_MM, "{}", run.brief());
    // Genuine traffic only: nothing dropped on the trocar and path ports.
    let drops = &run.metrics["transport_drops"];
    assert_eq!(drops["trocar_estimate"], serde_json::json!({}), "{drops}");
    assert_eq!(drops["task_path"], serde_json::json!({}), "{drops}");
    // 30 fps over the teleop window; a two-core CPU hog leaves vision 182 estimates here, so
    // the floor (as over iceoryx2) is what shows the latency is measured per estimate.
    let n = s.latency_capture_to_torque_us.count;
    assert!(
        n > 100,
        "only {n} UDP estimates measured: {:?}",
        s.latency_capture_to_torque_us
    );
}
