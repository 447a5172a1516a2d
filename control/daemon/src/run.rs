//! The daemon's driver: the run folder (a new one per run: config snapshot, `log.mcap`,
//! `events.jsonl`, `cycles.csv`, `metrics.json`), the writer thread, the RT setup and the loop
//! itself.

use super::config::{Backend, DaemonConfig};
use super::inputs::TransportIo;
use super::log::{log_ring, LogRecord};
use super::metrics::{ReplayMetrics, RunMetrics, TorqueMetrics};
use super::replay::{start_recorder, ReplayProducer};
use super::robot::{FriRobot, LinkStatus, Robot, SimRobot, Wait};
use super::scene::RobotScene;
use super::tick::Tick;
use super::tick_io::{Arrivals, ReplayRecord, TickInput};
use super::writer::{mode_name, Writer, WriterSetup};
use anyhow::{anyhow, Context, Result};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use trocar_recording::RecordingInfo;
use trocar_shared::clock::monotonic_ns;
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

/// A file grown past RLIMIT_FSIZE fails its write with EFBIG — a write error, the writer's
/// `log_write_failed` — instead of SIGXFSZ killing the daemon with the arm under its control.
pub fn ignore_file_size_signal() {
    // SAFETY: setting a signal's disposition to SIG_IGN.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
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
            robot.write_command(&tick.shaper().last(), tick.joint_hold().as_ref())?;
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
    // The writer threads' state, read here so a replay sees what the tick saw.
    let log_failing = tick.log.health.failing() || replay.as_deref().is_some_and(|r| r.health.failing());
    let input = TickInput {
        now_ns: t0,
        robot: wait,
        arrivals,
        shutdown,
        log_failing,
    };
    let out = tick.step(&input);
    if let (Some(tau), Wait::Sample(sample)) = (&out.torque, &wait) {
        let write = robot.write_command(tau, out.joint_hold.as_ref());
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
    /// metrics.json.
    pub record: RunMetrics,
    /// The same as written to the file (JSON), for callers that read it by key.
    pub metrics: serde_json::Value,
}

/// What the recording carries: the robot drawn from the scenario's URDF, the run's config,
/// scenario and URDF as attachments, the software version and controller as metadata.
fn writer_setup(config: &DaemonConfig, scenario: &Scenario) -> Result<WriterSetup> {
    let robot = &scenario.spec.robot;
    let urdf = match robot.urdf.as_str() {
        "builtin:lwr4plus" => trocar_model::LWR4PLUS_URDF.to_string(),
        file => {
            let path = scenario.base_dir.join(file);
            std::fs::read_to_string(&path).with_context(|| format!("robot.urdf: read {}", path.display()))?
        }
    };
    let scene = RobotScene::new(&scenario.nominal, &urdf, &robot.base)?;
    let metadata = [
        ("software", concat!("trocar ", env!("CARGO_PKG_VERSION")).to_string()),
        ("controller", config.controller.name.as_str().to_string()),
        ("scenario", config.robot.scenario.display().to_string()),
        ("backend", format!("{:?}", config.robot.backend).to_lowercase()),
        ("base_frame", robot.base.clone()),
        ("urdf", robot.urdf.clone()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let attachments = vec![
        (
            "config.toml".into(),
            "application/toml".into(),
            config.to_toml().into_bytes(),
        ),
        (
            "scenario.toml".into(),
            "application/toml".into(),
            scenario.source.clone().into_bytes(),
        ),
        ("robot.urdf".into(), "application/xml".into(), urdf.into_bytes()),
    ];
    Ok(WriterSetup {
        mcap: config.run.mcap,
        live: config.run.live,
        scene: Some(scene),
        info: RecordingInfo { metadata, attachments },
    })
}

/// Run the daemon until `run.duration_s` passes or SIGINT/SIGTERM. `on_ready` is called once
/// the robot side is bound (with the FRI address for the FRI backend).
pub fn run_daemon(config: &DaemonConfig, on_ready: impl FnOnce(Option<SocketAddr>)) -> Result<RunSummary> {
    ignore_file_size_signal();
    let scenario = Scenario::from_file(&config.robot.scenario).map_err(|e| anyhow!("robot.scenario: {e}"))?;
    let dir = claim_run_dir(&config.run.dir)?;
    if dir != config.run.dir {
        eprintln!(
            "run.dir {} holds an earlier run: this run writes to {} (nothing is overwritten)",
            config.run.dir.display(),
            dir.display()
        );
    }
    for (name, text) in [
        ("config.toml", config.to_toml()),
        ("scenario.toml", scenario.source.clone()),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, text).with_context(|| format!("write {}", path.display()))?;
    }

    let (producer, consumer) = log_ring(config.run.log_ring_capacity);
    let writer = Writer::create(&dir, writer_setup(config, &scenario)?, producer.health.clone())?;
    if let Some(url) = writer.live_url() {
        println!("{}", trocar_recording::live_announcement(&url));
    }
    let writer = std::thread::Builder::new()
        .name("trocar-log-writer".into())
        .spawn(move || writer.run(consumer))?;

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

    flush_blackbox(&mut tick);
    let final_stats = tick.stats_record(&link);
    tick.log.push(LogRecord::Stats(final_stats));
    let timing = tick.stats.summary();
    let shaper = tick.shaper();
    let torque = TorqueMetrics {
        peak_abs_nm: shaper.peak_abs,
        peak_step_nm: shaper.peak_step,
        rate_limit_step_nm: shaper.limits.step,
    };
    let counters = tick.counters;
    let transport_drops = io.as_ref().map(|io| io.drops());
    let replay = match recorder.take() {
        Some((replay, handle)) => {
            let (dropped, health) = (replay.dropped, replay.health.clone());
            drop(replay);
            let records = handle.join().map_err(|_| anyhow!("replay recorder panicked"))??;
            Some(ReplayMetrics {
                file: super::replay::REPLAY_FILE.to_string(),
                records,
                dropped,
                write_errors: health.errors(),
            })
        }
        None => None,
    };
    let log_dropped = tick.log.dropped;
    drop(tick); // closes the ring: the writer drains and finishes
    let out = writer.join().map_err(|_| anyhow!("log writer panicked"))?;

    let record = RunMetrics {
        controller: config.controller.name,
        backend: config.robot.backend,
        wall_time_s: wall_s,
        final_mode: mode_name(final_mode.code()).to_string(),
        teleop: out.teleop.summary(),
        timing,
        torque,
        link: counters,
        events: out.events_by_reason,
        reactions: out.events_by_reaction,
        first_events: out.first_events,
        registrations: out.registrations,
        blackbox_dumps: out.blackbox_dumps,
        log_dropped,
        log_write: out.io,
        logged_cycles: out.cycles,
        stats: out.stats,
        rt,
        transport_drops,
        replay,
        run_dir: dir.display().to_string(),
    };
    // Through a `Value`, whose keys are sorted: the file keeps the key order it always had.
    let metrics = serde_json::to_value(&record)?;
    let path = dir.join("metrics.json");
    std::fs::write(&path, serde_json::to_string_pretty(&metrics)?)
        .with_context(|| format!("write {}", path.display()))?;
    Ok(RunSummary { dir, record, metrics })
}

/// Most numbered run folders tried beside `run.dir`.
const MAX_RUN_DIRS: u32 = 10_000;

/// The run folder for `run.dir` = `base`: `base` itself if it is missing or an empty folder,
/// else the smallest `<base>-<n>` (n ≥ 2) that is; created here. Nothing is ever deleted or
/// truncated: a crashed run's log stays as it was (docs/operations.md § Records).
pub fn claim_run_dir(base: &Path) -> Result<PathBuf> {
    let base = match base.file_name() {
        Some(_) => base.to_path_buf(),
        None => base
            .canonicalize()
            .with_context(|| format!("run.dir {}: not a folder name", base.display()))?,
    };
    let name = base
        .file_name()
        .ok_or_else(|| anyhow!("run.dir {}: not a folder name", base.display()))?
        .to_string_lossy()
        .into_owned();
    if let Some(parent) = base.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("run.dir: create {}", parent.display()))?;
    }
    let empty = |p: &Path| std::fs::read_dir(p).is_ok_and(|mut d| d.next().is_none());
    for n in 1..=MAX_RUN_DIRS {
        let dir = match n {
            1 => base.clone(),
            n => base.with_file_name(format!("{name}-{n}")),
        };
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                if empty(&dir) {
                    return Ok(dir);
                }
            }
            Err(e) => return Err(e).with_context(|| format!("run.dir: create {}", dir.display())),
        }
    }
    anyhow::bail!(
        "run.dir {}: it and {name}-2 … {name}-{MAX_RUN_DIRS} all hold earlier runs: choose another run.dir",
        base.display()
    )
}

