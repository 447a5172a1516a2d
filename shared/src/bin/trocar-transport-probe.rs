//! Test peer for the transports: publishes or subscribes one message type in its own process,
//! so integration tests and the latency benchmark cross a real process boundary.
//!
//! Protocol on stdout (one line each, flushed):
//! * `ready` — the port exists (publisher created / subscriber connected); for a UDP
//!   subscriber `ready <port>` with the bound port.
//! * `recv <hex>` — subscriber: the bincode encoding of one received message.
//! * `drops <reason>=<n> …` — subscriber, before exiting (and with `--report-drops` whenever
//!   they change): non-zero drop counters.
//! * `verify max_per_call=<n> total=<n>` — UDP subscriber, before exiting: HMAC verifications.
//!
//! A publisher sends `Example::example(base + i)` for i = 1, 2, … at `--rate-hz` until
//! `--count` messages were sent or its stdin closes (so it dies with its parent's handle).

use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use trocar_shared::messages::encode;
use trocar_shared::sample::Example;
use trocar_shared::{with_message_type, Config, MessageKind, Transport, TransportKind};

#[derive(Parser)]
#[command(about = "Publish or subscribe one trocar message type (test and benchmark peer)")]
struct Cli {
    /// Transport config (TOML); defaults if absent.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override `transport` from the config.
    #[arg(long, value_parser = parse_transport)]
    transport: Option<TransportKind>,
    /// Message name, e.g. trocar_estimate.
    #[arg(long)]
    message: String,
    /// Override this message's UDP port (0 = ephemeral, subscriber only).
    #[arg(long)]
    udp_port: Option<u16>,
    #[command(subcommand)]
    role: Role,
}

#[derive(Subcommand)]
enum Role {
    /// Publish examples.
    Publish {
        /// Messages per second.
        #[arg(long, default_value_t = 1000.0)]
        rate_hz: f64,
        /// Stop after this many (default: until stdin closes).
        #[arg(long)]
        count: Option<u64>,
        /// Example index offset, so restarted publishers send different content.
        #[arg(long, default_value_t = 0)]
        base: u64,
    },
    /// Receive and print messages.
    Subscribe {
        /// Exit after this many messages.
        #[arg(long, default_value_t = 1)]
        count: u64,
        /// Give up after this many seconds.
        #[arg(long, default_value_t = 20.0)]
        timeout_s: f64,
        /// Print a `drops` line every time a drop counter changes.
        #[arg(long)]
        report_drops: bool,
    },
}

fn parse_transport(s: &str) -> Result<TransportKind, String> {
    match s {
        "iceoryx2" => Ok(TransportKind::Iceoryx2),
        "udp" => Ok(TransportKind::Udp),
        _ => Err(format!("{s:?}: expected iceoryx2 or udp")),
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let mut config = match &cli.config {
        Some(path) => Config::load(path)?,
        None => Config::default(),
    };
    if let Some(t) = cli.transport {
        config.transport = t;
    }
    match cli.role {
        Role::Publish { rate_hz, .. } if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1e6) => {
            bail!("--rate-hz {rate_hz}: must be > 0 and <= 1000000")
        }
        Role::Subscribe { timeout_s, .. } if !(timeout_s.is_finite() && timeout_s > 0.0 && timeout_s <= 86_400.0) => {
            bail!("--timeout-s {timeout_s}: must be > 0 and <= 86400")
        }
        _ => {}
    }
    let Some(kind) = MessageKind::from_name(&cli.message) else {
        bail!("--message {:?}: unknown message", cli.message);
    };
    let transport = Transport::new(&config)?;
    // Applied after validation: port 0 is not a valid configured port, but an ephemeral
    // subscriber port is what parallel tests need.
    let mut transport = transport;
    if let Some(port) = cli.udp_port {
        transport = transport.with_udp_port(kind, port);
    }
    with_message_type!(kind, T => run::<T>(&transport, &cli.role))
}

fn say(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

fn run<T: Example>(transport: &Transport, role: &Role) -> Result<()> {
    match *role {
        Role::Publish { rate_hz, count, base } => publish::<T>(transport, rate_hz, count, base),
        Role::Subscribe {
            count,
            timeout_s,
            report_drops,
        } => subscribe::<T>(transport, count, timeout_s, report_drops),
    }
}

fn publish<T: Example>(transport: &Transport, rate_hz: f64, count: Option<u64>, base: u64) -> Result<()> {
    let mut publisher = transport.publisher::<T>().context("publisher")?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let stdin = std::io::stdin();
            for line in stdin.lock().lines() {
                if line.is_err() {
                    break;
                }
            }
            stop.store(true, Ordering::Relaxed);
        });
    }
    say("ready");
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let start = Instant::now();
    let mut i = 1;
    while !stop.load(Ordering::Relaxed) && count.is_none_or(|c| i <= c) {
        // Absolute deadlines: the rate does not drift with the time publish takes.
        let deadline = start + period * (i as u32);
        if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        // A UDP frame dropped by a full socket buffer is fine here; the receiver counts gaps.
        let _ = publisher.publish(&T::example(base + i));
        i += 1;
    }
    Ok(())
}

fn drops_line(drops: &trocar_shared::drops::DropCounters) -> String {
    let drops: Vec<String> = drops.nonzero().map(|(r, n)| format!("{}={n}", r.name())).collect();
    format!("drops {}", drops.join(" "))
}

fn subscribe<T: Example>(transport: &Transport, count: u64, timeout_s: f64, report_drops: bool) -> Result<()> {
    let mut subscriber = transport.subscriber::<T>().context("subscriber")?;
    match &subscriber {
        trocar_shared::Subscriber::Udp(s) => say(&format!("ready {}", s.local_addr().port())),
        trocar_shared::Subscriber::Iceoryx2(_) => say("ready"),
    }
    let deadline = Instant::now() + Duration::from_secs_f64(timeout_s);
    let mut got = 0;
    let mut buf = [0u8; trocar_shared::messages::MAX_PAYLOAD_LEN];
    let mut reported = 0;
    while got < count {
        if Instant::now() > deadline {
            bail!("timed out after {got} of {count} messages");
        }
        let received = subscriber.receive()?.copied();
        if report_drops && subscriber.drops().total() != reported {
            reported = subscriber.drops().total();
            say(&drops_line(subscriber.drops()));
        }
        if let Some(msg) = received {
            let n = encode(&msg, &mut buf)?;
            say(&format!("recv {}", hex(&buf[..n])));
            got += 1;
        } else {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    say(&drops_line(subscriber.drops()));
    if let trocar_shared::Subscriber::Udp(s) = &subscriber {
        say(&format!(
            "verify max_per_call={} total={}",
            s.max_verifications_per_call(),
            s.verifications()
        ));
    }
    Ok(())
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
