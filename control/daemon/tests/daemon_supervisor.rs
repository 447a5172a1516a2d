//! The supervisor's in-process reactions, with the in-process simulator backend (the same
//! `Tick` the daemon runs): NaN in the trocar estimate, a joint-limit approach, the start-up
//! joint-limit check, a trocar registration through the state machine, and config errors that
//! name their field (and, from a file, the file).

use std::path::Path;
use trocar_daemon::log::{log_ring, LogRecord};
use trocar_daemon::{Arrivals, DaemonConfig, Robot, SimRobot, Stamped, Tick, TickInput, Wait};
use trocar_shared::Mode;
use trocar_sim::{Scenario, World};

fn scenario() -> Scenario {
    Scenario::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/001_teleop.toml")).unwrap()
}

fn config() -> DaemonConfig {
    DaemonConfig::in_process_teleop()
}

struct Rig {
    tick: Tick,
    robot: SimRobot,
    log: rtrb::Consumer<LogRecord>,
    events: Vec<(String, String)>,
    /// Publish the simulator's trocar as a vision estimate every tick (`trocar.source =
    /// "transport"` configs), through the tick's arrivals as the transport would.
    vision: bool,
    /// The daemon is stopping (end of its run): the tick ramps the torque to zero.
    shutdown: bool,
    /// A task path to deliver with the next step (as vision would publish it).
    path: Option<trocar_shared::TaskPath>,
}

impl Rig {
    fn new(config: &DaemonConfig, scenario: &Scenario) -> Self {
        let (producer, log) = log_ring(1 << 16);
        let robot = SimRobot::new(World::new(scenario).unwrap(), false);
        let tick = Tick::new(config, scenario, producer, robot.period_s()).unwrap();
        Rig {
            tick,
            robot,
            log,
            events: Vec::new(),
            shutdown: false,
            path: None,
            vision: config.trocar.source == trocar_daemon::config::TrocarSource::Transport,
        }
    }

    /// One full cycle; `edit` may change the sample (fault injection). Returns the torque sent.
    fn step(&mut self, edit: impl FnOnce(&mut trocar_daemon::Sample)) -> trocar_sim::Joints {
        self.step_with(edit, |_| {})
    }

    /// [`Rig::step`], and `vision` may change the estimate vision sends this tick.
    fn step_with(
        &mut self,
        edit: impl FnOnce(&mut trocar_daemon::Sample),
        vision: impl FnOnce(&mut trocar_shared::TrocarEstimate),
    ) -> trocar_sim::Joints {
        let Wait::Sample(mut s) = self.robot.wait_state().unwrap() else {
            panic!("sim is never silent")
        };
        // The tick's clock: the simulated time (the tick reads no clock of its own).
        let now_ns = (s.state.time * 1e9) as u64 + 1_000_000_000;
        let mut arrivals = Arrivals::default();
        if let (true, Some(t)) = (self.vision, s.sim_trocar) {
            let mut estimate = trocar_shared::TrocarEstimate {
                position_m: t.position.into(),
                velocity_mps: t.velocity.into(),
                capture_ns: now_ns,
                // What a good ArUco fit reports (the daemon's gate checks these).
                position_std_m: [0.0005; 3],
                reprojection_error_px: 0.3,
                markers_used: 4,
                status: trocar_shared::EstimateStatus::Tracking.code(),
                ..Default::default()
            };
            vision(&mut estimate);
            arrivals.trocar = Some(Stamped {
                value: estimate,
                arrival_ns: now_ns,
            });
        }
        if let Some(path) = self.path.take() {
            arrivals.path = Some(Stamped {
                value: path,
                arrival_ns: now_ns,
            });
        }
        edit(&mut s);
        let out = self.tick.step(&TickInput {
            now_ns,
            robot: Wait::Sample(s),
            arrivals,
            shutdown: self.shutdown,
            log_failing: false,
        });
        let tau = out.torque.expect("a sample is answered");
        assert!(tau.iter().all(|x| x.is_finite()), "non-finite torque {tau}");
        for i in 0..7 {
            assert!(tau[i].abs() <= self.tick.shaper().limits.effort[i] + 1e-9);
        }
        self.robot.write_command(&tau, out.joint_hold.as_ref()).unwrap();
        while let Ok(r) = self.log.pop() {
            if let LogRecord::Event { event, .. } = r {
                let name = |v: serde_json::Value| v.as_str().unwrap().to_string();
                self.events.push((
                    name(serde_json::json!(event.reason)),
                    name(serde_json::json!(event.reaction)),
                ));
            }
        }
        tau
    }

