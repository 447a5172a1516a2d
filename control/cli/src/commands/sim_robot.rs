//! `trocar-control sim-robot`: the KRC side of FRI over UDP serving the simulator plant, and
//! `trocar-control vision-stub`: a stand-in vision process publishing `TrocarEstimate`.

use anyhow::{anyhow, Context, Result};
use clap::Args;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use trocar_daemon::run::{install_signal_handlers, stop_requested};
use trocar_shared::{clock::monotonic_ns, EstimateStatus, Publisher, Transport, TrocarEstimate};
use trocar_sim::fri_emulator::{run_emulator, CycleTruth, EmulatorConfig, Faults};
use trocar_sim::Scenario;

#[derive(Args, Debug)]
pub struct SimRobotArgs {
    /// Scenario whose plant (robot, wall, breathing, nurse) is served.
    #[arg(long)]
    pub scenario: PathBuf,
    /// The daemon's FRI address (the KRC's FRIHOST:FRISOCK).
    #[arg(long, default_value = "127.0.0.1:49938")]
    pub remote: SocketAddr,
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Stay in monitor mode (the KRC holds the arm) this long before switching to command mode.
    #[arg(long, default_value_t = 0.0)]
    pub command_after_s: f64,
    /// Missing answers in a row before falling back to monitor mode.
    #[arg(long, default_value_t = 100)]
    pub fallback_misses: u32,
    /// Publish the true trocar (as TrocarEstimate) at this rate over iceoryx2 (0: off): a vision
    /// stand-in on the daemon's prefix, or the world a synthetic camera renders
    /// (`--iox-prefix trocar-world`, vision's `[source.world]`).
    #[arg(long, default_value_t = 0.0)]
    pub publish_trocar_hz: f64,
    /// iceoryx2 service prefix of the published true trocar.
    #[arg(long, default_value = "trocar")]
    pub iox_prefix: String,
    /// Write the ground truth (true trocar, tip, RCM error, wall and hand force) at 100 Hz to this
    /// CSV at exit; `mono_ns` is CLOCK_MONOTONIC, to align it with the daemon's log.
    #[arg(long)]
    pub truth_csv: Option<PathBuf>,
    /// Fault injection: MSR drop probability.
    #[arg(long, default_value_t = 0.0)]
    pub drop_rate: f64,
    /// Fault injection: MSR duplicate probability.
    #[arg(long, default_value_t = 0.0)]
    pub duplicate_rate: f64,
    /// Fault injection: stall (no MSR) starting this long after command mode began (s).
    #[arg(long)]
    pub stall_at_s: Option<f64>,
    #[arg(long, default_value_t = 20.0)]
    pub stall_ms: f64,
    /// Fault injection: quality BAD (or `--quality-drop-wire`) from this time after command
    /// mode began (s), for `--quality-drop-s`.
    #[arg(long)]
    pub quality_drop_at_s: Option<f64>,
    #[arg(long, default_value_t = 0.5)]
    pub quality_drop_s: f64,
    /// The `intf.quality` wire value of the drop: 0 UNACCEPTABLE (the KRC leaves command mode),
    /// 1 BAD, 2 OK, or an undefined value such as 7.
    #[arg(long)]
    pub quality_drop_wire: Option<u16>,
    /// Fault injection: the KRC falls back to monitor mode with the drives on at this time after
    /// command mode began (s), for `--monitor-s`, then re-enters command mode.
    #[arg(long)]
    pub monitor_at_s: Option<f64>,
    #[arg(long, default_value_t = 0.5)]
    pub monitor_s: f64,
    /// Fault injection: send this `desiredMsrSampleTime` (s) instead of the real period.
    #[arg(long)]
    pub sample_time_s: Option<f32>,
    /// Fault injection: NaN in `msrJntPos` (A1) for one cycle at this time after command mode
    /// began (s).
    #[arg(long)]
    pub nan_at_s: Option<f64>,
    /// Fault injection: one 100-byte datagram at this time after command mode began (s).
    #[arg(long)]
    pub garbage_at_s: Option<f64>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// SCHED_FIFO priority of the emulator loop (like the KRC's real-time side); warns if not
    /// permitted.
    #[arg(long)]
    pub fifo_priority: Option<i32>,
    /// Write the emulator's report (JSON) here at exit.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

fn iox_config(prefix: &str) -> trocar_shared::Config {
    let mut config = trocar_shared::Config::default();
    config.iceoryx2.service_prefix = prefix.to_string();
    config
}

fn estimate(position: [f64; 3], velocity: [f64; 3]) -> TrocarEstimate {
    TrocarEstimate {
        capture_ns: monotonic_ns(),
        frame_seq: 1,
        position_m: position,
        velocity_mps: velocity.map(|v| v.clamp(-5.0, 5.0)),
        position_std_m: [0.0005; 3],
        reprojection_error_px: 0.3,
        markers_used: 4,
        status: EstimateStatus::Tracking.code(),
        ..TrocarEstimate::default()
    }
}

/// Columns of `--truth-csv`.
pub const TRUTH_HEADER: &str =
    "mono_ns,sim_time_s,commanding,trocar_x,trocar_y,trocar_z,tip_x,tip_y,tip_z,rcm_error_m,wall_force_n,hand_force_n\n";

fn truth_row(out: &mut String, c: &CycleTruth) {
    use std::fmt::Write as _;
    let (p, t) = (c.trocar.position, c.truth);
    let _ = writeln!(
        out,
        "{},{:.4},{},{:.7},{:.7},{:.7},{:.7},{:.7},{:.7},{:.8},{:.5},{:.5}",
        monotonic_ns(),
        t.time,
        u8::from(c.commanding),
        p.x,
        p.y,
        p.z,
        t.tip.x,
        t.tip.y,
        t.tip.z,
        t.rcm_error,
        t.wall_force.norm(),
        t.hand_force.norm()
    );
}

pub fn run(args: SimRobotArgs) -> Result<()> {
    let scenario = Scenario::from_file(&args.scenario)?;
    let every = if args.publish_trocar_hz > 0.0 {
        (scenario.spec.rates.control_hz / args.publish_trocar_hz)
            .round()
            .max(1.0) as u32
    } else {
        0
    };
    let transport = if every > 0 {
        Some(Transport::new(&iox_config(&args.iox_prefix))?)
    } else {
        None
    };
    let mut publisher: Option<Publisher<TrocarEstimate>> = match &transport {
        Some(t) => Some(t.publisher().context("trocar_estimate publisher")?),
        None => None,
    };
    let config = EmulatorConfig {
        remote: args.remote,
        duration_s: args.duration_s,
        fallback_misses: args.fallback_misses,
        command_after_s: args.command_after_s,
        faults: Faults {
            drop_rate: args.drop_rate,
            duplicate_rate: args.duplicate_rate,
            stall_at_s: args.stall_at_s,
            stall_ms: args.stall_ms,
            quality_drop_at_s: args.quality_drop_at_s,
            quality_drop_s: args.quality_drop_s,
            quality_drop_wire: args.quality_drop_wire,
            monitor_at_s: args.monitor_at_s,
            monitor_s: args.monitor_s,
            sample_time_s: args.sample_time_s,
            nan_at_s: args.nan_at_s,
            garbage_at_s: args.garbage_at_s,
            seed: args.seed,
        },
    };
    let rt = trocar_daemon::rt::apply(&trocar_daemon::config::RtConfig {
        fifo_priority: args.fifo_priority,
        ..Default::default()
    });
    for w in &rt.warnings {
        eprintln!("sim-robot: warning: {w}");
    }
    install_signal_handlers();
    let truth_every = (scenario.spec.rates.control_hz / 100.0).round().max(1.0) as u64;
    let mut truth_rows = String::new();
    if args.truth_csv.is_some() {
        truth_rows.push_str(TRUTH_HEADER);
    }
    let report = run_emulator(
        &scenario,
        &config,
        |addr| {
            let mut out = std::io::stdout();
            let _ = writeln!(out, "ready krc_addr={addr}");
            let _ = out.flush();
        },
        |c: &CycleTruth| {
            if every > 0 && c.cycle.is_multiple_of(u64::from(every)) {
                if let Some(p) = publisher.as_mut() {
                    let _ = p.publish(&estimate(c.trocar.position.into(), c.trocar.velocity.into()));
                }
            }
            if args.truth_csv.is_some() && c.cycle.is_multiple_of(truth_every) {
                truth_row(&mut truth_rows, c);
            }
        },
        stop_requested,
    )?;
    if let Some(path) = &args.truth_csv {
        std::fs::write(path, &truth_rows).with_context(|| format!("write {}", path.display()))?;
    }
    let json = serde_json::to_string_pretty(&report)?;
    if let Some(path) = args.report {
        std::fs::write(&path, &json).with_context(|| format!("write {}", path.display()))?;
    }
    eprintln!("sim-robot: {json}");
    Ok(())
}

#[derive(Args, Debug)]
pub struct VisionStubArgs {
    /// Publish this scenario's initial trocar position.
    #[arg(long)]
    pub scenario: PathBuf,
    #[arg(long, default_value_t = 100.0)]
    pub hz: f64,
    #[arg(long, default_value = "trocar")]
    pub iox_prefix: String,
    /// Publish on the transport of this config (a `trocar_shared` transport TOML, e.g. UDP
    /// with its keys) instead of iceoryx2 under `--iox-prefix`.
    #[arg(long)]
    pub transport_config: Option<PathBuf>,
    /// Report this trocar velocity (m/s, "x,y,z"); the position stays put.
    #[arg(long, value_parser = parse_vector, default_value = "0,0,0")]
    pub velocity_mps: [f64; 3],
    /// Each estimate was captured this long before it is published (ms): vision's latency.
    #[arg(long, default_value_t = 0.0)]
    pub capture_age_ms: f64,
    /// Stamp capture and publication on a clock this far from ours (ms, signed): a vision PC
    /// whose CLOCK_MONOTONIC is not the daemon's.
    /// The estimates then say `Synchronised` with the exact offset (as a perfect clock
    /// exchange would), unless `--unsynchronised`.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub clock_offset_ms: f64,
    /// Say the capture stamps cannot be read on the daemon's clock (another host without a
    /// usable clock offset): the daemon must not predict them.
    #[arg(long)]
    pub unsynchronised: bool,
    /// From this many seconds after start, move the published trocar by `--jump-m`.
    #[arg(long)]
    pub jump_at_s: Option<f64>,
    /// The jump (m, "x,y,z").
    #[arg(long, value_parser = parse_vector, default_value = "0.015,0,0")]
    pub jump_m: [f64; 3],
    /// Also publish a task path (an L of 2 + 2 cm from the scenario's initial tip, path id 1)
    /// at 30 Hz, as vision's AR path.
    #[arg(long)]
    pub path: bool,
    /// From this many seconds after start, move the published path by `--path-jump-m`.
    #[arg(long)]
    pub path_jump_at_s: Option<f64>,
    /// The path's jump (m, "x,y,z").
    #[arg(long, value_parser = parse_vector, default_value = "0.1,0,0")]
    pub path_jump_m: [f64; 3],
}

fn parse_vector(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| format!("{x:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!("{s:?}: expected three finite numbers x,y,z")),
    }
}

/// Publish a trocar estimate until killed (a vision process stand-in for tests): the
/// scenario's trocar, optionally with a reported velocity, a capture latency, another host's
/// clock, or a jump part-way.
pub fn run_vision_stub(args: VisionStubArgs) -> Result<()> {
    let scenario = Scenario::from_file(&args.scenario)?;
    let position: [f64; 3] = scenario.trocar_position().into();
    let config = match &args.transport_config {
        Some(path) => trocar_shared::Config::load(path).map_err(|e| anyhow!("--transport-config {e}"))?,
        None => iox_config(&args.iox_prefix),
    };
    let transport = Transport::new(&config)?;
    let mut publisher = transport.publisher::<TrocarEstimate>()?;
    let mut paths = match args.path {
        true => Some(transport.publisher::<trocar_shared::TaskPath>()?),
        false => None,
    };
    let tip = scenario.initial_tip();
    let path_every = (args.hz / 30.0).round().max(1.0) as u64;
    let mut k = 0u64;
    let period_ns = (1e9 / args.hz) as u64;
    let mut clock = trocar_shared::timing::DeadlineClock::new(period_ns);
    let offset_ns = (args.clock_offset_ms * 1e6) as i64;
    let age_ns = (args.capture_age_ms * 1e6) as u64;
    let start = monotonic_ns();
    install_signal_handlers();
    let mut ready = false;
    while !stop_requested() {
        let now = monotonic_ns();
        let theirs = now.saturating_add_signed(offset_ns);
        let jumped = args.jump_at_s.is_some_and(|t| (now - start) as f64 * 1e-9 >= t);
        let p = match jumped {
            true => std::array::from_fn(|k| position[k] + args.jump_m[k]),
            false => position,
        };
        let mut e = estimate(p, args.velocity_mps);
        e.capture_ns = theirs.saturating_sub(age_ns).max(1);
        if args.unsynchronised {
            e.clock = trocar_shared::CaptureClock::Unsynchronised.code();
        } else if offset_ns != 0 {
            e.clock = trocar_shared::CaptureClock::Synchronised.code();
            e.clock_offset_ns = -offset_ns;
        }
        publisher.publish_at(&e, theirs)?;
        if let (Some(paths), true) = (paths.as_mut(), k.is_multiple_of(path_every)) {
            let since_s = (now - start) as f64 * 1e-9;
            let d = match args.path_jump_at_s.is_some_and(|t| since_s >= t) {
                true => args.path_jump_m,
                false => [0.0; 3],
            };
            let p = |x: f64, y: f64| [tip.x + d[0] + x, tip.y + d[1] + y, tip.z + d[2]];
            let points = [p(0.0, 0.0), p(0.02, 0.0), p(0.02, 0.02)];
            let msg = trocar_shared::TaskPath::new(1, trocar_shared::PathKind::Custom, e.capture_ns, &points);
            paths.publish_at(&msg, theirs)?;
        }
        k += 1;
        if !ready {
            ready = true;
            println!("ready vision-stub");
            std::io::stdout().flush()?;
        }
        clock.wait();
    }
    Ok(())
}
