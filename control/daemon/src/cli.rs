//! `trocar-control daemon`: the control daemon (docs/operations.md).

use crate::{config::Backend, run_daemon, DaemonConfig};
use anyhow::Result;
use clap::Args;
use std::io::Write;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct DaemonArgs {
    /// Daemon config (TOML; schema in docs/operations.md).
    #[arg(long)]
    pub config: PathBuf,
    /// Override `run.dir`.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Override `run.duration_s`.
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Override `robot.fri_bind` (e.g. 127.0.0.1:0 for an ephemeral port).
    #[arg(long)]
    pub fri_bind: Option<String>,
    /// Override `transport.iceoryx2.service_prefix`.
    #[arg(long)]
    pub iox_prefix: Option<String>,
    /// Serve the run live to Foxglove (WebSocket) on ADDR; without a value 127.0.0.1:8765.
    /// Listens on another interface only if told to (e.g. `--live 0.0.0.0:8765`).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub live: Option<std::net::SocketAddr>,
}

pub fn run(args: DaemonArgs) -> Result<()> {
    let mut config = DaemonConfig::load(&args.config)?;
    if let Some(d) = args.run_dir {
        config.run.dir = d;
    }
    if let Some(d) = args.duration_s {
        config.run.duration_s = Some(d);
    }
    if let Some(b) = args.fri_bind {
        config.robot.fri_bind = b;
    }
    if let Some(p) = args.iox_prefix {
        config.transport.iceoryx2.service_prefix = p;
    }
    if let Some(a) = args.live {
        config.run.live = Some(a);
    }
    config.validate()?;
    let backend = config.robot.backend;
    let summary = run_daemon(&config, |addr| {
        let mut out = std::io::stdout();
        match (backend, addr) {
            (Backend::Fri, Some(a)) => {
                let _ = writeln!(out, "ready fri_port={} fri_addr={a}", a.port());
            }
            _ => {
                let _ = writeln!(out, "ready backend=sim");
            }
        }
        let _ = out.flush();
    })?;
    println!("run folder: {}", summary.dir.display());
    println!("final mode: {}", summary.record.final_mode);
    Ok(())
}

/// `replay RUN_DIR`.
#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// A daemon run folder (with config.toml, scenario.toml and inputs.bin).
    pub run_dir: PathBuf,
}
