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

#[test]
fn ctl_reaches_a_daemon_over_authenticated_udp_and_a_wrong_key_does_not() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("ctl-udp");
    for (name, byte) in [("psk.hex", "5a"), ("wrong.hex", "a5")] {
        write_key(&dir.join(name), byte);
    }
    let transport = udp_transport(&dir.join("psk.hex"));
    std::fs::write(dir.join("transport.toml"), &transport).unwrap();
    std::fs::write(dir.join("wrong.toml"), transport.replace("psk.hex", "wrong.hex")).unwrap();
    // The daemon's [transport] table is the same config, one level down.
    let nested = nested_transport(&transport);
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

#[test]
fn a_captured_hands_on_command_replayed_after_a_daemon_restart_is_rejected() {
    use std::io::{BufRead, BufReader, Write};
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("ctl-replay");
    let transport = keyed_udp_transport(&dir);
    let ports: toml::Table = toml::from_str(&transport).unwrap();
    let command_port = ports["udp"]["ports"]["command"].as_integer().unwrap();

    // The man in the middle, its own process: forwards ctl's datagrams to the daemon's
    // command port and keeps a copy.
    let mut relay = Command::new(udp_attacker())
        .args(["relay", "--to", &command_port.to_string()])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let (tx, lines) = std::sync::mpsc::channel::<String>();
    let stdout = relay.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let next = |prefix: &str| loop {
        let line = lines
            .recv_timeout(Duration::from_secs(20))
            .unwrap_or_else(|_| panic!("the relay never printed {prefix:?}"));
        if let Some(rest) = line.strip_prefix(prefix) {
            return rest.trim().to_string();
        }
    };
    let relay_port = next("ready");
    // ctl talks to the relay instead of the daemon (replies come back directly).
    let via_relay = transport.replace(&format!("command = {command_port}"), &format!("command = {relay_port}"));
    assert_ne!(via_relay, transport);
    std::fs::write(dir.join("via-relay.toml"), via_relay).unwrap();
    let config = format!(
        "[robot]\nbackend = \"sim\"\nscenario = \"{}\"\n[trocar]\nsource = \"sim\"\n[run]\ndir = \"{}\"\n\
         duration_s = 60.0\n{}",
        scenario().display(),
        dir.join("run").display(),
        nested_transport(&transport)
    );
    std::fs::write(dir.join("daemon.toml"), config).unwrap();
    let via = dir.join("via-relay.toml");
    let via = ["--transport", via.to_str().unwrap()];

    // 1. The genuine command, captured on its way.
    let mut daemon = start_sim_daemon(&dir);
    let r = ctl_with(&via, "hands-on");
    assert!(r.contains("Some(Accepted), mode Some(HandsOn)"), "{r}");
    let captured: u64 = next("captured").parse().unwrap();
    assert!(captured >= 1);
    terminate(&mut daemon, "daemon");

    // 2. A new daemon (its run goes to run-2); the capture replayed from another socket while
    //    we watch the daemon's telemetry (so no genuine command follows the replay in the same
    //    tick, where it would supersede the replay unverified).
    let mut daemon = start_sim_daemon(&dir);
    let config = trocar_shared::Config::from_toml(&transport).unwrap();
    let t = trocar_shared::Transport::new(&config).unwrap();
    let mut telemetry = t.subscriber::<trocar_shared::ControlTelemetry>().unwrap();
    let mut watch = |until_ticks: Option<u64>| -> trocar_shared::ControlTelemetry {
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        loop {
            if let Some(m) = telemetry.receive().unwrap() {
                assert_eq!(m.mode(), Some(trocar_shared::Mode::Monitor), "the replay was obeyed");
                if until_ticks.is_none_or(|n| m.timing.ticks >= n) {
                    return *m;
                }
            }
            assert!(std::time::Instant::now() < deadline, "no telemetry");
            // polling the telemetry port with a deadline
            std::thread::sleep(Duration::from_millis(2));
        }
    };
    watch(None);
    writeln!(relay.stdin.as_mut().unwrap(), "replay").unwrap();
    let replayed: u64 = next("replayed").parse().unwrap();
    assert!(replayed >= captured);
    let now = watch(None).timing.ticks;
    watch(Some(now + 200));
    terminate(&mut daemon, "daemon");
    relay.kill().ok();
    relay.wait().ok();

    let m = read_json(&dir.join("run-2/metrics.json"));
    assert_eq!(m["final_mode"], "monitor");
    let before_start = m["transport_drops"]["command"]["before_start"].as_u64().unwrap_or(0);
    assert!(
        before_start >= replayed,
        "{replayed} replayed, {before_start} dropped as before_start: {}",
        m["transport_drops"]
    );
}
