//! The full loop body allocates nothing: 10 000 iterations of the daemon's own `run::cycle` —
//! robot read (in-process simulator) → inputs (iceoryx2 subscribers) → controller (`ihrcc`,
//! teleop) → supervisor → torque shaping → telemetry into the publisher ring → log push → the
//! replay record into the recorder's ring — plus FRI measurement decode and command encode
//! (pre-filled packet), under the shared counting global allocator (per thread). Its own test binary,
//! so the allocator applies only here. (iceoryx2 `publish()` allocates once per call, which is why
//! telemetry and replies leave through `TransportIo`'s publisher thread.) A second test runs
//! the same body on the hardware path — FRI over a real UDP socket against the KRC emulator on
//! its own thread, vision's estimates through authenticated UDP subscribers — and through the
//! stop ramp.

use std::path::Path;
use trocar_daemon::inputs::TransportIo;
use trocar_daemon::log::log_ring;
use trocar_daemon::replay::start_recorder;
use trocar_daemon::run::cycle;
use trocar_daemon::{DaemonConfig, Robot, SimRobot, Tick};
use trocar_fri::codec::{FriState, MsrPacket, CMD_SIZE, MSR_ID, MSR_SIZE};
use trocar_fri::remote::FriRemote;
use trocar_sim::{Scenario, World};

#[path = "../../test-support/counting_alloc.rs"]
mod counting_alloc;
#[path = "../../test-support/keys.rs"]
mod keys;
use counting_alloc::{allocations, assert_counter_sees_allocations};

#[test]
fn ten_thousand_cycles_of_the_full_loop_body_allocate_nothing() {
    assert_counter_sees_allocations();
    let scenario =
        Scenario::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/001_teleop.toml")).unwrap();
    let mut config = DaemonConfig::in_process_teleop();
    config.transport.iceoryx2.service_prefix = format!("dtnoalloc{}", std::process::id());
    let mut io = TransportIo::new(&config.transport).unwrap();
    let (producer, mut consumer) = log_ring(1 << 15);
    let mut robot = SimRobot::new(World::new(&scenario).unwrap(), false);
    let mut tick = Tick::new(&config, &scenario, producer, robot.period_s()).unwrap();
    let replay_dir = std::env::temp_dir().join(format!("trocar-noalloc-{}", std::process::id()));
    std::fs::create_dir_all(&replay_dir).unwrap();
    let (mut replay, recorder) = start_recorder(&replay_dir).unwrap();
    let mut seq = 0;

    // A pre-filled FRI measurement: command mode, drives on.
    let mut msr = MsrPacket::default();
    msr.head.packet_size = MSR_SIZE as u16;
    msr.head.datagram_id = MSR_ID;
    msr.intf.state = FriState::Command.to_wire();
    msr.intf.quality = 3;
    msr.robot.power = 0x7F;
    let mut msr_bytes = [0u8; MSR_SIZE];
    msr.encode(&mut msr_bytes);
    let mut remote = FriRemote::new();
    let mut cmd_bytes = [0u8; CMD_SIZE];

    // Allocations per stage, so a failure names the stage.
    let mut stages = [0usize; 2];
    let mut body = |tick: &mut Tick, robot: &mut SimRobot, io: &mut TransportIo, stages: &mut [usize; 2]| {
        let a0 = allocations();
        cycle(robot, Some(io), tick, Some(&mut replay), &mut seq, false).unwrap();
        let a1 = allocations();
        let decoded = MsrPacket::decode(&msr_bytes).unwrap();
        remote.observe(&decoded);
        let cmd = remote.answer(&decoded, &tick.shaper().last().into());
        cmd.encode(&mut cmd_bytes);
        let a2 = allocations();
        for (s, d) in stages.iter_mut().zip([a1 - a0, a2 - a1]) {
            *s += d;
        }
    };
    // Warm-up: iceoryx2 and the controllers settle their one-time set-up.
    for _ in 0..500 {
        body(&mut tick, &mut robot, &mut io, &mut [0; 2]);
    }
    let mut events = Vec::with_capacity(64);
    while let Ok(r) = consumer.pop() {
        if let trocar_daemon::log::LogRecord::Event { event, .. } = r {
            events.push(event);
        }
    }
    let before = allocations();
    let mut teleop_cycles = 0u32;
    for k in 0..10_000 {
        body(&mut tick, &mut robot, &mut io, &mut stages);
        teleop_cycles += u32::from(tick.mode == trocar_shared::Mode::Teleop);
        if k % 1000 == 0 {
            // The writer's side drains on another thread in the daemon; here, between cycles.
            let during = allocations();
            while let Ok(r) = consumer.pop() {
                if let (trocar_daemon::log::LogRecord::Event { event, .. }, true) =
                    (r, events.len() < events.capacity())
                {
                    events.push(event);
                }
            }
            assert_eq!(allocations(), during);
        }
    }
    let allocated = allocations() - before;
    // The controller ran for most of the counted cycles; on the elastic default plant the
    // scripted 001 path with the paper's ihrcc gains can end in a joint-limit stop after ≈ 6 s
    // (a Controllers II finding), and then the stop path (hold PD) is counted too.
    assert!(
        teleop_cycles >= 5000,
        "the controller ran in only {teleop_cycles} of 10 000 counted cycles; events {events:?}"
    );
    assert!(tick.stats.ticks >= 10_000);
    assert_eq!(
        allocated, 0,
        "{allocated} allocations in 10 000 cycles (run::cycle, FRI decode and encode: {stages:?})"
    );
    let dropped = replay.dropped;
    drop(replay);
    let written = recorder.join().unwrap().unwrap();
    // The recorder thread may be descheduled on a loaded machine: its ring then drops (and
    // counts) rather than block the loop.
    assert_eq!(
        written + dropped,
        10_500,
        "every cycle was recorded or counted as dropped"
    );
    assert!(written > 0);
    std::fs::remove_dir_all(&replay_dir).ok();
}

