//! `trocar-control`: the control-side command line — robot model tools, the simulator, the
//! papers' reproductions, the FRI daemon and its robot emulator.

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
    /// Run a simulator scenario headlessly: `sim scenarios/demo.toml --out runs/demo`.
    Sim(cli::sim::SimArgs),
    /// The control daemon: drive the LWR4+ over FRI (or the in-process simulator).
    Daemon(cli::daemon::DaemonArgs),
    /// The KRC side of FRI over UDP, serving the simulator plant (for tests without hardware).
    SimRobot(cli::sim_robot::SimRobotArgs),
    /// Send a command to a running daemon (hands-on, register-trocar, teleop, stop, status).
    Ctl(cli::ctl::CtlArgs),
    /// Test helper: publish a constant TrocarEstimate like a vision process.
    #[command(hide = true)]
    VisionStub(cli::sim_robot::VisionStubArgs),
    /// Run every paper's experiment and write a Markdown report with figures.
    Reproduce(cli::reproduce::ReproduceArgs),
    /// The demo on the built-in simulator: breathing trocar, nurse push, `secs`; writes a run folder.
    Demo(cli::demo::DemoArgs),
}

fn main() {
    let args = Args::parse();
    let result: Result<()> = match args.command {
        Command::Model { command } => cli::model::run(command),
        Command::Sim(args) => cli::sim::run(args),
        Command::Daemon(args) => cli::daemon::run(args),
        Command::SimRobot(args) => cli::sim_robot::run(args),
        Command::Ctl(args) => cli::ctl::run(args),
        Command::VisionStub(args) => cli::sim_robot::run_vision_stub(args),
        Command::Reproduce(args) => cli::reproduce::run(args),
        Command::Demo(args) => cli::demo::run(args),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
