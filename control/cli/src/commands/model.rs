//! `trocar-control model show|eval`.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use std::path::PathBuf;
use trocar_model::{eval, Chain, LoadOptions, LWR4PLUS_BASE, LWR4PLUS_TIP, LWR4PLUS_URDF};

/// Which chain of which URDF (shared by `show` and `eval`).
#[derive(Args)]
pub struct ChainArgs {
    /// URDF file (default: the shipped LWR4+ with its 0.22 m tool).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Base link of the chain.
    #[arg(long, default_value = LWR4PLUS_BASE)]
    base: String,
    /// Tip frame (a URDF link) of the chain.
    #[arg(long, default_value = LWR4PLUS_TIP)]
    tip: String,
    /// Lock a moving joint off the chain at a position, e.g. `--lock finger_joint=0.02`.
    #[arg(long = "lock", value_name = "JOINT=POS")]
    locks: Vec<String>,
}

#[derive(Subcommand)]
pub enum ModelCommand {
    /// Print the chain: joints with limits, bodies with masses, named frames.
    Show {
        #[command(flatten)]
        chain: ChainArgs,
    },
    /// Evaluate FK, tip Jacobian, M, g, C q̇ + g, C and forward dynamics at one state.
    Eval {
        #[command(flatten)]
        chain: ChainArgs,
        /// Joint positions, base to tip, comma separated (rad or m).
        #[arg(long, allow_hyphen_values = true)]
        q: String,
        /// Joint velocities (default: zeros).
        #[arg(long, allow_hyphen_values = true)]
        qd: Option<String>,
        /// Print one JSON object (fk_tip, jacobian_tip, mass, gravity, nle, coriolis,
        /// aba_zero_torque, …) instead of an indented one.
        #[arg(long)]
        json: bool,
    },
}

fn parse_list(name: &str, text: &str) -> Result<Vec<f64>> {
    text.split(',')
        .enumerate()
        .map(|(i, s)| {
            s.trim()
                .parse::<f64>()
                .with_context(|| format!("--{name}: value {} ('{}') is not a number", i + 1, s.trim()))
        })
        .collect()
}

fn load(args: &ChainArgs) -> Result<Chain> {
    let ChainArgs { urdf, base, tip, locks } = args;
    let mut options = LoadOptions::default();
    for lock in locks {
        let (joint, at) = lock
            .split_once('=')
            .with_context(|| format!("--lock '{lock}': expected JOINT=POSITION"))?;
        let at: f64 = at
            .parse()
            .with_context(|| format!("--lock '{lock}': position is not a number"))?;
        options = options.lock_joint(joint, at);
    }
    let chain = match urdf {
        Some(path) => Chain::from_urdf_file(path, base, tip, &options)?,
        None => Chain::from_urdf_str(LWR4PLUS_URDF, base, tip, &options)?,
    };
    Ok(chain)
}

pub fn run(command: ModelCommand) -> Result<()> {
    match command {
        ModelCommand::Show { chain } => {
            let chain = load(&chain)?;
            print_chain(&chain);
            Ok(())
        }
        ModelCommand::Eval { chain, q, qd, json } => {
            let chain = load(&chain)?;
            let q = parse_list("q", &q)?;
            let qd = match qd {
                Some(text) => parse_list("qd", &text)?,
                None => vec![0.0; chain.dof()],
            };
            let report = eval::evaluate(&chain, &q, &qd)?;
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!("{}", serde_json::to_string_pretty(&report)?);
            }
            Ok(())
        }
    }
}

fn print_chain(chain: &Chain) {
    println!(
        "robot '{}': {} → {}, {} moving joints",
        chain.robot_name,
        chain.base_link,
        chain.tip_frame,
        chain.dof()
    );
    println!(
        "{:<16} {:<10} {:>9} {:>9} {:>8} {:>8} {:>8}  body (merged)",
        "joint", "type", "lower", "upper", "vel", "effort", "mass kg"
    );
    for j in &chain.joints {
        let kind = if j.continuous {
            "continuous"
        } else if j.kind == trocar_model::JointKind::Prismatic {
            "prismatic"
        } else {
            "revolute"
        };
        println!(
            "{:<16} {:<10} {:>9.4} {:>9.4} {:>8.4} {:>8.2} {:>8.4}  {}",
            j.name, kind, j.limits.lower, j.limits.upper, j.limits.velocity, j.limits.effort, j.inertia.m, j.child_link
        );
    }
    println!(
        "moving mass {:.4} kg, fixed to base {:.4} kg",
        chain.moving_mass(),
        chain.base_mass
    );
    println!(
        "frames: {}",
        chain
            .frames
            .iter()
            .map(|f| f.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
}