#[test]
fn the_vision_path_in_the_tick_allocates_nothing() {
    // Vision in the loop: trocar estimates and the AR path arrive over iceoryx2 (published by
    // this test between cycles, outside the counted region: `publish()` allocates), the operator
    // traces the path, the latency of each new estimate is recorded.
    assert_counter_sees_allocations();
    let scenario =
        Scenario::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/001_teleop.toml")).unwrap();
    let mut config = DaemonConfig::in_process_teleop();
    config.trocar.source = trocar_daemon::config::TrocarSource::Transport;
    config.operator.source = trocar_daemon::config::OperatorSource::VisionPath;
    config.transport.iceoryx2.service_prefix = format!("dtnoallocv{}", std::process::id());
    let mut io = TransportIo::new(&config.transport).unwrap();
    let (producer, mut consumer) = log_ring(1 << 15);
    let mut robot = SimRobot::new(World::new(&scenario).unwrap(), false);
    let mut tick = Tick::new(&config, &scenario, producer, robot.period_s()).unwrap();
    let mut seq = 0;
    let vision = trocar_shared::Transport::new(&config.transport).unwrap();
    let mut estimates = vision.publisher::<trocar_shared::TrocarEstimate>().unwrap();
    let mut paths = vision.publisher::<trocar_shared::TaskPath>().unwrap();
    let trocar: [f64; 3] = scenario.trocar_position().into();
    let tip = scenario.initial_tip();
    let publish = |estimates: &mut trocar_shared::Publisher<_>, paths: &mut trocar_shared::Publisher<_>, k: u64| {
        let now = trocar_shared::clock::monotonic_ns();
        estimates
            .publish(&trocar_shared::TrocarEstimate {
                capture_ns: now,
                frame_seq: k + 1,
                position_m: trocar,
                position_std_m: [0.0005; 3],
                markers_used: 20,
                status: trocar_shared::EstimateStatus::Tracking.code(),
                // A periodic respiratory model (1 mm, 4 s): the tick evaluates it at its horizon.
                breathing: trocar_shared::messages::BreathingModel {
                    kind: trocar_shared::respiration::MODEL_PERIODIC,
                    harmonics: 2,
                    omega_rad_s: std::f64::consts::FRAC_PI_2,
                    mean_m: trocar,
                    cos_m: [[0.0, 0.0, 0.001], [0.0, 0.0, 0.0002], [0.0; 3], [0.0; 3]],
                    std_m: 1e-4,
                    ..Default::default()
                },
                ..Default::default()
            })
            .unwrap();
        let p = |dx: f64, dy: f64| [tip.x + dx, tip.y + dy, tip.z];
        paths
            .publish(&trocar_shared::TaskPath::new(
                1,
                trocar_shared::PathKind::Custom,
                now,
                &[p(0.0, 0.0), p(0.02, 0.0), p(0.02, 0.02)],
            ))
            .unwrap();
    };
    let mut one_cycle = |tick: &mut Tick, robot: &mut SimRobot, io: &mut TransportIo| -> usize {
        let a0 = allocations();
        cycle(robot, Some(io), tick, None, &mut seq, false).unwrap();
        allocations() - a0
    };
    for k in 0..500 {
        if k % 10 == 0 {
            publish(&mut estimates, &mut paths, k);
        }
        one_cycle(&mut tick, &mut robot, &mut io);
    }
    while consumer.pop().is_ok() {}
    let mut allocated = 0;
    for k in 500..10_500 {
        if k % 10 == 0 {
            publish(&mut estimates, &mut paths, k);
        }
        allocated += one_cycle(&mut tick, &mut robot, &mut io);
        if k % 1000 == 0 {
            while consumer.pop().is_ok() {}
        }
    }
    assert_eq!(tick.mode, trocar_shared::Mode::Teleop, "teleop must have been running");
    assert!(
        tick.stats.vision.capture_to_torque.count() > 500,
        "estimates were not used"
    );
    assert!(
        tick.last_record.path_deviation_m.is_finite(),
        "the operator was not on the vision path"
    );
    assert_eq!(
        allocated, 0,
        "{allocated} allocations in 10 000 ticks with vision in the loop"
    );
}

