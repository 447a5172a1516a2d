//! Helpers for the cross-process tests: spawn the probe or bridge, read its stdout lines with
//! a deadline (never a sleep), and isolate each test's iceoryx2 services and UDP ports.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

use trocar_shared::messages::decode;
use trocar_shared::Message;

/// Generous: the machine is shared and may be busy compiling.
pub const TIMEOUT: Duration = Duration::from_secs(30);

pub const PROBE: &str = env!("CARGO_BIN_EXE_trocar-transport-probe");
pub const BRIDGE: &str = env!("CARGO_BIN_EXE_trocar-bridge");
pub const ATTACKER: &str = env!("CARGO_BIN_EXE_trocar-udp-attacker");

/// A child process killed (SIGKILL) and reaped when dropped; its stdout arrives line by line.
pub struct Peer {
    pub child: Child,
    lines: Receiver<String>,
    _stdin: Option<ChildStdin>,
}

impl Peer {
    pub fn spawn(program: &str, args: &[String]) -> Peer {
        let mut child = Command::new(program)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {program}: {e}"));
        let stdout = child.stdout.take().expect("piped stdout");
        let stdin = child.stdin.take();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Peer {
            child,
            lines: rx,
            _stdin: stdin,
        }
    }

    /// The next stdout line, or panic after [`TIMEOUT`].
    pub fn line(&self) -> String {
        self.lines
            .recv_timeout(TIMEOUT)
            .unwrap_or_else(|e| panic!("no line from child within {TIMEOUT:?}: {e}"))
    }

    /// Write `line` to the child's stdin.
    pub fn send_line(&mut self, line: &str) {
        use std::io::Write;
        let stdin = self._stdin.as_mut().expect("piped stdin");
        writeln!(stdin, "{line}").unwrap();
        stdin.flush().unwrap();
    }

    /// Read lines until one starting with `prefix`; returns the rest of it.
    pub fn line_starting(&self, prefix: &str) -> String {
        loop {
            let line = self.line();
            if let Some(rest) = line.strip_prefix(prefix) {
                return rest.trim().to_string();
            }
        }
    }

    /// The next stdout line if one is already there.
    pub fn try_line(&self) -> Option<String> {
        self.lines.try_recv().ok()
    }

    /// Wait for `ready`; returns what follows it (the UDP port of a subscriber).
    pub fn ready(&self) -> String {
        loop {
            let line = self.line();
            if let Some(rest) = line.strip_prefix("ready") {
                return rest.trim().to_string();
            }
        }
    }

    /// The next `recv <hex>` line decoded as `T`.
    pub fn recv<T: Message>(&self) -> T {
        loop {
            let line = self.line();
            if let Some(hex) = line.strip_prefix("recv ") {
                return decode::<T>(&unhex(hex)).expect("probe prints valid encodings");
            }
        }
    }

    /// SIGKILL and reap (reaping matters: a zombie keeps its iceoryx2 node "alive").
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Wait for a normal exit and return whether it succeeded.
    pub fn wait_success(&mut self) -> bool {
        self.child.wait().map(|s| s.success()).unwrap_or(false)
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        self.kill9();
    }
}

pub fn unhex(hex: &str) -> Vec<u8> {
    (0..hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
        .collect()
}

/// A per-test scratch directory.
pub fn scratch(test: &str) -> PathBuf {
    // Under target/ (cargo's per-package scratch for integration tests), not /tmp: the keys
    // and configs a test writes go with `cargo clean` instead of piling up in /tmp.
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("trocar-shared-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A service prefix no other test (or test run) uses.
pub fn unique_prefix(test: &str) -> String {
    format!("trocar_test_{}_{test}", std::process::id())
}

/// Write `toml` to `<scratch>/<name>` and return the path as an argument.
pub fn write_config(test: &str, name: &str, toml: &str) -> String {
    let path = scratch(test).join(name);
    std::fs::write(&path, toml).unwrap();
    path.to_string_lossy().into_owned()
}

/// A 32-byte key file in hex, mode 0600; returns its path. Used as `udp.key_file` (vision and
/// telemetry families only).
pub fn write_key(test: &str) -> String {
    write_key_named(test, "psk.hex", 11)
}

/// A 32-byte hex key file `<scratch>/<name>` (mode 0600) whose bytes depend on `salt`.
pub fn write_key_named(test: &str, name: &str, salt: u8) -> String {
    let path = scratch(test).join(name);
    let hex: String = (0..32u8)
        .map(|b| format!("{:02x}", b.wrapping_mul(37).wrapping_add(salt)))
        .collect();
    std::fs::write(&path, hex).unwrap();
    set_mode(&path, 0o600);
    path.to_string_lossy().into_owned()
}

pub fn set_mode(path: &std::path::Path, mode: u32) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
}

/// One key file per family (distinct keys); returns the `[udp.keys]` TOML section.
pub fn write_family_keys(test: &str) -> String {
    let mut toml = String::from("[udp.keys]\n");
    for (i, family) in ["command", "master", "vision", "telemetry"].iter().enumerate() {
        let path = write_key_named(test, &format!("{family}.key"), 100 + i as u8);
        toml += &format!("{family} = \"{path}\"\n");
    }
    toml
}

/// The key file of `family` written by [`write_family_keys`].
pub fn family_key_path(test: &str, family: &str) -> String {
    scratch(test)
        .join(format!("{family}.key"))
        .to_string_lossy()
        .into_owned()
}

/// A UDP port that was free a moment ago, outside the ephemeral range (`loopback_ports`).
pub fn free_port() -> u16 {
    trocar_shared::loopback_ports::free_udp_ports(1).unwrap()[0]
}

/// Poll `f` until it returns `Some` or [`TIMEOUT`] passes.
pub fn poll_until<R>(what: &str, mut f: impl FnMut() -> Option<R>) -> R {
    let deadline = Instant::now() + TIMEOUT;
    loop {
        if let Some(r) = f() {
            return r;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        // Back-off between polls of the condition (2 shared cores), not synchronisation.
        std::thread::sleep(Duration::from_micros(200));
    }
}

pub fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// `reason=n` pairs of a `drops …` line.
pub fn parse_drops(line: &str) -> std::collections::HashMap<String, u64> {
    line.trim_start_matches("drops")
        .split_whitespace()
        .filter_map(|kv| kv.split_once('='))
        .map(|(k, v)| (k.to_string(), v.parse().unwrap()))
        .collect()
}
