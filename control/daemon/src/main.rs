//! `trocar-daemon`: the control-PC program — the 1 kHz control daemon and its command client.
//! It links no plotting, font or progress-bar crate (`trocar-control` is the lab's toolbox).

use clap::{Parser, Subcommand};
use trocar_daemon::{cli, ctl};

#[derive(Parser)]
#[command(
    name = "trocar-daemon",
    version,
    about = "trocar control daemon for a KUKA LWR4+ over FRI (or the in-process simulator): run the 1 kHz loop, or send it a command"
)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the control daemon (docs/operations.md).
    Run(cli::DaemonArgs),
    /// Send a command to a running daemon (hands-on, register-trocar, teleop, stop, status).
    Ctl(ctl::CtlArgs),
    /// Re-run the tick of a recorded run (RUN_DIR/inputs.bin) and check that every commanded
    /// torque comes out bit for bit; reports the first divergence.
    Replay(cli::ReplayArgs),
}

fn main() {
    let result = match Args::parse().command {
        Command::Run(args) => cli::run(args),
        Command::Ctl(args) => ctl::run(args),
        Command::Replay(args) => trocar_daemon::replay::run_cli(&args.run_dir),
    };
    if let Err(e) = result {
        eprintln!("error: {}", trocar_shared::error_text::error_chain(e.as_ref()));
        std::process::exit(1);
    }
}
