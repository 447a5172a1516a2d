//! Records that survive (issue 19 item 5, docs/operations.md § Records), on the in-process
//! simulator backend: a second run into the same `run.dir` goes to a numbered folder and leaves
//! the first byte for byte; a real write failure (RLIMIT_FSIZE) is a `log_write_failed` warning
//! while the arm keeps teleop and the daemon runs to its end; a SIGKILLed daemon leaves an MCAP
//! readable to within about a second; the tick refuses to enter teleop while the log fails and
//! a run whose log failed replays bit for bit; the writer's streamed teleop statistics equal the
//! batch ones. Process tests run the real
//! `trocar-daemon run --config` binary and synchronise on what it writes (polls with deadlines).

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use trocar_daemon::log::{log_ring, LogRecord};
use trocar_daemon::stats::TeleopStats;
use trocar_daemon::writer::{Writer, WriterSetup};
use trocar_daemon::{DaemonConfig, Robot, SimRobot, Stamped, Tick, TickInput, Wait};
use trocar_shared::{Command as OperatorCommand, CommandKind, ControllerKind, Mode, ReplyResult};
use trocar_sim::metrics::Stats;
use trocar_sim::{Scenario, World};

const BIN: &str = env!("CARGO_BIN_EXE_trocar-daemon");

/// One daemon process at a time: each is a 1 kHz loop on a 2-core machine.
static SERIAL: Mutex<()> = Mutex::new(());

fn scenario_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/001_teleop.toml")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trocar-records-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A sim-backend teleop config in `dir/daemon.toml` writing to `run_dir`; `run_extra` goes into
/// `[run]`.
fn write_config(dir: &Path, run_dir: &Path, run_extra: &str) -> PathBuf {
    let text = format!(
        "[robot]\nbackend = \"sim\"\nscenario = \"{}\"\n[trocar]\nsource = \"sim\"\n[start]\nmode = \"teleop\"\n\
         [run]\ndir = \"{}\"\ntransport = false\n{run_extra}\n",
        scenario_path().display(),
        run_dir.display()
    );
    let path = dir.join("daemon.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// A running daemon with its stderr collected by a thread.
struct Daemon {
    child: Child,
    stderr: std::thread::JoinHandle<String>,
}

fn spawn_daemon(config: &Path, fsize_limit: Option<u64>) -> Daemon {
    let mut command = Command::new(BIN);
    command
        .args(["run", "--config"])
        .arg(config)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if let Some(limit) = fsize_limit {
        // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
        unsafe {
            command.pre_exec(move || {
                let lim = libc::rlimit {
                    rlim_cur: limit,
                    rlim_max: limit,
                };
                if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }
    let mut child = command.spawn().expect("spawn trocar-daemon");
    let mut stderr = child.stderr.take().unwrap();
    let stderr = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr.read_to_string(&mut s);
        s
    });
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.starts_with("ready") {
                let _ = tx.send(());
            }
        }
    });
    if rx.recv_timeout(Duration::from_secs(30)).is_err() {
        let _ = child.kill();
        let _ = child.wait();
        panic!("the daemon never printed its ready line");
    }
    Daemon { child, stderr }
}

impl Daemon {
    /// Wait for a clean exit; returns stderr.
    fn finish(mut self, limit: Duration) -> String {
        let start = Instant::now();
        let status = loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                break status;
            }
            if start.elapsed() > limit {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!("the daemon did not exit within {limit:?}");
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let stderr = self.stderr.join().unwrap();
        assert!(status.success(), "the daemon failed ({status}): {stderr}");
        stderr
    }
}

fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files.extend(snapshot(&path));
        } else {
            files.insert(path.clone(), std::fs::read(&path).unwrap());
        }
    }
    files
}

#[path = "../../test-support/poll.rs"]
mod poll;
use poll::poll;

