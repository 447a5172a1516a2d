//! Commands from the CLI over the transport's command channel, with replies: a daemon on the
//! in-process simulator in its own process, driven by `trocar-control ctl` processes through
//! monitor → hands-on → teleop → safe stop, with a rejected out-of-order command.

mod daemon_common;
use daemon_common::*;
use std::process::{Command, Stdio};
use std::time::Duration;

fn ctl(prefix: &str, command: &str) -> String {
    let out = Command::new(BIN)
        .args(["ctl", command, "--iox-prefix", prefix, "--timeout-s", "10"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "ctl {command}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn ctl_commands_change_modes_and_get_replies() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("ctl");
    let prefix = prefix("ctl");
    let config = format!(
        r#"
[robot]
backend = "sim"
scenario = "{}"
[trocar]
source = "sim"
[registration]
duration_s = 0.5
[run]
dir = "{}"
duration_s = 60.0
plots = false
[transport.iceoryx2]
service_prefix = "{prefix}"
"#,
        scenario().display(),
        dir.join("run").display()
    );
    std::fs::write(dir.join("daemon.toml"), config).unwrap();
    let mut daemon = Command::new(BIN)
        .args(["daemon", "--config"])
        .arg(dir.join("daemon.toml"))
        .stdout(Stdio::piped())
        .stderr(Stdio::from(std::fs::File::create(dir.join("daemon.err")).unwrap()))
        .spawn()
        .unwrap();
    wait_ready(&mut daemon, "daemon");

    assert!(
        ctl(&prefix, "register-trocar").contains("Rejected"),
        "registration needs hands-on"
    );
    let r = ctl(&prefix, "hands-on");
    assert!(r.contains("Some(Accepted), mode Some(HandsOn)"), "{r}");
    // The simulated arm does not pivot in hands-on: every shaft line is the same, so the
    // registration must be refused as ill-conditioned, and the daemon returns to hands-on.
    let r = ctl(&prefix, "register-trocar");
    assert!(r.contains("Some(Accepted), mode Some(RegisterTrocar)"), "{r}");
    let start = std::time::Instant::now();
    while !ctl(&prefix, "status").contains("mode=Some(HandsOn)") {
        assert!(start.elapsed() < Duration::from_secs(10), "registration never finished");
    }
    assert!(ctl(&prefix, "teleop").contains("Some(Accepted), mode Some(Teleop)"));
    assert!(ctl(&prefix, "status").contains("mode=Some(Teleop)"));
    assert!(ctl(&prefix, "stop").contains("mode Some(SafeStop)"));
    assert!(
        ctl(&prefix, "teleop").contains("Rejected"),
        "teleop straight out of a stop"
    );
    terminate(&mut daemon, "daemon");
    let metrics = read_json(&dir.join("run/metrics.json"));
    assert_eq!(metrics["final_mode"], "safe_stop");
    assert_eq!(metrics["events"]["operator_stop"], 1);
    assert_eq!(metrics["events"]["registration_refused"], 1);
    assert_eq!(metrics["registrations"][0]["accepted"], false);
}
