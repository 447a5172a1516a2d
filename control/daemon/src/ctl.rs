//! `trocar-control ctl`: send a command to the daemon over the transport's command channel and
//! print its reply (or the latest telemetry for `status`).

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use std::time::{Duration, Instant};
use trocar_shared::{Command, CommandKind, ControlTelemetry, ControllerKind, Reply, Transport};

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum CtlCommand {
    HandsOn,
    RegisterTrocar,
    Teleop,
    Stop,
    Status,
}

#[derive(Args, Debug)]
pub struct CtlArgs {
    pub command: CtlCommand,
    #[arg(long, default_value = "trocar")]
    pub iox_prefix: String,
    /// The daemon's transport config (e.g. a demo run folder's `transport.toml`, UDP with its
    /// key); default: iceoryx2 with `--iox-prefix`.
    #[arg(long)]
    pub transport: Option<std::path::PathBuf>,
    /// Wait this long for the reply (s).
    #[arg(long, default_value_t = 2.0)]
    pub timeout_s: f64,
}

pub fn run(args: CtlArgs) -> Result<()> {
    let config = match &args.transport {
        Some(path) => trocar_shared::Config::load(path).map_err(|e| anyhow::anyhow!("--transport {e}"))?,
        None => {
            let mut c = trocar_shared::Config::default();
            c.iceoryx2.service_prefix = args.iox_prefix.clone();
            c
        }
    };
    let transport = Transport::new(&config)?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout_s);
    let kind = match args.command {
        CtlCommand::HandsOn => CommandKind::HandsOn,
        CtlCommand::RegisterTrocar => CommandKind::RegisterTrocar,
        CtlCommand::Teleop => CommandKind::Teleop,
        CtlCommand::Stop => CommandKind::Stop,
        CtlCommand::Status => {
            let mut telemetry = transport.subscriber::<ControlTelemetry>().map_err(|e| {
                anyhow::anyhow!(
                    "{e}: `status` listens to the telemetry, whose UDP port belongs to its subscriber (vision); \
                     ask there, or on the iceoryx2 side of a trocar-bridge"
                )
            })?;
            while Instant::now() < deadline {
                if let Some(t) = telemetry.receive()? {
                    println!(
                        "mode={:?} safety={:?} controller={:?} rcm_error_m={:.4} ticks={} max_tick_us={:.1}",
                        t.mode(),
                        t.safety(),
                        t.controller(),
                        t.rcm_error_m,
                        t.timing.ticks,
                        t.timing.max_tick_ns as f64 / 1e3
                    );
                    return Ok(());
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            bail!(
                "no telemetry within {} s (is the daemon running with prefix '{}'?)",
                args.timeout_s,
                args.iox_prefix
            );
        }
    };
    let mut replies = transport.subscriber::<Reply>()?;
    let mut commands = transport.publisher::<Command>()?;
    // Unique enough per invocation; the daemon answers each request id once.
    let request_id = trocar_shared::clock::realtime_ns() / 1000;
    let command = Command::new(request_id, kind, ControllerKind::None);
    let mut next_send = Instant::now();
    while Instant::now() < deadline {
        if Instant::now() >= next_send {
            // Re-publish until answered: a daemon that subscribed late still gets it, and the
            // request id makes repeats harmless.
            commands.publish(&command)?;
            next_send = Instant::now() + Duration::from_millis(100);
        }
        if let Some(r) = replies.receive()? {
            if r.request_id == request_id {
                println!("{:?}: {:?}, mode {:?}", kind, r.result(), r.mode());
                return Ok(());
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    bail!(
        "no reply within {} s (is the daemon running with prefix '{}'?)",
        args.timeout_s,
        args.iox_prefix
    )
}
