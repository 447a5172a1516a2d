//! `trocar-bridge`: forwards selected services between iceoryx2 on this machine and UDP to
//! the other machine, so local processes always use iceoryx2 and only the wire is UDP.
//!
//! ```text
//! vision PC:  vision ─iceoryx2─> bridge ─UDP─> bridge ─iceoryx2─> control daemon   :control PC
//!                    <─iceoryx2─        <─UDP─        <─iceoryx2─
//! ```
//! `[bridge] to_udp` lists messages read from iceoryx2 and sent to `udp.peer_address`;
//! `from_udp` lists messages received on `udp.bind_address` and published on iceoryx2.
//! Each side's bridge lists the same message in opposite lists.
//!
//! Forwarding keeps latest-value semantics: each poll forwards the newest message that arrived
//! since the last one. The republishing publisher restamps the header with this machine's
//! clock, so downstream age checks measure time since arrival here. Prints `ready` on stdout
//! once every port exists (and with `--report-drops` a `drops …` line per change). A restarted
//! bridge rejects UDP frames captured before its restart (`before_start`, see `replay`).

use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use trocar_shared::{with_message_type, Config, Message, MessageKind, Publisher, Subscriber, Transport, TransportKind};

#[derive(Parser)]
#[command(about = "Forward trocar messages between iceoryx2 (local) and UDP (remote)")]
struct Cli {
    /// Transport config (TOML) with a `[bridge]` section.
    #[arg(long)]
    config: PathBuf,
    /// Sleep between polls, µs (the forwarding latency added on top of the wire).
    #[arg(long, default_value_t = 50)]
    poll_us: u64,
    /// Log forwarding and drop counts this often, s.
    #[arg(long, default_value_t = 10)]
    stats_s: u64,
    /// Print `drops <message> <reason>=<n> …` on stdout whenever a drop counter changes (tests).
    #[arg(long)]
    report_drops: bool,
}

/// One forwarded direction of one message type.
trait Pipe {
    /// Forward the newest message that arrived, if any; returns whether one was forwarded.
    fn pump(&mut self) -> Result<bool>;
    /// For the stats line.
    fn describe(&self) -> String;
    /// Drops so far, all reasons.
    fn drops_total(&self) -> u64;
    /// `drops <message> <reason>=<n> …`.
    fn drops_line(&self) -> String;
}

struct Forward<T: Message> {
    from: Subscriber<T>,
    to: Publisher<T>,
    direction: &'static str,
    /// iceoryx2 → UDP: what is forwarded leaves this host (`TrocarEstimate::leaving_host`).
    to_udp: bool,
    forwarded: u64,
    send_failures: u64,
}

impl<T: Message> Pipe for Forward<T> {
    fn pump(&mut self) -> Result<bool> {
        let Some(mut msg) = self.from.receive()?.copied() else {
            return Ok(false);
        };
        if self.to_udp {
            // A local estimate's capture is on this host's clock: say so to the far side.
            if let Some(e) = (&mut msg as &mut dyn std::any::Any).downcast_mut::<trocar_shared::TrocarEstimate>() {
                e.leaving_host();
            }
        }
        match self.to.publish(&msg) {
            Ok(_) => self.forwarded += 1,
            // A full socket buffer or a vanished subscriber loses this sample, not the bridge.
            Err(_) => self.send_failures += 1,
        }
        Ok(true)
    }

    fn describe(&self) -> String {
        format!(
            "{} {}: forwarded={} send_failures={} drops=[{}]",
            T::KIND.name(),
            self.direction,
            self.forwarded,
            self.send_failures,
            self.nonzero_drops()
        )
    }

    fn drops_total(&self) -> u64 {
        self.from.drops().total()
    }

    fn drops_line(&self) -> String {
        format!("drops {} {}", T::KIND.name(), self.nonzero_drops())
    }
}

impl<T: Message> Forward<T> {
    fn nonzero_drops(&self) -> String {
        let drops: Vec<String> = self
            .from
            .drops()
            .nonzero()
            .map(|(r, n)| format!("{}={n}", r.name()))
            .collect();
        drops.join(" ")
    }
}

fn pipe<T: Message>(transport: &Transport, to_udp: bool) -> Result<Box<dyn Pipe>> {
    let (from, to, direction) = if to_udp {
        (TransportKind::Iceoryx2, TransportKind::Udp, "iceoryx2->udp")
    } else {
        (TransportKind::Udp, TransportKind::Iceoryx2, "udp->iceoryx2")
    };
    Ok(Box::new(Forward::<T> {
        from: transport
            .subscriber_on(from)
            .with_context(|| format!("{} subscriber", T::KIND.name()))?,
        to: transport
            .publisher_on(to)
            .with_context(|| format!("{} publisher", T::KIND.name()))?,
        direction,
        to_udp,
        forwarded: 0,
        send_failures: 0,
    }))
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    anyhow::ensure!(
        (1..=86_400).contains(&cli.stats_s),
        "--stats-s {}: must be 1..=86400",
        cli.stats_s
    );
    anyhow::ensure!(
        cli.poll_us <= 1_000_000,
        "--poll-us {}: must be <= 1000000",
        cli.poll_us
    );
    let config = Config::load(&cli.config)?;
    let transport = Transport::new(&config)?;
    let (to_udp, from_udp) = config.bridge_kinds();
    let mut pipes: Vec<Box<dyn Pipe>> = Vec::new();
    for (kinds, to_udp) in [(&to_udp, true), (&from_udp, false)] {
        for kind in kinds {
            let kind: MessageKind = *kind;
            pipes.push(with_message_type!(kind, T => pipe::<T>(&transport, to_udp))?);
        }
    }
    anyhow::ensure!(
        !pipes.is_empty(),
        "bridge: nothing to forward (bridge.to_udp and bridge.from_udp are empty)"
    );
    for p in &pipes {
        tracing::info!("bridging {}", p.describe());
    }
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "ready")?;
        out.flush()?;
    }
    let poll = Duration::from_micros(cli.poll_us);
    let stats_every = Duration::from_secs(cli.stats_s);
    let mut next_stats = Instant::now() + stats_every;
    let mut reported: Vec<u64> = vec![0; pipes.len()];
    loop {
        let mut busy = false;
        for (p, reported) in pipes.iter_mut().zip(reported.iter_mut()) {
            busy |= p.pump()?;
            if cli.report_drops && p.drops_total() != *reported {
                *reported = p.drops_total();
                let mut out = std::io::stdout().lock();
                writeln!(out, "{}", p.drops_line())?;
                out.flush()?;
            }
        }
        if !busy {
            std::thread::sleep(poll);
        }
        if Instant::now() >= next_stats {
            next_stats += stats_every;
            for p in &pipes {
                tracing::info!("{}", p.describe());
            }
        }
    }
}
