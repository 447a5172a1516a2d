//! The daemon's live view (issue 14): a Foxglove WebSocket client in the test subscribes to the
//! daemon's channels and decodes what it receives, while the 1 kHz loop keeps its deadlines —
//! compared, in the same test, with a run of the same length with the server off.

mod daemon_common;

use daemon_common::*;
use foxglove::Decode;
use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::Child;
use std::time::{Duration, Instant};
use trocar_recording::client::LiveClient;
use trocar_recording::records::JointStates;

const SECONDS: f64 = 8.0;

/// A sim-backend daemon teleoperating for `SECONDS`, with `live` in its `[run]` table. Returns
/// the child and its stdout lines (the live address is printed before the ready line).
fn start(dir: &Path, prefix: &str, live: &str) -> (Child, std::sync::mpsc::Receiver<String>) {
    let config = format!(
        r#"
[robot]
backend = "sim"
scenario = "{}"
[trocar]
source = "sim"
[controller]
name = "ihrcc"
[start]
mode = "teleop"
[run]
dir = "{}"
duration_s = {SECONDS}
{live}
[transport.iceoryx2]
service_prefix = "{prefix}"
"#,
        scenario().display(),
        dir.join("run").display()
    );
    std::fs::write(dir.join("daemon.toml"), config).unwrap();
    let mut child = spawn_on_config(dir);
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    (child, rx)
}

fn missed_and_ticks(dir: &Path) -> (u64, u64) {
    let m = read_json(&dir.join("run/metrics.json"));
    (
        m["loop"]["missed_deadlines"].as_u64().unwrap(),
        m["loop"]["ticks"].as_u64().unwrap(),
    )
}

#[test]
fn a_foxglove_client_receives_decodable_frames_at_the_advertised_rates_while_the_loop_keeps_its_deadlines() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // Baseline: the same run with the server off.
    let quiet = temp_dir("live-off");
    let (mut child, _lines) = start(&quiet, &prefix("liveoff"), "");
    wait_exit(&mut child, Duration::from_secs_f64(SECONDS + 30.0), "daemon (live off)");
    let (quiet_missed, quiet_ticks) = missed_and_ticks(&quiet);

    let dir = temp_dir("live-on");
    let (mut child, lines) = start(&dir, &prefix("liveon"), r#"live = "127.0.0.1:0""#);
    let url = loop {
        let line = lines
            .recv_timeout(Duration::from_secs(30))
            .expect("no live address printed");
        if let Some(url) = trocar_recording::live_url_in(&line) {
            break url.to_string();
        }
        assert!(!line.starts_with("ready"), "ready before the live address");
    };
    assert!(url.starts_with("ws://127.0.0.1:"), "{url}: loopback by default");
    // Subscribe to each channel as it is advertised; count and decode what arrives.
    let wanted = ["/joint_states", "/tf", "/tip", "/scene"];
    let mut ws = LiveClient::connect(&url, &wanted, Duration::from_millis(200)).expect("connect to the live server");
    let mut received: HashMap<String, (u32, Option<Instant>, Option<Instant>)> = HashMap::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs_f64(SECONDS - 2.0) {
        let Some(m) = ws.receive().expect("live connection") else {
            continue;
        };
        let payload = m.payload.as_slice();
        match m.topic.as_str() {
            "/joint_states" => {
                let v: JointStates = serde_json::from_slice(payload).unwrap();
                assert_eq!(v.name.len(), 7);
                assert_eq!(v.position.len(), 7);
            }
            "/tf" => {
                let tf = foxglove::messages::FrameTransforms::decode(payload).unwrap();
                assert!(tf.transforms.len() >= 9, "{} transforms", tf.transforms.len());
            }
            "/tip" => {
                let p = foxglove::messages::PoseInFrame::decode(payload).unwrap();
                let q = p.pose.unwrap().orientation.unwrap();
                let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
                assert!((norm - 1.0).abs() < 1e-9, "orientation norm {norm}");
            }
            _ => {
                foxglove::messages::SceneUpdate::decode(payload).unwrap();
            }
        }
        let e = received.entry(m.topic).or_insert((0, None, None));
        e.0 += 1;
        let now = Instant::now();
        e.1.get_or_insert(now);
        e.2 = Some(now);
    }
    drop(ws);
    wait_exit(&mut child, Duration::from_secs_f64(SECONDS + 30.0), "daemon (live on)");
    let (missed, ticks) = missed_and_ticks(&dir);
    // Rates: joint states and poses at the log rate (every 5th cycle: 200 Hz), transforms and
    // scene at 50 Hz; measured over the span the client received them (≥ 4 s).
    for (topic, rate_hz) in [
        ("/joint_states", 200.0),
        ("/tip", 200.0),
        ("/tf", 50.0),
        ("/scene", 50.0),
    ] {
        let (n, first, last) = received
            .get(topic)
            .copied()
            .unwrap_or_else(|| panic!("nothing on {topic}"));
        let span = last.unwrap().duration_since(first.unwrap()).as_secs_f64();
        eprintln!(
            "{topic}: {n} from {:.2} s to {:.2} s",
            first.unwrap().duration_since(start).as_secs_f64(),
            last.unwrap().duration_since(start).as_secs_f64()
        );
        assert!(span > 4.0, "{topic}: received over {span:.1} s only");
        let measured = (n - 1) as f64 / span;
        eprintln!("{topic}: {n} messages, {measured:.1} Hz (advertised rate {rate_hz} Hz)");
        assert!(
            (0.8 * rate_hz..=1.2 * rate_hz).contains(&measured),
            "{topic}: {measured:.1} Hz against {rate_hz} Hz"
        );
    }
    eprintln!("missed deadlines: live on {missed} of {ticks}, live off {quiet_missed} of {quiet_ticks}");
    assert!(
        missed <= quiet_missed + ticks / 100,
        "the live server cost the loop deadlines: {missed} missed (off: {quiet_missed}) of {ticks}"
    );
}
