//! Commands from the CLI over the transport's command channel, with replies: a daemon on the
//! in-process simulator in its own process, driven by `trocar-control ctl` processes through
//! monitor → hands-on → teleop → safe stop, with a rejected out-of-order command.

mod daemon_common;
use daemon_common::*;
use std::process::Command;
use std::time::Duration;

fn ctl(prefix: &str, command: &str) -> String {
    ctl_with(&["--iox-prefix", prefix], command)
}

fn ctl_with(transport: &[&str], command: &str) -> String {
    let out = ctl_output(transport, command, "10");
    assert!(
        out.status.success(),
        "ctl {command}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn ctl_output(transport: &[&str], command: &str, timeout_s: &str) -> std::process::Output {
    Command::new(BIN)
        .args(["ctl", command, "--timeout-s", timeout_s])
        .args(transport)
        .output()
        .unwrap()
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
[transport.iceoryx2]
service_prefix = "{prefix}"
"#,
        scenario().display(),
        dir.join("run").display()
    );
    std::fs::write(dir.join("daemon.toml"), config).unwrap();
    let mut daemon = start_sim_daemon(&dir);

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

/// A UDP transport config on free loopback ports with `key_file` as the command key (commands
/// and replies need the command family's own key, docs/transport.md).
fn udp_transport(key_file: &std::path::Path) -> String {
    let sockets: Vec<std::net::UdpSocket> = (0..6)
        .map(|_| std::net::UdpSocket::bind("127.0.0.1:0").unwrap())
        .collect();
    let port = |i: usize| sockets[i].local_addr().unwrap().port();
    format!(
        "transport = \"udp\"\n[udp.keys]\ncommand = \"{}\"\n[udp.ports]\ntrocar_estimate = {}\ntask_path = {}\n\
         control_telemetry = {}\nmaster_state = {}\ncommand = {}\nreply = {}\n",
        key_file.display(),
        port(0),
        port(1),
        port(2),
        port(3),
        port(4),
        port(5)
    )
}

#[test]
fn ctl_reaches_a_daemon_over_authenticated_udp_and_a_wrong_key_does_not() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("ctl-udp");
    for (name, byte) in [("psk.hex", "5a"), ("wrong.hex", "a5")] {
        let path = dir.join(name);
        std::fs::write(&path, byte.repeat(32)).unwrap();
        // Key files readable by their owner only (the transport refuses others).
        std::fs::set_permissions(&path, std::os::unix::fs::PermissionsExt::from_mode(0o600)).unwrap();
    }
    let transport = udp_transport(&dir.join("psk.hex"));
    std::fs::write(dir.join("transport.toml"), &transport).unwrap();
    std::fs::write(dir.join("wrong.toml"), transport.replace("psk.hex", "wrong.hex")).unwrap();
    // The daemon's [transport] table is the same config, one level down.
    let nested: String = transport
        .replace("transport = \"udp\"\n", "[transport]\ntransport = \"udp\"\n")
        .replace("[udp", "[transport.udp");
    let config = format!(
        "[robot]\nbackend = \"sim\"\nscenario = \"{}\"\n[trocar]\nsource = \"sim\"\n[run]\ndir = \"{}\"\n\
         duration_s = 60.0\n{nested}",
        scenario().display(),
        dir.join("run").display()
    );
    std::fs::write(dir.join("daemon.toml"), config).unwrap();
    let mut daemon = start_sim_daemon(&dir);
    let good = dir.join("transport.toml");
    let good = ["--transport", good.to_str().unwrap()];
    let wrong = dir.join("wrong.toml");
    let wrong = ["--transport", wrong.to_str().unwrap()];

    // A command signed with another key gets no reply and changes nothing.
    let out = ctl_output(&wrong, "hands-on", "1");
    assert!(!out.status.success(), "a wrong-key command was answered");
    let r = ctl_with(&good, "hands-on");
    assert!(r.contains("Some(Accepted), mode Some(HandsOn)"), "{r}");
    let out = ctl_output(&wrong, "stop", "1");
    assert!(!out.status.success(), "a wrong-key stop was answered");
    let r = ctl_with(&good, "stop");
    assert!(
        r.contains("mode Some(SafeStop)"),
        "the stop came from the keyed ctl: {r}"
    );
    terminate(&mut daemon, "daemon");
    let metrics = read_json(&dir.join("run/metrics.json"));
    assert_eq!(metrics["final_mode"], "safe_stop");
    let dropped = metrics["transport_drops"]["command"]["bad_tag"].as_u64().unwrap_or(0);
    assert!(
        dropped >= 2,
        "wrong-key commands dropped: {}",
        metrics["transport_drops"]
    );
}