    fn has(&self, reason: &str, reaction: &str) -> bool {
        self.events.iter().any(|(a, b)| a == reason && b == reaction)
    }
}

#[test]
fn nan_in_the_trocar_estimate_is_a_safe_stop_with_finite_torque() {
    let s = scenario();
    // Vision's estimate arrives as a transport message; the transport's own validation would
    // drop a NaN, so it is injected past it to exercise the supervisor's own check.
    let mut c = config();
    c.trocar.source = trocar_daemon::config::TrocarSource::Transport;
    let mut rig = Rig::new(&c, &s);
    for _ in 0..500 {
        rig.step(|_| {});
    }
    assert_eq!(rig.tick.mode, Mode::Teleop, "{:?}", rig.events);
    let mut prev = rig.step_with(|_| {}, |e| e.position_m[0] = f64::NAN);
    for _ in 0..500 {
        let tau = rig.step(|_| {});
        assert!(
            (tau - prev).amax() <= rig.tick.shaper().limits.step + 1e-9,
            "torque jumped"
        );
        prev = tau;
    }
    assert!(rig.has("non_finite_input", "safe_stop"), "{:?}", rig.events);
    assert_eq!(rig.tick.mode, Mode::SafeStop);
}

#[test]
fn the_stop_ramp_is_marked_shutting_down_and_takes_the_torque_to_zero_without_a_step() {
    let s = scenario();
    let mut rig = Rig::new(&config(), &s);
    for _ in 0..600 {
        rig.step(|_| {});
    }
    assert_eq!(rig.tick.mode, Mode::Teleop, "{:?}", rig.events);
    let mut prev = rig.step(|_| {});
    assert!(prev.amax() > 0.2, "nothing to ramp down: {prev}");
    assert_eq!(rig.tick.safety(), trocar_shared::SafetyState::Ok);
    rig.shutdown = true;
    let step = rig.tick.shaper().limits.step;
    let blend_cycles = (config().safety.blend_s * 1000.0).ceil() as usize;
    let full_stiffness = config().safety.stop_hold_stiffness_nm_rad;
    assert!(full_stiffness > 0.0, "the default hands the arm to the KRC");
    let mut cycles = 0;
    let mut stiffness = 0.0;
    let mut held_at = None;
    while prev.amax() > 0.0 {
        let tau = rig.step(|_| {});
        cycles += 1;
        // The KRC's joint impedance takes over as the torque falls: one set point, the stiffness
        // rising from (almost) nothing to the configured value, never falling back.
        let hold = rig.tick.joint_hold().expect("a hold with every torque of the stop");
        assert_eq!(
            *held_at.get_or_insert(hold.position),
            hold.position,
            "the set point moved"
        );
        assert!(
            hold.stiffness[0] >= stiffness,
            "stiffness fell to {}",
            hold.stiffness[0]
        );
        if cycles == 1 {
            assert!(
                hold.stiffness[0] < 0.01 * full_stiffness,
                "a stiffness step: {}",
                hold.stiffness[0]
            );
        }
        stiffness = hold.stiffness[0];
        assert!(
            (tau - prev).amax() <= step + 1e-9,
            "torque stepped by {}",
            (tau - prev).amax()
        );
        assert_eq!(rig.tick.safety(), trocar_shared::SafetyState::ShuttingDown);
        // What the run's metrics and the report read to end the teleop window.
        assert_eq!(
            rig.tick.last_record.safety,
            trocar_shared::SafetyState::ShuttingDown.code()
        );
        assert!(cycles <= blend_cycles + 1, "still {prev} after {cycles} cycles");
        prev = tau;
    }
    assert!(
        cycles > blend_cycles / 2,
        "the ramp took only {cycles} cycles: a step, not a ramp"
    );
    assert!(
        stiffness >= 0.99 * full_stiffness,
        "the ramp ended at {stiffness} Nm/rad"
    );
}

