//! `trocar-control`: the control-side command line (robot model tools today; simulator,
//! daemon and reproductions as their issues land).

use anyhow::Result;
use clap::{Parser, Subcommand};

mod cli;

#[derive(Parser)]
#[command(name = "trocar-control", version, about = "trocar control side: robot model, simulator and control daemon for a KUKA LWR4+ holding a laparoscopic tool through a trocar", long_about = None)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Inspect and evaluate a robot model (URDF → kinematics and dynamics).
    Model {
        #[command(subcommand)]
        command: cli::model::ModelCommand,
    },
    /// The demo: today it shows the shipped LWR4+ model; the simulated surgical run arrives with
    /// the simulator, controller and pipeline issues.
    Demo,
}

fn main() {
    let args = Args::parse();
    let result: Result<()> = match args.command {
        Command::Model { command } => cli::model::run(command),
        Command::Demo => cli::model::demo(),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
