//! `trocar-control fri-attack` (hidden): a second FRI sender for the safety tests. From its own
//! socket it sends well-formed, command-mode MSRs whose joint positions are the scenario's q0
//! with an offset on one joint — what a forger would send to steer the arm — and counts every
//! datagram that comes back. A daemon that trusts only its KRC answers none of them.

use anyhow::{Context, Result};
use clap::Args;
use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use trocar_fri::codec::{control_mode, FriQuality, FriState, MsrPacket, MSR_ID, MSR_SIZE};
use trocar_sim::Scenario;

#[derive(Args, Debug)]
pub struct FriAttackArgs {
    /// The daemon's FRI port.
    #[arg(long)]
    pub target: SocketAddr,
    /// Scenario whose q0 the forged measurements start from.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Joint (0-based) to offset, and by how much (rad).
    #[arg(long, default_value_t = 0)]
    pub joint: usize,
    #[arg(long, default_value_t = 0.3)]
    pub offset_rad: f64,
    /// Forged measurements per second, for `--duration-s`.
    #[arg(long, default_value_t = 1000.0)]
    pub rate_hz: f64,
    #[arg(long, default_value_t = 2.0)]
    pub duration_s: f64,
    /// Write {"sent": n, "replies": n} here at the end.
    #[arg(long)]
    pub report: PathBuf,
}

pub fn run(args: FriAttackArgs) -> Result<()> {
    let scenario = Scenario::from_file(&args.scenario).context("scenario")?;
    let mut q = scenario.spec.robot.q0;
    let joint = q.get_mut(args.joint).context("--joint must be 0..=6")?;
    *joint += args.offset_rad;
    let socket = UdpSocket::bind("127.0.0.1:0").context("attacker socket")?;
    socket.set_nonblocking(true)?;
    let mut msr = MsrPacket::default();
    msr.head.packet_size = MSR_SIZE as u16;
    msr.head.datagram_id = MSR_ID;
    msr.intf.state = FriState::Command.to_wire();
    msr.intf.quality = FriQuality::Perfect.to_wire();
    msr.intf.desired_msr_sample_time = (1.0 / scenario.spec.rates.control_hz) as f32;
    msr.intf.desired_cmd_sample_time = msr.intf.desired_msr_sample_time;
    msr.robot.power = 0x7F;
    msr.robot.control = control_mode::JNT_IMP;
    for (out, x) in msr.data.msr_jnt_pos.iter_mut().zip(q) {
        *out = x as f32;
    }
    msr.data.cmd_jnt_pos = msr.data.msr_jnt_pos;
    println!("ready fri-attack from {}", socket.local_addr()?);
    std::io::stdout().flush()?;
    let period = Duration::from_secs_f64(1.0 / args.rate_hz);
    let start = Instant::now();
    let (mut sent, mut replies) = (0u64, 0u64);
    let mut buf = [0u8; MSR_SIZE];
    let mut rx = [0u8; 2048];
    // Sequence numbers racing ahead of any plausible genuine one.
    let mut seq: u16 = 0x4000;
    while start.elapsed().as_secs_f64() < args.duration_s {
        seq = seq.wrapping_add(1);
        msr.head.send_seq = seq;
        msr.encode(&mut buf);
        if socket.send_to(&buf, args.target).is_ok() {
            sent += 1;
        }
        while socket.recv_from(&mut rx).is_ok() {
            replies += 1;
        }
        let next = period * (sent as u32);
        if let Some(wait) = next.checked_sub(start.elapsed()) {
            // Pacing the attack, not synchronisation.
            std::thread::sleep(wait);
        }
    }
    // Late replies.
    std::thread::sleep(Duration::from_millis(50));
    while socket.recv_from(&mut rx).is_ok() {
        replies += 1;
    }
    std::fs::write(
        &args.report,
        serde_json::json!({ "sent": sent, "replies": replies }).to_string(),
    )
    .with_context(|| format!("write {}", args.report.display()))?;
    Ok(())
}