/// The FRI robot over a loopback UDP socket (the KRC emulator on another thread), the UDP
/// subscribers verifying vision's HMAC-signed estimates, and the stop ramp: nothing allocates.
#[test]
fn the_fri_robot_path_udp_subscribers_and_the_stop_ramp_allocate_nothing() {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    use std::time::Duration;
    use trocar_daemon::config::{Backend, TrocarSource};
    use trocar_daemon::FriRobot;
    use trocar_sim::fri_emulator::{run_emulator, EmulatorConfig, Faults};

    assert_counter_sees_allocations();
    let scenario =
        Scenario::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/001_teleop.toml")).unwrap();
    let dir = std::env::temp_dir().join(format!("trocar-noalloc-fri-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let transport = keys::keyed_udp_transport(&dir);
    let mut config = DaemonConfig::in_process_teleop();
    config.robot.backend = Backend::Fri;
    config.trocar.source = TrocarSource::Transport;
    config.run.transport = true;
    config.transport = trocar_shared::Config::from_toml(&transport).unwrap();
    let mut io = TransportIo::new(&config.transport).unwrap();
    let mut robot = FriRobot::bind("127.0.0.1:0".parse().unwrap(), Duration::from_millis(250), None, 1e-3).unwrap();
    let daemon_addr = robot.local_addr().unwrap();

    // The KRC and vision, each on its own thread (the counter counts this thread only).
    let stop = Arc::new(AtomicBool::new(false));
    let krc = {
        let (scenario, stop) = (scenario.clone(), stop.clone());
        std::thread::spawn(move || {
            let config = EmulatorConfig {
                remote: daemon_addr,
                duration_s: None,
                fallback_misses: 100,
                command_after_s: 0.0,
                faults: Faults::default(),
            };
            run_emulator(&scenario, &config, |_| {}, |_| {}, || stop.load(Ordering::Relaxed)).unwrap()
        })
    };
    let vision = {
        let (stop, transport) = (stop.clone(), config.transport.clone());
        let trocar: [f64; 3] = scenario.trocar_position().into();
        std::thread::spawn(move || {
            let t = trocar_shared::Transport::new(&transport).unwrap();
            let mut p = t.publisher::<trocar_shared::TrocarEstimate>().unwrap();
            let mut k = 0;
            while !stop.load(Ordering::Relaxed) {
                k += 1;
                let _ = p.publish(&trocar_shared::TrocarEstimate {
                    capture_ns: trocar_shared::clock::monotonic_ns(),
                    frame_seq: k,
                    position_m: trocar,
                    position_std_m: [0.0005; 3],
                    markers_used: 20,
                    status: trocar_shared::EstimateStatus::Tracking.code(),
                    ..Default::default()
                });
                // vision's frame rate (pacing a sender, not synchronising)
                std::thread::sleep(Duration::from_millis(33));
            }
        })
    };

    let (producer, mut consumer) = log_ring(1 << 15);
    let mut tick = Tick::new(&config, &scenario, producer, 1e-3).unwrap();
    let mut seq = 0;
    let drain = |consumer: &mut rtrb::Consumer<trocar_daemon::log::LogRecord>| while consumer.pop().is_ok() {};
    // Warm-up: sockets, the first MSR latching the KRC, teleop entry on the first estimate.
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    while tick.mode != trocar_shared::Mode::Teleop {
        cycle(&mut robot, Some(&mut io), &mut tick, None, &mut seq, false).unwrap();
        drain(&mut consumer);
        assert!(std::time::Instant::now() < deadline, "never reached teleop");
    }
    for _ in 0..500 {
        cycle(&mut robot, Some(&mut io), &mut tick, None, &mut seq, false).unwrap();
    }
    drain(&mut consumer);

    let before = allocations();
    let mut teleop = 0u32;
    let mut fresh_trocar = 0u32;
    for k in 0..3000 {
        cycle(&mut robot, Some(&mut io), &mut tick, None, &mut seq, false).unwrap();
        teleop += u32::from(tick.mode == trocar_shared::Mode::Teleop);
        fresh_trocar += u32::from(tick.safety() == trocar_shared::SafetyState::Ok);
        if k % 500 == 0 {
            drain(&mut consumer);
        }
    }
    let in_teleop = allocations() - before;
    // The stop ramp, as at the end of a run: the torque blends to zero.
    let ramp_start = allocations();
    let mut ramp = 0;
    while tick.shaper().last().amax() > 0.0 && ramp < 2000 {
        cycle(&mut robot, Some(&mut io), &mut tick, None, &mut seq, true).unwrap();
        ramp += 1;
    }
    let in_ramp = allocations() - ramp_start;
    stop.store(true, Ordering::Relaxed);
    let report = krc.join().unwrap();
    vision.join().unwrap();
    std::fs::remove_dir_all(&dir).ok();

    assert!(teleop >= 2900, "teleop in only {teleop} of 3000 counted cycles");
    assert!(
        fresh_trocar >= 2900,
        "vision's estimates kept the trocar fresh in only {fresh_trocar} cycles"
    );
    assert!(tick.counters.trocar_rejected_quality + tick.counters.trocar_rejected_motion == 0);
    assert!(
        ramp > 100 && tick.shaper().last().amax() == 0.0,
        "ramp of {ramp} cycles did not reach zero"
    );
    assert!(
        report.cmd_cycles > 3000,
        "the KRC commanded only {} cycles",
        report.cmd_cycles
    );
    assert_eq!(in_teleop, 0, "{in_teleop} allocations in 3000 FRI/UDP cycles");
    assert_eq!(in_ramp, 0, "{in_ramp} allocations in the {ramp}-cycle stop ramp");
}