#[test]
fn a_10_cm_task_path_jump_moves_x_d_at_no_more_than_the_tip_speed_limit() {
    let s = scenario();
    let mut c = config();
    c.operator.source = trocar_daemon::config::OperatorSource::VisionPath;
    let limit = c.operator.max_tip_speed_mps;
    let mut rig = Rig::new(&c, &s);
    let tip = s.initial_tip();
    let path = |dx: f64| {
        let p = |x: f64, y: f64| [tip.x + dx + x, tip.y + y, tip.z];
        trocar_shared::TaskPath::new(
            1,
            trocar_shared::PathKind::Custom,
            1,
            &[p(0.0, 0.0), p(0.02, 0.0), p(0.02, 0.02)],
        )
    };
    let mut steps = Vec::new();
    let mut last = rig.tick.last_record.tip_desired_m;
    let mut run = |rig: &mut Rig, ticks: usize, dx: f64, steps: &mut Vec<f64>| {
        for k in 0..ticks {
            if k % 33 == 0 {
                rig.path = Some(path(dx)); // re-published at 30 Hz
            }
            rig.step(|_| {});
            let now = rig.tick.last_record.tip_desired_m;
            if rig.tick.mode == Mode::Teleop {
                steps.push((0..3).map(|i| (now[i] - last[i]).powi(2)).sum::<f64>().sqrt());
            }
            last = now;
        }
    };
    // Tracing the path: never limited (the limit does not distort normal teleop).
    run(&mut rig, 4000, 0.0, &mut steps);
    assert_eq!(rig.tick.mode, Mode::Teleop, "{:?}", rig.events);
    assert!(!rig.has("desired_speed_limited", "warn"), "{:?}", rig.events);
    let traced: f64 = steps.iter().sum();
    assert!(traced > 0.005, "X_d moved only {traced} m: the path was not traced");
    // The path jumps 10 cm: eq. 15 alone would slew at k₀ · 0.1 m = 2 m/s.
    steps.clear();
    run(&mut rig, 300, 0.10, &mut steps);
    let worst = steps.iter().copied().fold(0.0, f64::max);
    assert!(worst <= limit * 1e-3 * (1.0 + 1e-9), "X_d moved {worst} m in one tick");
    assert!(
        worst > 0.99 * limit * 1e-3,
        "X_d never reached the limit ({worst} m/tick): no jump seen"
    );
    assert!(rig.has("desired_speed_limited", "warn"), "{:?}", rig.events);
}

#[test]
fn the_rcm_guard_acts_from_the_first_teleop_cycle() {
    // The daemon's trocar 3 cm off the shaft: teleop must not run a single settling period
    // with the tool outside the trocar.
    let s = scenario();
    let mut c = config();
    c.trocar.source = trocar_daemon::config::TrocarSource::Fixed;
    let t = s.trocar_position();
    c.trocar.fixed_m = Some([t.x + 0.03, t.y, t.z]);
    let mut rig = Rig::new(&c, &s);
    let mut teleop_cycles = 0;
    for _ in 0..200 {
        rig.step(|_| {});
        if rig.tick.last_record.mode == Mode::Teleop.code() {
            teleop_cycles += 1;
        }
        if rig.tick.mode == Mode::SafeStop {
            break;
        }
    }
    assert!(rig.has("rcm_error", "safe_stop"), "{:?}", rig.events);
    assert!(
        teleop_cycles <= 1,
        "{teleop_cycles} teleop cycles with the tool 3 cm off the trocar"
    );
}

#[test]
fn a_gap_in_the_krc_sequence_longer_than_the_comm_timeout_is_a_safe_stop() {
    // The daemon may be descheduled through a whole link outage and never see a quiet socket;
    // the gap in the KRC's sequence numbers afterwards is the evidence.
    let s = scenario();
    let mut config = config();
    config.robot.comm_timeout_ms = 10.0;
    let mut rig = Rig::new(&config, &s);
    for _ in 0..300 {
        rig.step(|_| {});
    }
    // A gap of 9 lost measurements (9 ms) is within the timeout: counted, no stop.
    rig.step(|s| s.link.lost = 9);
    assert_eq!(rig.tick.mode, Mode::Teleop, "{:?}", rig.events);
    assert!(!rig.has("communication_timeout", "safe_stop"));
    rig.step(|s| s.link.lost = 20);
    assert!(rig.has("communication_timeout", "safe_stop"), "{:?}", rig.events);
    assert_eq!(rig.tick.mode, Mode::SafeStop);
}

