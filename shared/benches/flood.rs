//! What a bad-tag flood costs the control tick, and what one HMAC verification costs.
//!
//! 1. HMAC-SHA256 verification of one frame per message type (`FrameCodec::verify_tag`), and
//!    the header checks before it, ns per frame (median of 15 runs of 2000).
//! 2. Four keyed subscribers (trocar_estimate, task_path, master_state, command — the daemon's
//!    four UDP inputs) polled once per 1 ms "tick" while a `trocar-udp-attacker` process floods
//!    their ports with valid-header, bad-tag frames at `--pps` (default 100 000 datagrams/s
//!    in total). Per tick: the time of the four `receive()` calls together and the HMACs
//!    verified. Three budgets: the default per-port cap, one budget shared by the four ports
//!    (`receive_within`), and no budget (every datagram read is verified, as before issue 19).
//!
//! `cargo bench -p trocar-shared --bench flood -- --seconds 3 --pps 100000`

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use trocar_shared::frame::{FrameCodec, HEADER_LEN, MAX_FRAME_LEN};
use trocar_shared::messages::{encode, encoded_len};
use trocar_shared::sample::Example;
use trocar_shared::udp::{UdpSubscriber, VerifyBudget, MAX_DRAIN, VERIFY_BURST, VERIFY_PER_MS};
use trocar_shared::{
    with_message_type, AgeLimit, Command as Cmd, MasterState, Message, MessageKind, TaskPath, TrocarEstimate,
};

const ATTACKER: &str = env!("CARGO_BIN_EXE_trocar-udp-attacker");
const KEY: [u8; 32] = [0x17; 32];

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn hmac_cost<T: Example>() -> (usize, f64, f64) {
    let codec = FrameCodec::for_message(&KEY, T::KIND).unwrap();
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode(&T::example(1).stamped(1, 1), &mut buf[HEADER_LEN..]).unwrap();
    let len = codec.seal(T::KIND, 1, 1, n, &mut buf);
    let frame = &buf[..len];
    let header = codec.check_header(frame, T::KIND, encoded_len::<T>()).unwrap();
    const N: u32 = 2000;
    let mut verify = Vec::new();
    let mut check = Vec::new();
    for _ in 0..15 {
        let t = Instant::now();
        for _ in 0..N {
            std::hint::black_box(codec.verify_tag(std::hint::black_box(frame), &header)).unwrap();
        }
        verify.push(t.elapsed().as_nanos() as f64 / N as f64);
        let t = Instant::now();
        for _ in 0..N {
            std::hint::black_box(codec.check_header(std::hint::black_box(frame), T::KIND, encoded_len::<T>())).unwrap();
        }
        check.push(t.elapsed().as_nanos() as f64 / N as f64);
    }
    (len, median(verify), median(check))
}

#[derive(Clone, Copy)]
enum Budget {
    /// The default token bucket of `receive()`.
    Default,
    /// One `VerifyBudget` of n per tick over the four ports.
    Shared(u32),
    /// Every datagram read is verified.
    None,
}

impl Budget {
    fn describe(self) -> String {
        match self {
            Budget::Default => format!("default: {VERIFY_PER_MS}/ms per port, burst {VERIFY_BURST}"),
            Budget::Shared(n) => format!("{n} per tick shared by 4 ports"),
            Budget::None => format!("none (all ≤ {MAX_DRAIN} reads verified)"),
        }
    }
}

struct Ports {
    trocar: UdpSubscriber<TrocarEstimate>,
    path: UdpSubscriber<TaskPath>,
    master: UdpSubscriber<MasterState>,
    command: UdpSubscriber<Cmd>,
}

fn bind<T: Message>(budget: Budget) -> UdpSubscriber<T> {
    let codec = FrameCodec::for_message(&KEY, T::KIND).unwrap();
    let mut s = UdpSubscriber::bind("127.0.0.1:0".parse().unwrap(), codec, AgeLimit::from_ms(100), 500_000).unwrap();
    match budget {
        Budget::None | Budget::Shared(_) => s.set_verify_rate(MAX_DRAIN as u32, MAX_DRAIN as u32),
        Budget::Default => {}
    }
    s
}

struct FloodRow {
    budget: String,
    ticks: usize,
    sent: String,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
    max_verify_per_tick: u64,
    bad_tag: u64,
    over_budget: u64,
}

