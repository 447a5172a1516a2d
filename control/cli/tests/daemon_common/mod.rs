//! Shared helpers of the daemon process tests: spawn `trocar-control daemon` and `sim-robot`
//! as real processes talking FRI over UDP on 127.0.0.1, wait for "ready" lines (no sleeps as
//! synchronisation), and read the run folder and the emulator report.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

pub const BIN: &str = env!("CARGO_BIN_EXE_trocar-control");

/// Process tests run one at a time: two 1 kHz loops per test already fill a 2-core machine.
pub static SERIAL: Mutex<()> = Mutex::new(());

pub fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/001_teleop.toml")
}

/// The test's folder, `target/tmp/daemon-<name>`: emptied when a test starts, so the last run's
/// folders stay for a look after a failure and the disk holds one run's worth (a daemon run
/// folder is up to 15 MB: MCAP, inputs, events).
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = folder(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The daemon's run folder of the test `name` (inside [`temp_dir`]).
pub fn run_dir(name: &str) -> PathBuf {
    folder(name).join("run")
}

fn folder(name: &str) -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("daemon-{name}"))
}

pub fn prefix(name: &str) -> String {
    format!("dt{}{}", std::process::id(), name.replace(['_', '-'], ""))
}

/// Wait for a line starting with `ready` on the child's stdout; returns it.
pub fn wait_ready(child: &mut Child, what: &str) -> String {
    let stdout = child.stdout.take().expect("piped stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.starts_with("ready") {
                let _ = tx.send(line);
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(30))
        .unwrap_or_else(|_| panic!("{what} never printed a ready line"))
}

/// A daemon on its own `dir/daemon.toml` (any backend), just spawned: stdout piped, stderr to
/// `dir/daemon.err`.
pub fn spawn_on_config(dir: &Path) -> Child {
    Command::new(BIN)
        .args(["daemon", "--config"])
        .arg(dir.join("daemon.toml"))
        .stdout(Stdio::piped())
        .stderr(Stdio::from(std::fs::File::create(dir.join("daemon.err")).unwrap()))
        .spawn()
        .unwrap()
}

/// A daemon on its own `dir/daemon.toml` (any backend), once it printed its ready line.
pub fn start_sim_daemon(dir: &Path) -> Child {
    let mut daemon = spawn_on_config(dir);
    wait_ready(&mut daemon, "daemon");
    daemon
}

pub struct Daemon {
    pub child: Child,
    pub port: u16,
    pub dir: PathBuf,
}

/// The FRI communication timeout of the process tests unless a test sets its own: a loaded
/// 2-core CI machine can deschedule the emulated KRC for more than the daemon's 10 ms default,
/// and a test about something else must not end in a `communication_timeout` by chance.
pub const TEST_COMM_TIMEOUT: &str = "comm_timeout_ms = 250.0";

/// Start the daemon (FRI backend on an ephemeral port) with `extra` TOML appended.
pub fn start_daemon(dir: &Path, prefix: &str, duration_s: f64, robot_extra: &str, extra: &str) -> Daemon {
    start_daemon_on(&World::default(), dir, prefix, duration_s, robot_extra, extra)
}

/// The scenario both processes load and the daemon's `[controller]` table.
pub struct World {
    pub scenario: PathBuf,
    /// The body of the daemon's `[controller]` table (TOML).
    pub controller: String,
}

impl World {
    /// The demo's world: `scenarios/pipeline.toml` (its plant's model error on the elastic
    /// drives) with `secs` at the demo's gains (`SECS_VISION`); `controller_keys` go into the
    /// daemon's `[controller]` table before the gains.
    pub fn demo(controller_keys: &str) -> Self {
        Self {
            scenario: Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/pipeline.toml"),
            controller: format!(
                "name = \"secs\"\n{controller_keys}[controller.gains]\n{}",
                trocar_control::reproduce::SECS_VISION
            ),
        }
    }
}

impl Default for World {
    /// 001's teleop with `ihrcc` at its paper gains.
    fn default() -> Self {
        Self {
            scenario: scenario(),
            controller: "name = \"ihrcc\"".into(),
        }
    }
}

/// [`start_daemon`] in `world`.
pub fn start_daemon_on(
    world: &World,
    dir: &Path,
    prefix: &str,
    duration_s: f64,
    robot_extra: &str,
    extra: &str,
) -> Daemon {
    let run_dir = dir.join("run");
    let robot_extra = if robot_extra.contains("comm_timeout_ms") {
        robot_extra.to_string()
    } else {
        format!("{TEST_COMM_TIMEOUT}\n{robot_extra}")
    };
    let config = format!(
        r#"
[robot]
{robot_extra}
backend = "fri"
fri_bind = "127.0.0.1:0"
scenario = "{scenario}"
[controller]
{controller}
[start]
mode = "teleop"
[run]
dir = "{run}"
duration_s = {duration_s}
[transport.iceoryx2]
service_prefix = "{prefix}"
{extra}
"#,
        scenario = world.scenario.display(),
        controller = world.controller,
        run = run_dir.display(),
    );
    let path = dir.join("daemon.toml");
    std::fs::write(&path, config).unwrap();
    let mut child = Command::new(BIN)
        .args(["daemon", "--config"])
        .arg(&path)
        .stdout(Stdio::piped())
        .stderr(Stdio::from(std::fs::File::create(dir.join("daemon.err")).unwrap()))
        .spawn()
        .expect("spawn daemon");
    let line = wait_ready(&mut child, "daemon");
    let port = line
        .split_whitespace()
        .find_map(|w| w.strip_prefix("fri_port="))
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no port in '{line}'"));
    Daemon {
        child,
        port,
        dir: run_dir,
    }
}