#[test]
fn nan_in_the_robot_state_commands_zero_additional_torque() {
    let s = scenario();
    let mut rig = Rig::new(&config(), &s);
    for _ in 0..300 {
        rig.step(|_| {});
    }
    for _ in 0..400 {
        rig.step(|s| s.state.q[2] = f64::NAN);
    }
    assert!(rig.has("non_finite_state", "gravity_comp_hold"), "{:?}", rig.events);
    assert_eq!(rig.tick.safety(), trocar_shared::SafetyState::GravityHold);
    assert!(
        rig.tick.shaper().last().amax() < 1e-9,
        "gravity hold must end at zero additional torque"
    );
}

#[test]
fn approaching_a_joint_limit_stops_before_the_margin_is_crossed() {
    let s = scenario();
    let model = s.nominal.clone();
    // Hands-on (zero commanded torque), so no controller reacts to the injected joint motion
    // and only the joint-limit check is under test.
    let mut c = config();
    c.start.mode = trocar_daemon::config::StartMode::HandsOn;
    let mut rig = Rig::new(&c, &s);
    for _ in 0..300 {
        rig.step(|_| {});
    }
    // Joint 4 (index 3) drifts towards its lower limit at 0.3 rad/s (as if the arm were pushed).
    let lower = model.limits[3].lower;
    let mut offset = 0.0;
    let mut stopped_at = None;
    for _ in 0..3000 {
        offset += 3e-4;
        let mut q3 = 0.0;
        rig.step(|s| {
            s.state.q[3] -= offset;
            s.state.qd[3] -= 0.3;
            q3 = s.state.q[3];
        });
        if rig.tick.mode == Mode::SafeStop {
            stopped_at = Some(q3);
            break;
        }
    }
    let q3 = stopped_at.expect("never stopped");
    let first_stop = rig.events.iter().find(|(_, reaction)| reaction == "safe_stop");
    assert_eq!(
        first_stop.map(|(r, _)| r.as_str()),
        Some("joint_position_limit"),
        "{:?}",
        rig.events
    );
    assert!(q3 >= lower, "stopped only at {q3} (limit {lower})");
    assert!(q3 <= lower + 0.05 + 2e-3, "stopped too early at {q3}");
}

#[test]
fn a_start_outside_the_joint_limits_is_refused_at_start_up() {
    let s = scenario();
    let upper = s.nominal.limits[0].upper;
    let mut rig = Rig::new(&config(), &s);
    rig.step(|s| s.state.q[0] = upper - 0.01);
    assert!(rig.has("startup_joint_limit", "safe_stop"), "{:?}", rig.events);
    assert_eq!(rig.tick.mode, Mode::SafeStop);
}

#[test]
fn config_errors_name_the_field() {
    let base = Path::new(".");
    let err = DaemonConfig::from_toml_str("[safety]\ntorque_rate_nm_per_ms = -1\n", base).unwrap_err();
    assert_eq!(err.field, "safety.torque_rate_nm_per_ms");
    let err = DaemonConfig::from_toml_str("[controller]\nname = \"pid\"\n", base).unwrap_err();
    assert_eq!(err.field, "controller.name");
    assert!(err.rule.contains("ihrcc"));
    let err = DaemonConfig::from_toml_str("[safety]\ntorque_rate = 1.0\n", base).unwrap_err();
    assert!(err.rule.contains("unknown field `torque_rate`"), "{err}");
    assert_eq!(err.field, "safety");
    let err = DaemonConfig::from_toml_str("[trocar]\nmax_age_ms = 100\nstop_age_ms = 50\n", base).unwrap_err();
    assert_eq!(err.field, "trocar.stop_age_ms");
    // Values that would panic at start-up are refused with their field.
    let err = DaemonConfig::from_toml_str("[robot]\nrecv_timeout_ms = 1e30\n", base).unwrap_err();
    assert_eq!(err.field, "robot.recv_timeout_ms");
    let err = DaemonConfig::from_toml_str("[rt]\ncpu = 1024\n", base).unwrap_err();
    assert_eq!(err.field, "rt.cpu");
    let err = DaemonConfig::from_toml_str("[robot]\nkrc_addr = \"192.168.0.20\"\n", base).unwrap_err();
    assert_eq!(err.field, "robot.krc_addr");
    assert!(err.rule.contains("ip:port"), "{err}");
    for bad in ["-1.0", "nan", "61.0"] {
        let err = DaemonConfig::from_toml_str(&format!("[controller]\nentry_hold_s = {bad}\n"), base).unwrap_err();
        assert_eq!(err.field, "controller.entry_hold_s", "{bad}");
        assert!(err.rule.contains("0 = off"), "{err}");
    }
    let err = DaemonConfig::from_toml_str("[controller]\nentry_hold_max_nm = 0.0\n", base).unwrap_err();
    assert_eq!(err.field, "controller.entry_hold_max_nm");
    for bad in ["-1.0", "nan", "5001.0"] {
        let toml = format!("[safety]\nstop_hold_stiffness_nm_rad = {bad}\n");
        let err = DaemonConfig::from_toml_str(&toml, base).unwrap_err();
        assert_eq!(err.field, "safety.stop_hold_stiffness_nm_rad", "{bad}");
        assert!(err.rule.contains("0..=5000"), "{err}");
    }
    assert!(
        DaemonConfig::from_toml_str("[safety]\nstop_hold_stiffness_nm_rad = 0.0\n", base).is_ok(),
        "0 = off"
    );
    let err = DaemonConfig::from_toml_str("[safety]\nstop_hold_max_nm = 0.0\n", base).unwrap_err();
    assert_eq!(err.field, "safety.stop_hold_max_nm");
}