fn flood(budget: Budget, seconds: f64, pps: u64) -> FloodRow {
    let mut p = Ports {
        trocar: bind(budget),
        path: bind(budget),
        master: bind(budget),
        command: bind(budget),
    };
    let targets = [
        format!("trocar_estimate={}", p.trocar.local_addr().port()),
        format!("task_path={}", p.path.local_addr().port()),
        format!("master_state={}", p.master.local_addr().port()),
        format!("command={}", p.command.local_addr().port()),
    ];
    let mut args = vec!["flood".to_string()];
    for t in &targets {
        args.extend(["--target".into(), t.clone()]);
    }
    args.extend([
        "--rate-pps".into(),
        pps.to_string(),
        "--seconds".into(),
        seconds.to_string(),
    ]);
    let mut child = Command::new(ATTACKER)
        .args(&args)
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn attacker");
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready", "attacker said {line:?}");

    let verified = |p: &Ports| {
        p.trocar.verifications() + p.path.verifications() + p.master.verifications() + p.command.verifications()
    };
    let mut times = Vec::new();
    let mut max_verify = 0;
    let start = Instant::now();
    let mut tick = 0u32;
    while start.elapsed().as_secs_f64() < seconds {
        tick += 1;
        let before = verified(&p);
        let t = Instant::now();
        match budget {
            Budget::Default | Budget::None => {
                let _ = p.trocar.receive().unwrap();
                let _ = p.path.receive().unwrap();
                let _ = p.master.receive().unwrap();
                let _ = p.command.receive().unwrap();
            }
            Budget::Shared(n) => {
                let mut b = VerifyBudget::new(n);
                let _ = p.trocar.receive_within(&mut b).unwrap();
                let _ = p.path.receive_within(&mut b).unwrap();
                let _ = p.master.receive_within(&mut b).unwrap();
                let _ = p.command.receive_within(&mut b).unwrap();
            }
        }
        times.push(t.elapsed().as_nanos() as f64 / 1e3);
        max_verify = max_verify.max(verified(&p) - before);
        // The tick's period (pacing, as the daemon's loop sleeps to its next deadline).
        if let Some(wait) = (start + Duration::from_millis(tick as u64)).checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    line.clear();
    out.read_line(&mut line).unwrap();
    let _ = child.wait();
    let count = |r| {
        p.trocar.drops().count(r) + p.path.drops().count(r) + p.master.drops().count(r) + p.command.drops().count(r)
    };
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    let pct = |q: f64| sorted[((sorted.len() - 1) as f64 * q).round() as usize];
    FloodRow {
        budget: budget.describe(),
        ticks: times.len(),
        sent: line.trim().trim_start_matches("sent ").to_string(),
        p50_us: pct(0.5),
        p99_us: pct(0.99),
        max_us: *sorted.last().unwrap(),
        max_verify_per_tick: max_verify,
        bad_tag: count(trocar_shared::drops::DropReason::BadTag),
        over_budget: count(trocar_shared::drops::DropReason::OverBudget),
    }
}

fn main() {
    let mut seconds = 3.0;
    let mut pps = 100_000;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--seconds" => seconds = args.next().and_then(|s| s.parse().ok()).expect("--seconds S"),
            "--pps" => pps = args.next().and_then(|s| s.parse().ok()).expect("--pps N"),
            _ => {}
        }
    }
    let mut out = std::io::stdout().lock();
    writeln!(out, "\nHMAC-SHA256 verification per frame (median of 15 × 2000), ns\n").unwrap();
    writeln!(out, "| message | frame bytes | header checks | verify_tag |").unwrap();
    writeln!(out, "|---|---|---|---|").unwrap();
    for kind in MessageKind::ALL {
        let (len, verify, check) = with_message_type!(*kind, T => hmac_cost::<T>());
        writeln!(out, "| {} | {len} | {check:.0} | {verify:.0} |", kind.name()).unwrap();
    }
    writeln!(
        out,
        "\nBad-tag flood, {pps} datagrams/s over 4 ports for {seconds} s; the four receive() calls of one 1 ms tick, µs\n"
    )
    .unwrap();
    writeln!(
        out,
        "| HMAC budget | ticks | attacker sent | p50 | p99 | max | max HMACs / tick | bad_tag | over_budget |"
    )
    .unwrap();
    writeln!(out, "|---|---|---|---|---|---|---|---|---|").unwrap();
    for budget in [Budget::Default, Budget::Shared(2 * VERIFY_PER_MS), Budget::None] {
        let r = flood(budget, seconds, pps);
        writeln!(
            out,
            "| {} | {} | {} | {:.1} | {:.1} | {:.1} | {} | {} | {} |",
            r.budget, r.ticks, r.sent, r.p50_us, r.p99_us, r.max_us, r.max_verify_per_tick, r.bad_tag, r.over_budget
        )
        .unwrap();
    }
}