/// After the loop: hand the rest of a black-box dump to the writer, so a daemon stopped right
/// after a stop (before the tick drained it) still leaves the whole dump. The loop is over, so
/// waiting for ring space is allowed here; bounded.
fn flush_blackbox(tick: &mut Tick) {
    let deadline = Instant::now() + Duration::from_secs(5);
    while tick.blackbox.pending() > 0 && Instant::now() < deadline {
        match tick.log.free() {
            0 => std::thread::sleep(Duration::from_millis(1)),
            free => tick.blackbox.drain_into(&mut tick.log, free),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_dir_is_used_when_missing_or_empty_else_the_smallest_free_numbered_one() {
        let root = std::env::temp_dir().join(format!("trocar-claim-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let base = root.join("nested/run");
        // Missing (parents too): created and used.
        assert_eq!(claim_run_dir(&base).unwrap(), base);
        // Empty: used again.
        assert_eq!(claim_run_dir(&base).unwrap(), base);
        std::fs::write(base.join("log.mcap"), "earlier").unwrap();
        assert_eq!(claim_run_dir(&base).unwrap(), root.join("nested/run-2"));
        std::fs::write(root.join("nested/run-2/events.jsonl"), "earlier").unwrap();
        std::fs::create_dir(root.join("nested/run-4")).unwrap();
        std::fs::write(root.join("nested/run-4/x"), "").unwrap();
        assert_eq!(claim_run_dir(&base).unwrap(), root.join("nested/run-3"));
        // A file where the folder would be counts as taken; nothing was touched.
        std::fs::write(root.join("file"), "keep").unwrap();
        assert_eq!(claim_run_dir(&root.join("file")).unwrap(), root.join("file-2"));
        assert_eq!(std::fs::read_to_string(root.join("file")).unwrap(), "keep");
        assert_eq!(std::fs::read_to_string(base.join("log.mcap")).unwrap(), "earlier");
        std::fs::remove_dir_all(&root).ok();
    }
}