/// A daemon config file and a scenario file that break a rule: the error (one type,
/// `trocar_shared::FieldError`) names the file, the dotted field and the rule, for a value that
/// fails validation, for one that fails to parse, and for a file that cannot be read.
#[test]
fn config_and_scenario_files_name_the_file_field_and_rule() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("field-errors-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let write = |name: &str, text: &str| {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let check = |err: trocar_shared::FieldError, path: &Path, field: &str, rule: &str| {
        assert_eq!(err.file.as_deref(), Some(path), "{err}");
        assert_eq!(err.field, field, "{err}");
        assert!(err.rule.starts_with(rule), "{err}");
        let shown = err.to_string();
        let want = format!(
            "{}: {field}{}{rule}",
            path.display(),
            if field.is_empty() { "" } else { ": " }
        );
        assert!(shown.starts_with(&want), "got {shown:?}, want {want:?}…");
    };

    // Daemon config: a value out of range, a value of the wrong type, an unknown key, a rule of
    // the nested transport config, a missing file.
    let bad = write("blend.toml", "[safety]\nblend_s = 0.0\n");
    check(
        DaemonConfig::load(&bad).unwrap_err(),
        &bad,
        "safety.blend_s",
        "must be a finite number > 0 (got 0)",
    );
    let bad = write("type.toml", "[run]\nlog_every = \"often\"\n");
    check(
        DaemonConfig::load(&bad).unwrap_err(),
        &bad,
        "run.log_every",
        "invalid type",
    );
    let bad = write("unknown.toml", "[safety]\nblend = 1.0\n");
    check(
        DaemonConfig::load(&bad).unwrap_err(),
        &bad,
        "safety",
        "unknown field `blend`",
    );
    let bad = write("transport.toml", "[transport.udp.ports]\ntask_path = 0\n");
    check(
        DaemonConfig::load(&bad).unwrap_err(),
        &bad,
        "transport.udp.ports.task_path",
        "must be 1..=65535",
    );
    let missing = dir.join("missing.toml");
    let err = DaemonConfig::load(&missing).unwrap_err();
    let os = std::fs::read_to_string(&missing).unwrap_err().to_string();
    check(err.clone(), &missing, "", &os);
    assert_eq!(err.rule, os, "the OS error once, nothing added");

    // Scenario: a value out of range and a value of the wrong type.
    let teleop =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/001_teleop.toml")).unwrap();
    assert!(teleop.contains("trocar_mass_kg = 0.2") && teleop.contains("insertion_depth_m = 0.10"));
    let bad = write(
        "massless.toml",
        &teleop.replace("trocar_mass_kg = 0.2", "trocar_mass_kg = 0.0"),
    );
    check(
        Scenario::from_file(&bad).unwrap_err(),
        &bad,
        "wall.trocar_mass_kg",
        "must be > 0 (got 0)",
    );
    let bad = write(
        "deep.toml",
        &teleop.replace("insertion_depth_m = 0.10", "insertion_depth_m = \"deep\""),
    );
    check(
        Scenario::from_file(&bad).unwrap_err(),
        &bad,
        "trocar.insertion_depth_m",
        "invalid type",
    );
    let _ = std::fs::remove_dir_all(&dir);
}