#[test]
fn a_second_run_into_the_same_run_dir_goes_to_a_numbered_folder_and_leaves_the_first_untouched() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("numbered");
    let run_dir = dir.join("run");
    let config = write_config(&dir, &run_dir, "duration_s = 0.5");

    let first = spawn_daemon(&config, None).finish(Duration::from_secs(30));
    assert!(!first.contains("holds an earlier run"), "{first}");
    let before = snapshot(&run_dir);
    for name in [
        "config.toml",
        "log.mcap",
        "events.jsonl",
        "cycles.csv",
        "metrics.json",
        "inputs.bin",
    ] {
        assert!(before.contains_key(&run_dir.join(name)), "first run left no {name}");
    }
    assert_eq!(
        read_json(&run_dir.join("metrics.json"))["run_dir"],
        run_dir.display().to_string()
    );

    let second = spawn_daemon(&config, None).finish(Duration::from_secs(30));
    let second_dir = dir.join("run-2");
    assert!(
        second.contains(&format!("this run writes to {}", second_dir.display())),
        "stderr does not name the new folder: {second}"
    );
    assert_eq!(snapshot(&run_dir), before, "the first run's files changed");
    let metrics = read_json(&second_dir.join("metrics.json"));
    assert_eq!(metrics["run_dir"], second_dir.display().to_string());
    assert!(metrics["loop"]["ticks"].as_u64().unwrap() > 100, "{metrics}");

    // The smallest free one: an empty `-3` left by someone is used, `-2` is not touched.
    let second_files = snapshot(&second_dir);
    std::fs::create_dir(dir.join("run-3")).unwrap();
    spawn_daemon(&config, None).finish(Duration::from_secs(30));
    assert!(dir.join("run-3/metrics.json").is_file());
    assert_eq!(snapshot(&second_dir), second_files);
    assert_eq!(snapshot(&run_dir), before);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_write_failure_is_a_warning_the_arm_keeps_teleop_and_the_daemon_runs_to_its_end() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("efbig");
    let run_dir = dir.join("run");
    let config = write_config(&dir, &run_dir, "duration_s = 3.0");
    // A real write failure: no file may grow past 256 KiB. inputs.bin (≈ 0.7 MB/s) and
    // log.mcap (≈ 0.3 MB/s) reach it within a second; the small files (config, events,
    // metrics.json) still fit. The daemon ignores SIGXFSZ, so the writes fail with EFBIG.
    let limit = 256 * 1024;
    let stderr = spawn_daemon(&config, Some(limit)).finish(Duration::from_secs(30));

    assert!(stderr.contains("File too large"), "no EFBIG reported: {stderr}");
    assert!(stderr.contains("LogWriteFailed → Warn"), "no event on stderr: {stderr}");
    let events: Vec<serde_json::Value> = std::fs::read_to_string(run_dir.join("events.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let failed: Vec<_> = events.iter().filter(|e| e["reason"] == "log_write_failed").collect();
    assert!(!failed.is_empty(), "no log_write_failed in events.jsonl: {events:?}");
    assert!(
        failed.iter().all(|e| e["reaction"] == "warn" && e["mode"] == "teleop"),
        "{failed:?}"
    );
    // The arm kept its mode: no stop, teleop to the end.
    assert!(
        events.iter().all(|e| e["reaction"] == "warn"),
        "a stopping reaction: {events:?}"
    );
    let metrics = read_json(&run_dir.join("metrics.json"));
    assert_eq!(metrics["final_mode"], "teleop", "{metrics}");
    assert!(
        metrics["log_write"]["errors"].as_u64().unwrap() > 0,
        "{}",
        metrics["log_write"]
    );
    assert!(
        metrics["replay"]["write_errors"].as_u64().unwrap() > 0,
        "{}",
        metrics["replay"]
    );
    // The loop answered the (simulated) robot the whole run, and the statistics cover the
    // cycles that could not be written too.
    assert!(metrics["loop"]["ticks"].as_u64().unwrap() > 2000, "{}", metrics["loop"]);
    assert!(
        metrics["teleop"]["duration_s"].as_f64().unwrap() > 2.5,
        "{}",
        metrics["teleop"]
    );
    for f in snapshot(&run_dir) {
        assert!(f.1.len() as u64 <= limit, "{} is over the limit", f.0.display());
    }
    println!(
        "EFBIG run: event at t = {} s, log_write {}, replay {}, ticks {}",
        failed[0]["time_s"], metrics["log_write"], metrics["replay"], metrics["loop"]["ticks"]
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_killed_daemon_leaves_an_mcap_readable_to_within_a_second() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("killed");
    let run_dir = dir.join("run");
    // 50 Hz of cycle records ≈ 80 KB/s: without the periodic chunk finish, the mcap crate's
    // 1 MiB chunk would stay open (unreadable) for the first ≈ 13 s.
    let config = write_config(&dir, &run_dir, "log_every = 20\nrecord_inputs = false");
    let mut daemon = spawn_daemon(&config, None);
    // Evidence that it ran for > 2.5 s: a cycle that late in cycles.csv (streamed).
    let last_s = poll(Duration::from_secs(60), "2.5 s of cycles in cycles.csv", || {
        let text = std::fs::read_to_string(run_dir.join("cycles.csv")).ok()?;
        let t: f64 = text.lines().rev().nth(1)?.split(',').next()?.parse().ok()?;
        (t >= 2.5).then_some(t)
    });
    daemon.child.kill().unwrap(); // SIGKILL
    daemon.child.wait().unwrap();
    assert!(
        !run_dir.join("metrics.json").exists(),
        "the daemon finished instead of dying"
    );

    let bytes = std::fs::read(run_dir.join("log.mcap")).unwrap();
    // No footer: the strict reader fails somewhere.
    assert!(
        mcap::MessageStream::new(&bytes).unwrap().any(|m| m.is_err()),
        "a killed daemon's MCAP has a footer?"
    );
    let stream = mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into()).unwrap();
    let times: Vec<u64> = stream
        .map_while(Result::ok)
        .filter(|m| m.channel.topic == "/joint_states")
        .map(|m| m.log_time)
        .collect();
    let span_s = match (times.first(), times.last()) {
        (Some(a), Some(b)) => (b - a) as f64 * 1e-9,
        _ => 0.0,
    };
    println!(
        "killed after {last_s:.2} s of cycles on disk: {span_s:.2} s of /joint_states readable ({} messages)",
        times.len()
    );
    assert!(
        span_s >= 1.0,
        "only {span_s:.2} s of /joint_states readable ({} messages) after {last_s:.2} s of cycles on disk",
        times.len()
    );
    std::fs::remove_dir_all(&dir).ok();
}

fn scenario() -> Scenario {
    Scenario::from_file(&scenario_path()).unwrap()
}

/// The tick on the in-process simulator, its log ring drained by the test.
struct Rig {
    tick: Tick,
    robot: SimRobot,
    log: rtrb::Consumer<LogRecord>,
    records: Vec<LogRecord>,
    request: u64,
    /// The daemon is stopping: the tick ramps the torque to zero.
    shutdown: bool,
}

impl Rig {
    fn new(config: &DaemonConfig) -> Self {
        let scenario = scenario();
        let (producer, log) = log_ring(1 << 16);
        let robot = SimRobot::new(World::new(&scenario).unwrap(), false);
        let tick = Tick::new(config, &scenario, producer, robot.period_s()).unwrap();
        Rig {
            tick,
            robot,
            log,
            records: Vec::new(),
            request: 0,
            shutdown: false,
        }
    }

    /// One cycle with the log failing or not, and an operator command; returns the reply.
    fn step(&mut self, log_failing: bool, command: Option<CommandKind>) -> Option<ReplyResult> {
        let Wait::Sample(s) = self.robot.wait_state().unwrap() else {
            panic!("sim is never silent")
        };
        let now_ns = (s.state.time * 1e9) as u64 + 1_000_000_000;
        let mut input = TickInput::sample(now_ns, s);
        input.log_failing = log_failing;
        input.shutdown = self.shutdown;
        if let Some(kind) = command {
            self.request += 1;
            input.arrivals.command = Some(Stamped {
                value: OperatorCommand::new(self.request, kind, ControllerKind::None),
                arrival_ns: now_ns,
            });
        }
        let out = self.tick.step(&input);
        self.robot.write_torque(&out.torque.unwrap()).unwrap();
        while let Ok(r) = self.log.pop() {
            self.records.push(r);
        }
        out.replies.iter().flatten().next().and_then(|r| r.result())
    }

    fn log_write_failed_events(&self) -> usize {
        self.records
            .iter()
            .filter(|r| matches!(r, LogRecord::Event { event, .. } if event.reason == trocar_daemon::Reason::LogWriteFailed))
            .count()
    }
}

#[test]
fn while_the_log_fails_teleop_is_not_entered_and_the_running_mode_is_kept() {
    let mut rig = Rig::new(&DaemonConfig::in_process_teleop());
    // The automatic teleop start waits while the log fails.
    for _ in 0..200 {
        rig.step(true, None);
    }
    assert_eq!(rig.tick.mode, Mode::Monitor);
    assert_eq!(rig.log_write_failed_events(), 1, "one warning on the edge");
    rig.step(false, None);
    assert_eq!(
        rig.tick.mode,
        Mode::Teleop,
        "the start follows once the log is written again"
    );
    // Failing in teleop: warned again (it had cleared), the arm stays in teleop.
    for _ in 0..500 {
        rig.step(true, None);
    }
    assert_eq!(rig.tick.mode, Mode::Teleop);
    assert_eq!(rig.log_write_failed_events(), 2);
    let stops = rig
        .records
        .iter()
        .filter(|r| matches!(r, LogRecord::Event { event, .. } if event.reaction.stops()))
        .count();
    assert_eq!(stops, 0);
    // Other commands still work; teleop is refused until the log recovers.
    assert_eq!(rig.step(true, Some(CommandKind::HandsOn)), Some(ReplyResult::Accepted));
    assert_eq!(rig.tick.mode, Mode::HandsOn);
    assert_eq!(rig.step(true, Some(CommandKind::Teleop)), Some(ReplyResult::Rejected));
    assert_eq!(rig.tick.mode, Mode::HandsOn);
    assert_eq!(rig.step(false, Some(CommandKind::Teleop)), Some(ReplyResult::Accepted));
    assert_eq!(rig.tick.mode, Mode::Teleop);
}

#[test]
fn the_writers_streamed_teleop_stats_equal_the_batch_stats_of_a_run() {
    // A run's logged cycles (every one, for many records), with a stop ramp at the end.
    let mut config = DaemonConfig::in_process_teleop();
    config.run.log_every = 1;
    let mut rig = Rig::new(&config);
    for _ in 0..4000 {
        rig.step(false, None);
    }
    rig.shutdown = true;
    for _ in 0..400 {
        rig.step(false, None);
    }
    let cycles: Vec<_> = rig
        .records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Cycle(c) => Some(*c),
            _ => None,
        })
        .collect();
    assert!(cycles.len() >= 4400);

    // The same records through the real writer thread's code.
    let dir = temp_dir("streamed");
    let (mut tx, rx) = log_ring(cycles.len() + 16);
    let writer = Writer::create(&dir, WriterSetup::mcap_only(false), tx.health.clone()).unwrap();
    for c in &cycles {
        tx.push(LogRecord::Cycle(*c));
    }
    assert_eq!(tx.dropped, 0);
    drop(tx);
    let out = writer.run(rx);
    assert_eq!(out.cycles, cycles.len() as u64);
    let streamed = out.teleop.json();

    let teleop: Vec<_> = cycles.iter().filter(|c| TeleopStats::is_teleop(c)).collect();
    assert!(teleop.len() > 3000, "{} teleop cycles", teleop.len());
    // The stop ramp is in teleop mode but not teleoperation.
    assert!(cycles
        .iter()
        .any(|c| c.mode == Mode::Teleop.code() && !TeleopStats::is_teleop(c)));
    let (first, last) = (teleop[0], teleop[teleop.len() - 1]);
    assert_eq!(streamed["duration_s"], serde_json::json!(last.time_s - first.time_s));
    assert_eq!(streamed["mono_ns"], serde_json::json!([first.mono_ns, last.mono_ns]));
    let batch = |f: fn(&trocar_daemon::blackbox::CycleRecord) -> f64| {
        Stats::of(&teleop.iter().map(|c| f(c)).collect::<Vec<_>>())
    };
    for (name, exact) in [
        ("tip_error_m", batch(|c| c.tip_error_m)),
        ("rcm_error_m", batch(|c| c.rcm_error_m)),
    ] {
        let s: Stats = serde_json::from_value(streamed[name].clone()).unwrap();
        assert_eq!((s.rmse, s.mean, s.max), (exact.rmse, exact.mean, exact.max), "{name}");
        assert!(
            (s.p95 - exact.p95).abs() <= exact.p95 / 256.0 + 1e-9,
            "{name} p95 {} vs exact {}",
            s.p95,
            exact.p95
        );
    }
    assert_eq!(
        streamed["path_deviation_m"],
        serde_json::Value::Null,
        "no vision path followed"
    );
    // cycles.csv was streamed: one row per record, behind its header.
    let csv = std::fs::read_to_string(dir.join("cycles.csv")).unwrap();
    assert_eq!(csv.lines().count(), cycles.len() + 1);
    assert!(csv.starts_with("time_s,mono_ns,mode,safety,"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_run_whose_log_failed_replays_bit_for_bit() {
    // The driver reads the writer's flag into the tick's input: the replay must see the
    // recorded value (here it holds the teleop start back for 300 cycles), not its own writer's.
    let dir = temp_dir("replay");
    let config = DaemonConfig::in_process_teleop();
    let scenario = scenario();
    std::fs::write(dir.join("config.toml"), config.to_toml()).unwrap();
    std::fs::write(dir.join("scenario.toml"), &scenario.source).unwrap();
    let (producer, mut log) = log_ring(1 << 16);
    let mut robot = SimRobot::new(World::new(&scenario).unwrap(), false);
    let mut tick = Tick::new(&config, &scenario, producer, robot.period_s()).unwrap();
    let (mut replay, recorder) = trocar_daemon::replay::start_recorder(&dir).unwrap();
    let health = tick.log.health.clone();
    let mut seq = 0;
    let mut teleop_at = None;
    for k in 0..1000u64 {
        health.set_failing(k < 300);
        trocar_daemon::run::cycle(&mut robot, None, &mut tick, Some(&mut replay), &mut seq, false).unwrap();
        if tick.mode == Mode::Teleop && teleop_at.is_none() {
            teleop_at = Some(k);
        }
        while log.pop().is_ok() {}
    }
    assert_eq!(teleop_at, Some(300), "the failing log held the start back");
    assert_eq!(replay.dropped, 0);
    drop(replay);
    assert_eq!(recorder.join().unwrap().unwrap(), 1000);
    let report = trocar_daemon::replay::replay_run(&dir).unwrap();
    assert_eq!(report.divergence, None);
    assert_eq!(report.torques, 1000);
    std::fs::remove_dir_all(&dir).ok();
}
