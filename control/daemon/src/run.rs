//! The daemon's driver: the run folder (config snapshot, `log.mcap`, `events.jsonl`,
//! `metrics.json`), the writer thread, the RT setup and the loop itself.

use super::config::{Backend, DaemonConfig};
use super::inputs::TransportIo;
use super::log::{log_ring, LogRecord};
use super::replay::{start_recorder, ReplayProducer};
use super::robot::{FriRobot, LinkStatus, Robot, SimRobot, Wait};
use super::tick::Tick;
use super::tick_io::{Arrivals, ReplayRecord, TickInput};
use super::writer::{mode_name, run_writer, WriterOutput};
use anyhow::{anyhow, Context, Result};
use serde_json::json;
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use trocar_shared::clock::monotonic_ns;
use trocar_shared::{Mode, SafetyState};
use trocar_sim::metrics::Stats;
use trocar_sim::{Scenario, World};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Ask a running daemon loop (in this process) to finish.
pub fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}

/// Whether SIGINT/SIGTERM (or [`request_stop`]) arrived.
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// SIGINT/SIGTERM set the stop flag (the loop finishes its run folder) instead of killing.
pub fn install_signal_handlers() {
    // SAFETY: the handler only stores to an atomic (async-signal-safe).
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

/// One iteration of the loop: wait for the robot (the loop's clock), read the tick's clock and
/// the transport once, tick, write the torque, hand telemetry and replies to the publisher
/// thread and the tick's record to the replay recorder. Returns the link status of a sample.
/// Allocation-free and non-blocking but for the robot wait (tests/daemon_no_alloc.rs).
pub fn cycle(
    robot: &mut dyn Robot,
    mut io: Option<&mut TransportIo>,
    tick: &mut Tick,
    replay: Option<&mut ReplayProducer>,
    seq: &mut u64,
    shutdown: bool,
) -> std::io::Result<Option<LinkStatus>> {
    let wait = robot.wait_state()?;
    let link = match &wait {
        Wait::Sample(sample) if sample.link.duplicate => {
            // Answer every measurement, but step the controller once per cycle.
            robot.write_torque(&tick.shaper().last())?;
            return Ok(Some(sample.link));
        }
        Wait::Sample(sample) => Some(sample.link),
        Wait::Silence { .. } => None,
    };
    // The tick's clock and its transport inputs, read here once: the tick itself reads neither,
    // so the replay record below reproduces it exactly.
    let t0 = monotonic_ns();
    let arrivals = match (&wait, io.as_deref_mut()) {
        (Wait::Sample(_), Some(io)) => io.poll(),
        _ => Arrivals::default(),
    };
    let input = TickInput {
        now_ns: t0,
        robot: wait,
        arrivals,
        shutdown,
    };
    let out = tick.step(&input);
    if let (Some(tau), Wait::Sample(sample)) = (&out.torque, &wait) {
        let write = robot.write_torque(tau);
        let t1 = monotonic_ns();
        tick.stats
            .record(t1 - t0, sample.wakeup_late_ns, t1 > sample.deadline_ns);
        tick.torque_written(t1);
        if let Err(e) = write {
            eprintln!("warning: torque write failed: {e}");
        }
    }
    if let Some(io) = io {
        io.send_output(&out);
    }
    if let Some(replay) = replay {
        replay.push(ReplayRecord {
            seq: *seq,
            input,
            torque: out.torque.map(Into::into),
        });
    }
    *seq += 1;
    Ok(link)
}

/// What a finished run left behind.
#[derive(Debug)]
pub struct RunSummary {
    pub dir: PathBuf,
    pub metrics: serde_json::Value,
}

/// Run the daemon until `run.duration_s` passes or SIGINT/SIGTERM. `on_ready` is called once
/// the robot side is bound (with the FRI address for the FRI backend).
pub fn run_daemon(config: &DaemonConfig, on_ready: impl FnOnce(Option<SocketAddr>)) -> Result<RunSummary> {
    let scenario = Scenario::from_file(&config.robot.scenario).map_err(|e| anyhow!("robot.scenario: {e}"))?;
    let dir = config.run.dir.clone();
    std::fs::create_dir_all(&dir).with_context(|| format!("run.dir {}", dir.display()))?;
    std::fs::write(dir.join("config.toml"), config.to_toml())?;
    std::fs::write(dir.join("scenario.toml"), &scenario.source)?;

    let (producer, consumer) = log_ring(config.run.log_ring_capacity);
    let writer_dir = dir.clone();
    let mcap = config.run.mcap;
    let writer = std::thread::Builder::new()
        .name("trocar-log-writer".into())
        .spawn(move || run_writer(consumer, writer_dir, mcap))?;

    let mut robot: Box<dyn Robot> = match config.robot.backend {
        Backend::Fri => {
            let addr: SocketAddr = config.robot.fri_bind.parse().context("robot.fri_bind")?;
            let timeout = Duration::from_secs_f64(config.robot.recv_timeout_ms * 1e-3);
            let krc = config
                .robot
                .krc_addr
                .as_deref()
                .map(str::parse)
                .transpose()
                .context("robot.krc_addr")?;
            let period_s = 1.0 / scenario.spec.rates.control_hz;
            let robot =
                FriRobot::bind(addr, timeout, krc, period_s).with_context(|| format!("bind FRI port {addr}"))?;
            on_ready(Some(robot.local_addr()?));
            Box::new(robot)
        }
        Backend::Sim => {
            let world = World::new(&scenario).map_err(|e| anyhow!("robot.scenario: {e}"))?;
            on_ready(None);
            Box::new(SimRobot::new(world, true))
        }
    };
    let mut io = if config.run.transport {
        Some(TransportIo::new(&config.transport)?)
    } else {
        None
    };
    let dt = 1.0 / scenario.spec.rates.control_hz;
    let mut tick = Tick::new(config, &scenario, producer, dt)?;
    let mut recorder = match config.run.record_inputs {
        true => Some(start_recorder(&dir)?),
        false => None,
    };
    let rt = super::rt::apply(&config.rt);
    install_signal_handlers();

    let start = monotonic_ns();
    let end = config.run.duration_s.map(|d| start + (d * 1e9) as u64);
    let mut link = LinkStatus::default();
    let mut seq = 0u64;
    while !STOP.load(Ordering::Relaxed) && end.is_none_or(|e| monotonic_ns() < e) {
        let replay = recorder.as_mut().map(|(r, _)| r);
        if let Some(l) = cycle(robot.as_mut(), io.as_mut(), &mut tick, replay, &mut seq, false)? {
            link = l;
        }
    }
    let wall_s = (monotonic_ns() - start) as f64 * 1e-9;
    let final_mode = tick.mode;
    // Stopping: keep answering the robot while the torque ramps to zero over the blend time
    // (bounded: a robot that went silent ends it).
    let ramp_end = monotonic_ns() + ((config.safety.blend_s + 0.5) * 1e9) as u64;
    while link.commanding && tick.shaper().last().amax() > 0.0 && monotonic_ns() < ramp_end {
        let replay = recorder.as_mut().map(|(r, _)| r);
        if let Some(l) = cycle(robot.as_mut(), io.as_mut(), &mut tick, replay, &mut seq, true)? {
            link = l;
        }
    }

    let final_stats = tick.stats_record(&link);
    tick.log.push(LogRecord::Stats(final_stats));
    let loop_json = json!({
        "compute_us": tick.stats.compute.summary(),
        "wakeup_jitter_us": tick.stats.wakeup.summary(),
        "missed_deadlines": tick.stats.missed_deadlines,
        "ticks": tick.stats.ticks,
        "vision_latency": tick.stats.vision.json(),
    });
    let torque_json = json!({
        "peak_abs_nm": tick.shaper().peak_abs,
        "peak_step_nm": tick.shaper().peak_step,
        "rate_limit_step_nm": tick.shaper().limits.step,
    });
    let counters = tick.counters;
    let transport_drops = io.as_ref().map(|io| io.drops_json());
    let replay_json = match recorder.take() {
        Some((replay, handle)) => {
            let dropped = replay.dropped;
            drop(replay);
            let written = handle.join().map_err(|_| anyhow!("replay recorder panicked"))??;
            json!({ "file": super::replay::REPLAY_FILE, "records": written, "dropped": dropped })
        }
        None => json!(null),
    };
    let log_dropped = tick.log.dropped;
    drop(tick); // closes the ring: the writer drains and finishes
    let out = writer.join().map_err(|_| anyhow!("log writer panicked"))??;

    let mut metrics = metrics_json(
        config,
        &out,
        wall_s,
        loop_json,
        torque_json,
        &counters,
        final_mode,
        log_dropped,
        &rt,
    );
    metrics["transport_drops"] = transport_drops.unwrap_or_default();
    metrics["replay"] = replay_json;
    write_cycles_csv(&out, &dir.join("cycles.csv"))?;
    std::fs::write(dir.join("metrics.json"), serde_json::to_string_pretty(&metrics)?)?;
    Ok(RunSummary { dir, metrics })
}

#[allow(clippy::too_many_arguments)]
fn metrics_json(
    config: &DaemonConfig,
    out: &WriterOutput,
    wall_s: f64,
    loop_json: serde_json::Value,
    torque_json: serde_json::Value,
    counters: &super::tick::TickCounters,
    final_mode: Mode,
    log_dropped: u64,
    rt: &super::rt::RtReport,
) -> serde_json::Value {
    // Teleoperation ends where the stop ramp begins (the operator no longer commands the tip).
    let teleop: Vec<_> = out
        .cycles
        .iter()
        .filter(|c| c.mode == Mode::Teleop.code() && c.safety != SafetyState::ShuttingDown.code())
        .collect();
    let tip: Vec<f64> = teleop.iter().map(|c| c.tip_error_m).collect();
    let rcm: Vec<f64> = teleop.iter().map(|c| c.rcm_error_m).collect();
    let path: Vec<f64> = teleop
        .iter()
        .map(|c| c.path_deviation_m)
        .filter(|d| d.is_finite())
        .collect();
    let (teleop_s, window) = match (teleop.first(), teleop.last()) {
        (Some(a), Some(b)) => (b.time_s - a.time_s, json!([a.mono_ns, b.mono_ns])),
        _ => (0.0, json!(null)),
    };
    let mut reasons: BTreeMap<String, u64> = BTreeMap::new();
    let mut reactions: BTreeMap<String, u64> = BTreeMap::new();
    for (e, _) in &out.events {
        let name = |v: serde_json::Value| v.as_str().unwrap_or("?").to_string();
        *reasons.entry(name(json!(e.reason))).or_default() += 1;
        *reactions.entry(name(json!(e.reaction))).or_default() += 1;
    }
    json!({
        "controller": config.controller.name,
        "backend": config.robot.backend,
        "wall_time_s": wall_s,
        "final_mode": mode_name(final_mode.code()),
        "teleop": {
            "duration_s": teleop_s,
            "mono_ns": window,
            "tip_error_m": Stats::of(&tip),
            "rcm_error_m": Stats::of(&rcm),
            "path_deviation_m": if path.is_empty() { json!(null) } else { json!(Stats::of(&path)) },
        },
        "loop": loop_json,
        "torque": torque_json,
        "link": counters,
        "events": reasons,
        "reactions": reactions,
        "first_events": out.events.iter().take(20).map(|(e, m)| {
            let mut v = serde_json::to_value(e).unwrap_or_default();
            v["mode"] = json!(mode_name(*m));
            v
        }).collect::<Vec<_>>(),
        "registrations": out.registrations,
        "blackbox_dumps": out.blackbox_dumps,
        "log_dropped": log_dropped,
        "stats": out.stats,
        "rt": rt,
    })
}

/// The logged cycles (every `run.log_every`-th) as CSV, for analysis beside the MCAP log;
/// `mono_ns` is CLOCK_MONOTONIC, to align with other processes' records.
fn write_cycles_csv(out: &WriterOutput, path: &Path) -> Result<()> {
    use std::fmt::Write as _;
    let mut s = String::from(
        "time_s,mono_ns,mode,safety,tip_x,tip_y,tip_z,tip_desired_x,tip_desired_y,tip_desired_z,trocar_x,trocar_y,\
         trocar_z,tip_error_m,rcm_error_m,path_deviation_m,swivel_rad\n",
    );
    for c in &out.cycles {
        let v = |a: &[f64; 3]| format!("{:.7},{:.7},{:.7}", a[0], a[1], a[2]);
        let _ = writeln!(
            s,
            "{:.4},{},{},{},{},{},{},{:.8},{:.8},{:.8},{:.6}",
            c.time_s,
            c.mono_ns,
            mode_name(c.mode),
            super::writer::safety_name(c.safety),
            v(&c.tip_m),
            v(&c.tip_desired_m),
            v(&c.trocar_m),
            c.tip_error_m,
            c.rcm_error_m,
            c.path_deviation_m,
            c.swivel_rad
        );
    }
    std::fs::write(path, s).with_context(|| format!("write {}", path.display()))
}
