//! Publish → receive latency of both transports, cross-process, in one run.
//!
//! For each transport a `trocar-transport-probe` child publishes `TrocarEstimate` at 1 kHz for
//! `--seconds` (default 10); this process busy-polls a latest-value subscriber and records
//! `CLOCK_MONOTONIC now − header.stamp_ns` (the publisher's stamp; the clock is shared by
//! processes on one machine). Prints a Markdown table of p50 / p99 / p99.9 / max.
//!
//! `cargo bench -p trocar-shared --bench latency -- --seconds 10`

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use trocar_shared::clock::monotonic_ns;
use trocar_shared::{Config, Message, MessageKind, Subscriber, Transport, TrocarEstimate};

const PROBE: &str = env!("CARGO_BIN_EXE_trocar-transport-probe");
const RATE_HZ: u64 = 1000;

struct Row {
    name: &'static str,
    sent: u64,
    latencies_ns: Vec<u64>,
}

fn run(name: &'static str, toml: &str, seconds: u64) -> Row {
    let dir = std::env::temp_dir().join(format!("trocar-latency-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{}.toml", name.replace([' ', '+'], "_")));
    std::fs::write(&path, toml).unwrap();
    let config = Config::load(&path).unwrap();
    let transport = Transport::new(&config)
        .unwrap()
        .with_udp_port(MessageKind::TrocarEstimate, 0);
    let mut sub = transport.subscriber::<TrocarEstimate>().unwrap();
    let sent = seconds * RATE_HZ;
    let mut args = vec![
        "--config".to_string(),
        path.to_string_lossy().into_owned(),
        "--message".into(),
        "trocar_estimate".into(),
    ];
    if let Subscriber::Udp(s) = &sub {
        args.extend(["--udp-port".into(), s.local_addr().port().to_string()]);
    }
    args.extend([
        "publish".into(),
        "--rate-hz".into(),
        RATE_HZ.to_string(),
        "--count".into(),
        sent.to_string(),
    ]);
    let mut child = Command::new(PROBE)
        .args(&args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn probe");
    let mut ready = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut ready)
        .unwrap();
    assert!(ready.starts_with("ready"), "probe said {ready:?}");

    let mut latencies_ns = Vec::with_capacity(sent as usize);
    let deadline = Instant::now() + Duration::from_secs(seconds + 5);
    while Instant::now() < deadline {
        if let Some(msg) = sub.receive().unwrap() {
            let now = monotonic_ns();
            latencies_ns.push(now.saturating_sub(msg.header().stamp_ns));
            if msg.header().seq >= sent {
                break;
            }
        } else {
            std::hint::spin_loop();
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    Row {
        name,
        sent,
        latencies_ns,
    }
}

fn percentile(sorted: &[u64], p: f64) -> u64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn main() {
    let mut seconds = 10;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--seconds" {
            seconds = args.next().and_then(|s| s.parse().ok()).expect("--seconds N");
        }
    }
    let pid = std::process::id();
    let key = std::env::temp_dir().join(format!("trocar-latency-{pid}.key"));
    std::fs::write(&key, "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff").unwrap();
    let rows = [
        run(
            "iceoryx2",
            &format!("[iceoryx2]\nservice_prefix = \"trocar_bench_{pid}\"\n"),
            seconds,
        ),
        run("udp loopback", "transport = \"udp\"\n", seconds),
        run(
            "udp loopback + HMAC",
            &format!("transport = \"udp\"\n[udp]\nkey_file = \"{}\"\n", key.display()),
            seconds,
        ),
    ];
    let us = |ns: u64| ns as f64 / 1000.0;
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "\n{seconds} s at {RATE_HZ} Hz per transport, TrocarEstimate ({} B payload), publish → receive, µs\n",
        trocar_shared::messages::encoded_len::<TrocarEstimate>()
    )
    .unwrap();
    writeln!(out, "| transport | received / sent | p50 | p99 | p99.9 | max |").unwrap();
    writeln!(out, "|---|---|---|---|---|---|").unwrap();
    let mut p50 = Vec::new();
    for row in &rows {
        let mut l = row.latencies_ns.clone();
        l.sort_unstable();
        if l.is_empty() {
            writeln!(out, "| {} | 0 / {} | – | – | – | – |", row.name, row.sent).unwrap();
            continue;
        }
        p50.push(percentile(&l, 0.5));
        writeln!(
            out,
            "| {} | {} / {} | {:.1} | {:.1} | {:.1} | {:.1} |",
            row.name,
            l.len(),
            row.sent,
            us(percentile(&l, 0.5)),
            us(percentile(&l, 0.99)),
            us(percentile(&l, 0.999)),
            us(*l.last().unwrap()),
        )
        .unwrap();
    }
    if p50.len() >= 2 && p50[0] > 0 {
        writeln!(out, "\nUDP p50 / iceoryx2 p50 = {:.1}×", p50[1] as f64 / p50[0] as f64).unwrap();
    }
}
