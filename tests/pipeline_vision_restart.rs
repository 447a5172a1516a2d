//! (c) The vision process is killed (SIGKILL, a crash) mid-run. docs/operations.md: an estimate
//! older than `trocar.max_age_ms` freezes the trocar at its last good value (FreezeTrocar);
//! one older than `trocar.stop_age_ms` is a TrocarTimeout → SafeStop (latched). So:
//! - restarted within `stop_age_ms`, the daemon freezes, then resumes on the new estimates;
//! - not restarted, it freezes, then stops, and stays stopped.

use trocar_pipeline::harness::*;
use trocar_shared::{Mode, SafetyState};

fn teleop_for(watch: &mut TelemetryWatch, seconds: f64) -> trocar_shared::ControlTelemetry {
    let first = watch
        .until("teleop", 60.0, |t| t.mode() == Some(Mode::Teleop))
        .expect("teleop starts");
    let ticks = first.timing.ticks + (seconds * 1000.0) as u64;
    watch
        .until("teleop for a while", seconds + 30.0, |t| {
            t.timing.ticks >= ticks && t.mode() == Some(Mode::Teleop)
        })
        .expect("teleop goes on")
}

#[test]
fn a_killed_vision_freezes_the_trocar_then_resumes_on_restart_or_stops_after_the_timeout() {
    let tmp = env!("CARGO_TARGET_TMPDIR");

    // 1. Restart within the stop age (3 s here): freeze, then resume.
    let mut o = options(tmp, "pipeline-vision-restart", TransportChoice::Iceoryx2, 14.0);
    o.trocar_stop_age_ms = 3000.0;
    let mut pipeline = Pipeline::start(&o, programs!()).expect("start");
    let mut watch = TelemetryWatch::new(&pipeline.folder.transport).expect("telemetry");
    teleop_for(&mut watch, 3.0);
    pipeline.kill_vision().expect("kill vision");
    let frozen = watch
        .until("FreezeTrocar", 5.0, |t| t.safety() == Some(SafetyState::FreezeTrocar))
        .expect("the daemon freezes the trocar");
    let frozen_at = frozen.trocar_used_m;
    pipeline.start_vision().expect("restart vision");
    let resumed = watch
        .until("safety Ok again", 10.0, |t| t.safety() == Some(SafetyState::Ok))
        .expect("the daemon resumes");
    assert_eq!(resumed.mode(), Some(Mode::Teleop));
    let folder = pipeline.finish().expect("finish");
    let run = Finished::read(&folder).expect("read");
    assert_eq!(run.summary.final_mode, "teleop", "{}", run.brief());
    assert!(!run.events_of("trocar_stale").is_empty(), "{}", run.brief());
    assert!(run.events_of("trocar_timeout").is_empty(), "{}", run.brief());
    // While frozen the trocar did not move; afterwards it follows the true one again.
    // Freeze episodes: runs of consecutive frozen cycles. The kill's is the longest (it lasts
    // until the restart, seconds); vision may also miss 100 ms before or after (a slow frame on
    // a loaded machine: under a two-core CPU hog one such episode came first), freezing
    // elsewhere.
    let mut episodes: Vec<Vec<&CycleRow>> = Vec::new();
    let mut in_freeze = false;
    for c in &run.cycles {
        let frozen = c.safety == "freeze_trocar";
        if frozen && !in_freeze {
            episodes.push(Vec::new());
        }
        if frozen {
            episodes.last_mut().unwrap().push(c);
        }
        in_freeze = frozen;
    }
    let dist = |a: [f64; 3], b: [f64; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt();
    let kill = episodes.iter().max_by_key(|e| e.len()).expect("a freeze was logged");
    assert!(kill.len() > 10, "{} frozen cycles logged after the kill", kill.len());
    for c in kill {
        let d = dist(c.trocar, frozen_at);
        assert!(
            d < 1e-6,
            "the frozen trocar moved by {d} m from where telemetry saw it freeze"
        );
    }
    for episode in &episodes {
        for c in episode {
            let d = dist(c.trocar, episode[0].trocar);
            assert!(d < 1e-6, "the frozen trocar moved by {d} m within a freeze");
        }
    }
    let last_frozen = kill.last().unwrap().mono_ns;
    let after: Vec<CycleRow> = run
        .cycles
        .iter()
        .filter(|c| c.mono_ns > last_frozen + 500_000_000 && c.is_teleop())
        .cloned()
        .collect();
    assert!(after.len() > 200, "only {} cycles after the resume", after.len());
    let err = Stats::of(&report::trocar_errors(&after, &run.truth));
    assert!(
        err.rmse < 0.001,
        "after the resume the trocar is {} m RMS off the true one",
        err.rmse
    );

    // 2. No restart: freeze, then the timeout stops the arm (latched).
    let o = options(tmp, "pipeline-vision-lost", TransportChoice::Iceoryx2, 10.0);
    let mut pipeline = Pipeline::start(&o, programs!()).expect("start");
    let mut watch = TelemetryWatch::new(&pipeline.folder.transport).expect("telemetry");
    teleop_for(&mut watch, 2.0);
    pipeline.kill_vision().expect("kill vision");
    watch
        .until("FreezeTrocar", 5.0, |t| t.safety() == Some(SafetyState::FreezeTrocar))
        .expect("the daemon freezes the trocar first");
    watch
        .until("SafeStop", 5.0, |t| t.mode() == Some(Mode::SafeStop))
        .expect("then stops");
    let folder = pipeline.finish().expect("finish");
    let run = Finished::read(&folder).expect("read");
    assert_eq!(run.summary.final_mode, "safe_stop", "{}", run.brief());
    let stale = run.events_of("trocar_stale");
    let timeout = run.events_of("trocar_timeout");
    assert!(!stale.is_empty() && timeout.len() == 1, "{}", run.brief());
    assert_eq!(timeout[0]["reaction"], "safe_stop");
    let (t_stale, t_stop) = (
        stale[0]["time_s"].as_f64().unwrap(),
        timeout[0]["time_s"].as_f64().unwrap(),
    );
    let age = timeout[0]["value"].as_f64().unwrap();
    assert!(t_stale < t_stop, "froze at {t_stale} s, stopped at {t_stop} s");
    assert!(
        (0.5..1.0).contains(&age),
        "stopped at an estimate age of {age} s (stop age 0.5 s)"
    );
    // Latched: nothing after the stop is teleop.
    let stop_ns = run.cycles.iter().find(|c| c.mode == "safe_stop").unwrap().mono_ns;
    assert!(run
        .cycles
        .iter()
        .filter(|c| c.mono_ns > stop_ns)
        .all(|c| c.mode == "safe_stop"));
}

use trocar_sim::metrics::Stats;
