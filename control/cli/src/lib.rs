//! `trocar-control`: the control-side command line — robot model tools, the simulator, the
//! papers' reproductions, the FRI daemon and its robot emulator; one module per subcommand.
//! In the library so that the cross-process tests (`tests/`) can build the same program.
pub mod commands;
pub mod plots;
pub mod reproduce;
pub mod sweep;

use commands::{fri_attack, model, reproduce as reproduce_cmd, sim, sim_robot, sweep as sweep_cmd};
use trocar_daemon::{cli as daemon, ctl};

use anyhow::Result;
use clap::{Parser, Subcommand};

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
        command: model::ModelCommand,
    },
    /// Run a simulator scenario headlessly: `sim scenarios/demo.toml --out runs/demo`.
    Sim(sim::SimArgs),
    /// The control daemon: drive the LWR4+ over FRI (or the in-process simulator).
    Daemon(daemon::DaemonArgs),
    /// The KRC side of FRI over UDP, serving the simulator plant (for tests without hardware).
    SimRobot(sim_robot::SimRobotArgs),
    /// Send a command to a running daemon (hands-on, register-trocar, teleop, stop, status).
    Ctl(ctl::CtlArgs),
    /// Test helper: publish a constant TrocarEstimate like a vision process.
    #[command(hide = true)]
    VisionStub(sim_robot::VisionStubArgs),
    /// Test helper: a second FRI sender forging command-mode measurements (safety tests).
    #[command(hide = true)]
    FriAttack(fri_attack::FriAttackArgs),
    /// Run every paper's experiment and write a Markdown report with figures.
    Reproduce(reproduce_cmd::ReproduceArgs),
    /// Re-run the daemon's tick on a recorded run (RUN_DIR/inputs.bin) and check that every
    /// commanded torque comes out bit for bit; reports the first divergence.
    Replay(daemon::ReplayArgs),
    /// Robustness sweep: controllers across randomised situations (sweep.json, sweep.png).
    Sweep(sweep_cmd::SweepArgs),
}

/// Parses the command line and runs the subcommand; exits with status 1 on error.
pub fn main() {
    let args = Args::parse();
    let result: Result<()> = match args.command {
        Command::Model { command } => model::run(command),
        Command::Sim(args) => sim::run(args),
        Command::Daemon(args) => daemon::run(args),
        Command::SimRobot(args) => sim_robot::run(args),
        Command::Ctl(args) => ctl::run(args),
        Command::VisionStub(args) => sim_robot::run_vision_stub(args),
        Command::FriAttack(args) => fri_attack::run(args),
        Command::Reproduce(args) => reproduce_cmd::run(args),
        Command::Sweep(args) => sweep_cmd::run(args),
        Command::Replay(args) => trocar_daemon::replay::run_cli(&args.run_dir),
    };
    if let Err(e) = result {
        eprintln!("error: {}", trocar_shared::error_text::error_chain(e.as_ref()));
        std::process::exit(1);
    }
}