/// Start `sim-robot` against `port` with extra arguments.
pub fn start_robot(dir: &Path, port: u16, prefix: &str, duration_s: f64, extra: &[&str]) -> Child {
    start_robot_on(&World::default(), dir, port, prefix, duration_s, extra)
}

/// [`start_robot`] in `world`.
pub fn start_robot_on(world: &World, dir: &Path, port: u16, prefix: &str, duration_s: f64, extra: &[&str]) -> Child {
    let mut child = Command::new(BIN)
        .arg("sim-robot")
        .arg("--scenario")
        .arg(&world.scenario)
        .args(["--remote", &format!("127.0.0.1:{port}")])
        .args(["--duration-s", &duration_s.to_string()])
        .args(["--iox-prefix", prefix])
        .arg("--report")
        .arg(dir.join("emulator.json"))
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::from(std::fs::File::create(dir.join("robot.err")).unwrap()))
        .spawn()
        .expect("spawn sim-robot");
    wait_ready(&mut child, "sim-robot");
    child
}

pub fn wait_exit(child: &mut Child, limit: Duration, what: &str) {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            assert!(status.success(), "{what} failed: {status}");
            return;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not exit within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// SIGTERM (the child writes its report and exits), then reap.
pub fn terminate(child: &mut Child, what: &str) {
    // SAFETY: plain kill(2) on our own child's pid.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGTERM);
    }
    wait_exit(child, Duration::from_secs(10), what);
}

pub fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// Outcome of one daemon ⇄ sim-robot run.
pub struct Outcome {
    /// The daemon's run folder (metrics.json, cycles.csv, events.jsonl, …).
    pub run_dir: PathBuf,
    pub metrics: serde_json::Value,
    pub emulator: serde_json::Value,
    pub events: Vec<serde_json::Value>,
    pub daemon_stderr: String,
}

impl Outcome {
    pub fn has_event(&self, reason: &str, reaction: &str) -> bool {
        self.events
            .iter()
            .any(|e| e["reason"] == reason && e["reaction"] == reaction)
    }

    /// The robot was never commanded a non-finite or over-limit torque, nor a jump above the
    /// rate limit (1 Nm/ms, plus f32 rounding).
    pub fn assert_torques_safe(&self) {
        assert_eq!(
            self.emulator["bad_commands"], 0,
            "non-finite/over-limit torque reached the robot"
        );
        let step = self.emulator["peak_step_nm"].as_f64().unwrap();
        assert!(step <= 1.0 + 1e-3, "torque step {step} Nm per cycle reached the robot");
    }
}

/// Run daemon (teleop with `ihrcc`, trocar from the robot's vision stand-in) against sim-robot
/// with `robot_args` for `duration_s`.
pub fn run_pair(name: &str, duration_s: f64, daemon_extra: &str, robot_args: &[&str]) -> Outcome {
    run_pair_with(name, duration_s, "", daemon_extra, robot_args)
}

/// [`run_pair`] with extra keys for the daemon's `[robot]` table.
pub fn run_pair_with(
    name: &str,
    duration_s: f64,
    robot_extra: &str,
    daemon_extra: &str,
    robot_args: &[&str],
) -> Outcome {
    run_pair_on(
        &World::default(),
        name,
        duration_s,
        robot_extra,
        daemon_extra,
        robot_args,
    )
}

/// [`run_pair_with`] in `world`.
pub fn run_pair_on(
    world: &World,
    name: &str,
    duration_s: f64,
    robot_extra: &str,
    daemon_extra: &str,
    robot_args: &[&str],
) -> Outcome {
    let dir = temp_dir(name);
    let prefix = prefix(name);
    let mut daemon = start_daemon_on(world, &dir, &prefix, duration_s, robot_extra, daemon_extra);
    let mut args = vec!["--publish-trocar-hz", "100"];
    args.extend_from_slice(robot_args);
    let mut robot = start_robot_on(world, &dir, daemon.port, &prefix, duration_s + 30.0, &args);
    wait_exit(&mut daemon.child, Duration::from_secs_f64(duration_s + 30.0), "daemon");
    terminate(&mut robot, "sim-robot");
    let events = std::fs::read_to_string(daemon.dir.join("events.jsonl"))
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    Outcome {
        run_dir: daemon.dir.clone(),
        metrics: read_json(&daemon.dir.join("metrics.json")),
        emulator: read_json(&dir.join("emulator.json")),
        events,
        daemon_stderr: std::fs::read_to_string(dir.join("daemon.err")).unwrap_or_default(),
    }
}

/// A transport config as the daemon's `[transport]` table (the same keys one level down).
pub fn nested_transport(transport: &str) -> String {
    transport
        .replace("transport = \"udp\"\n", "[transport]\ntransport = \"udp\"\n")
        .replace("[udp", "[transport.udp")
}

#[path = "../../../test-support/keys.rs"]
mod keys;
#[allow(unused_imports)] // each test binary uses a part
pub use keys::{keyed_udp_transport, udp_transport, write_key};

/// The UDP attacker binary of `trocar-shared`, built beside ours by `cargo test --workspace`.
#[allow(dead_code)] // each test binary uses a part
pub fn udp_attacker() -> PathBuf {
    let path = Path::new(BIN).with_file_name("trocar-udp-attacker");
    assert!(
        path.is_file(),
        "{} is missing: build it with `cargo build -p trocar-shared --bins`",
        path.display()
    );
    path
}
