//! `sim-robot`: the KRC side of FRI over UDP, serving the simulator's plant (`crate::World`)
//! like a real KRC serves the arm (reference §1.6–1.9, fri-loops.md §3.4):
//!
//! - one MSR every cycle (absolute deadlines), `sendSeqCount` +1, `reflSeqCount` = the last CMD's;
//! - quality ramp BAD (10 cycles) → OK (5) → PERFECT, then MON → CMD; drives on (`power` 0x7F),
//!   `control` = JNT_IMP;
//! - the joint-impedance law the KRC applies: `τ = k (jntPos − q) − D q̇ + addJntTrq` on top of
//!   its own gravity compensation (inside `World`), honouring `cmdFlags` (JNTSTIFF, JNTDAMP,
//!   JNTTRQ) with the KRL defaults otherwise; damping is normalised (`D = 2 d √(k M_ii)`), so the
//!   torque recipe (stiffness 0) applies exactly `addJntTrq`, as in the in-process simulator;
//! - in MON the KRC holds the arm (joint PD on the configuration it entered MON with);
//! - a missing answer repeats the last command (the KRC's extrapolation); after
//!   `fallback_misses` in a row it falls back to MON;
//! - fault injection for tests: dropped and duplicated MSRs, a stall, a quality drop, a
//!   wrong-size datagram;
//! - it checks every command: a non-finite or over-limit `addJntTrq` is counted as a bad command
//!   and replaced by zero (the real KRC would fault).

use crate::krc::{joint_impedance, DEFAULT_JOINT_DAMPING, DEFAULT_JOINT_STIFFNESS};
use crate::{Scenario, World};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io::{self, ErrorKind};
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;
use trocar_controllers::arm::ArmModel;
use trocar_controllers::interface::{ControlInputs, Controller, JointPdGravity, Joints, SwivelBand, TrocarMotion};
use trocar_fri::codec::{
    control_mode, flags, CmdPacket, FriQuality, FriState, Header, MsrPacket, CMD_SIZE, MSR_ID, MSR_SIZE,
};
use trocar_model::Data;
use trocar_shared::clock::monotonic_ns;
use trocar_shared::timing::DeadlineClock;

/// Faults to inject (all off by default).
#[derive(Clone, Debug, Default)]
pub struct Faults {
    /// Probability that an MSR is not sent.
    pub drop_rate: f64,
    /// Probability that an MSR is sent twice.
    pub duplicate_rate: f64,
    /// No MSR for `stall_ms` starting at `stall_at_s` (time since CMD was entered).
    pub stall_at_s: Option<f64>,
    pub stall_ms: f64,
    /// `intf.quality` = `quality_drop_wire` (default 1 = BAD) for `quality_drop_s` from
    /// `quality_drop_at_s`. UNACCEPTABLE (0) or an undefined value makes the KRC leave command
    /// mode, as the real one does; it returns to command mode once the quality is back.
    pub quality_drop_at_s: Option<f64>,
    pub quality_drop_s: f64,
    pub quality_drop_wire: Option<u16>,
    /// The KRC leaves command mode for monitor mode with the drives on (a KRL `friStop`, an
    /// operator at the KRC) at `monitor_at_s` for `monitor_s`, then re-enters command mode.
    pub monitor_at_s: Option<f64>,
    pub monitor_s: f64,
    /// `desiredMsrSampleTime` sent instead of the real period (s).
    pub sample_time_s: Option<f32>,
    /// NaN in `msrJntPos` (A1) for one cycle at this time.
    pub nan_at_s: Option<f64>,
    /// Send one 100-byte datagram at this time.
    pub garbage_at_s: Option<f64>,
    pub seed: u64,
}

#[derive(Clone, Debug)]
pub struct EmulatorConfig {
    pub remote: SocketAddr,
    pub duration_s: Option<f64>,
    /// Consecutive missing answers before the fallback to MON.
    pub fallback_misses: u32,
    /// Stay in monitor mode (the KRC holding the arm with its joint impedance) until this
    /// simulated time, like an operator who calls `friStart` once vision is up (s).
    pub command_after_s: f64,
    pub faults: Faults,
}

/// One emulator cycle as the simulated world saw it (after the plant advanced): what the
/// `on_cycle` callback gets, e.g. to publish the true trocar or record ground truth.
#[derive(Clone, Copy, Debug)]
pub struct CycleTruth<'a> {
    pub cycle: u64,
    /// The KRC is in command mode and the daemon's torque was applied this cycle.
    pub commanding: bool,
    /// The true trocar (wall) position and velocity, base frame, after this cycle.
    pub trocar: TrocarMotion,
    /// Ground truth measured at the start of this cycle (tip, RCM error, forces).
    pub truth: &'a crate::Truth,
}

/// What the emulator saw, written as JSON at exit.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct EmulatorReport {
    pub cycles: u64,
    pub cmd_cycles: u64,
    pub answered: u64,
    pub missed: u64,
    pub stale_answers: u64,
    /// Commands with a non-finite or over-limit `addJntTrq`.
    pub bad_commands: u64,
    /// Commands with a non-finite `jntPos` (a NaN echoed back from the wire).
    pub non_finite_jnt_pos: u64,
    /// Cycles the KRC spent in command mode after leaving it once (the remote commanding again).
    pub cmd_cycles_after_fallback: u64,
    /// max |addJntTrq| of the last command the remote sent (Nm): what stays applied when it stops.
    pub last_command_abs_torque_nm: f64,
    pub peak_abs_torque_nm: f64,
    /// Largest |Δ addJntTrq| between consecutive commands.
    pub peak_step_nm: f64,
    pub dropped: u64,
    pub duplicated: u64,
    pub fallbacks_to_mon: u64,
    /// True RCM error while in CMD (m).
    pub rcm_error_rms_m: f64,
    pub rcm_error_max_m: f64,
}

fn f32s<const N: usize>(v: &Joints) -> [f32; N] {
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(v.iter()) {
        *o = *x as f32;
    }
    out
}

/// Run the KRC side until `duration_s` or `stop()` returns true. `on_ready` gets the local
/// address; `on_cycle` gets every cycle's ground truth.
pub fn run_emulator(
    scenario: &Scenario,
    config: &EmulatorConfig,
    on_ready: impl FnOnce(SocketAddr),
    mut on_cycle: impl FnMut(&CycleTruth),
    stop: impl Fn() -> bool,
) -> io::Result<EmulatorReport> {
    let mut world = World::new(scenario).map_err(|e| io::Error::new(ErrorKind::InvalidInput, e.to_string()))?;
    let socket = UdpSocket::bind(if config.remote.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" })?;
    on_ready(socket.local_addr()?);
    let dt = world.control_dt();
    let period_ns = (dt * 1e9).round() as u64;
    let mut clock = DeadlineClock::new(period_ns);
    let mut rng = ChaCha8Rng::seed_from_u64(config.faults.seed);
    let model = world.krc.model.clone();
    let mut data = Data::<7>::new();
    let effort = Joints::from_fn(|i, _| model.limits[i].effort);
    // The hold steps on the controllers' arm model, as the simulator's runner does.
    let mut hold_arm = ArmModel::new(scenario.nominal.clone())
        .map_err(|e| io::Error::new(ErrorKind::InvalidInput, format!("the hold's model: {e}")))?;
    let mut hold = JointPdGravity::new(
        Joints::from(JointPdGravity::DEFAULT_KP),
        Joints::from(JointPdGravity::DEFAULT_KD),
        false,
    );
    let mut report = EmulatorReport::default();
    let mut seq: u16 = 0;
    let mut refl: u16 = 0;
    let mut state = FriState::Monitor;
    let mut last_cmd: Option<CmdPacket> = None;
    let mut last_trq = Joints::zeros();
    let mut misses_in_row = 0u32;
    // Wall-clock start of the injected stall: the link must be silent for `stall_ms` of real
    // time, even if the emulator catches up on cycles after a scheduling hiccup.
    let mut stall_started_ns: Option<u64> = None;
    let mut answered_window = [true; 100];
    let mut cmd_since_s: Option<f64> = None;
    let mut rcm_sq = 0.0;
    let mut latency_s = 0.0f32;
    let mut rx = [0u8; 2048];
    let start = monotonic_ns();
    let mut garbage_sent = false;
    loop {
        if stop()
            || config
                .duration_s
                .is_some_and(|d| (monotonic_ns() - start) as f64 * 1e-9 >= d)
        {
            break;
        }
        clock.wait();
        let cycle_start = monotonic_ns();
        let k = report.cycles;
        report.cycles += 1;
        let (robot, _) = world.observe();
        let truth = world.truth;
        let t_cmd = cmd_since_s.map(|s| world.time() - s);
        // Quality ramp, then the requested drop.
        let mut quality = match k {
            0..=9 => FriQuality::Bad,
            10..=14 => FriQuality::Ok,
            _ => FriQuality::Perfect,
        };
        let f = &config.faults;
        let mut quality_wire = quality.to_wire();
        if let (Some(at), Some(t)) = (f.quality_drop_at_s, t_cmd) {
            if t >= at && t < at + f.quality_drop_s {
                quality_wire = f.quality_drop_wire.unwrap_or(FriQuality::Bad.to_wire());
                quality = FriQuality::from_wire(quality_wire);
            }
        }
        // The KRC's own rule: no command mode at UNACCEPTABLE (or a quality it does not know).
        if state == FriState::Command && quality == FriQuality::Unacceptable {
            state = FriState::Monitor;
            report.fallbacks_to_mon += 1;
            hold.reset();
            // In monitor mode the KRC applies none of the remote's torque: steps are measured
            // from zero when command mode returns.
            last_trq = Joints::zeros();
        }
        let forced_monitor = match (f.monitor_at_s, t_cmd) {
            (Some(at), Some(t)) => t >= at && t < at + f.monitor_s,
            _ => false,
        };
        if forced_monitor && state == FriState::Command {
            state = FriState::Monitor;
            report.fallbacks_to_mon += 1;
            hold.reset();
            // In monitor mode the KRC applies none of the remote's torque: steps are measured
            // from zero when command mode returns.
            last_trq = Joints::zeros();
        }
        if state == FriState::Monitor
            && !forced_monitor
            && quality == FriQuality::Perfect
            && k >= 20
            && misses_in_row == 0
            && world.time() >= config.command_after_s
        {
            state = FriState::Command;
            // The time since command mode was first entered (faults are scheduled on it).
            cmd_since_s.get_or_insert(world.time());
            hold.reset();
        }
        let stalled = match (f.stall_at_s, t_cmd) {
            (Some(at), Some(t)) if t >= at => {
                let started = *stall_started_ns.get_or_insert(cycle_start);
                (cycle_start - started) as f64 * 1e-6 < f.stall_ms
            }
            _ => false,
        };

        // The measurement.
        seq = seq.wrapping_add(1);
        model.forward_kinematics(&mut data, &robot.q);
        let mass = model.crba(&mut data, &robot.q);
        let tip = model.tip_placement(&data).to_rows();
        let mut msr = MsrPacket {
            head: Header {
                send_seq: seq,
                refl_seq: refl,
                packet_size: MSR_SIZE as u16,
                datagram_id: MSR_ID,
            },
            ..MsrPacket::default()
        };
        msr.intf.timestamp = world.time() as f32;
        msr.intf.state = state.to_wire();
        msr.intf.quality = quality_wire;
        msr.intf.desired_msr_sample_time = f.sample_time_s.unwrap_or(dt as f32);
        msr.intf.desired_cmd_sample_time = dt as f32;
        msr.intf.safety_limits = 1.0;
        let answered = answered_window.iter().filter(|a| **a).count() as f32;
        msr.intf.stat.answer_rate = answered / 100.0;
        msr.intf.stat.miss_rate = 1.0 - answered / 100.0;
        msr.intf.stat.miss_counter = report.missed as u32;
        msr.intf.stat.latency = latency_s;
        msr.robot.power = 0x7F;
        msr.robot.control = control_mode::JNT_IMP;
        let d = &mut msr.data;
        d.msr_jnt_pos = f32s(&robot.q);
        d.cmd_jnt_pos = d.msr_jnt_pos;
        if let (Some(at), Some(t)) = (f.nan_at_s, t_cmd) {
            if t >= at && t < at + dt {
                d.msr_jnt_pos[0] = f32::NAN;
            }
        }
        d.msr_jnt_trq = f32s(&robot.tau_measured);
        d.est_ext_jnt_trq = f32s(&robot.tau_ext_estimate);
        d.gravity = f32s(&robot.gravity_krc);
        // 3×4 row-major [R | p], the top three rows of the homogeneous transform.
        for (out, x) in d.msr_cart_pos.iter_mut().zip(tip.iter().take(3).flatten()) {
            *out = *x as f32;
        }
        for (i, m) in d.mass_matrix.iter_mut().enumerate() {
            *m = mass[(i / 7, i % 7)] as f32;
        }
        let mut buf = [0u8; MSR_SIZE];
        msr.encode(&mut buf);
        if f.garbage_at_s.is_some_and(|at| t_cmd.is_some_and(|t| t >= at)) && !garbage_sent {
            garbage_sent = true;
            socket.send_to(&[0xAB; 100], config.remote)?;
        }
        let drop = stalled || (f.drop_rate > 0.0 && rng.random::<f64>() < f.drop_rate);
        if drop {
            report.dropped += 1;
        } else {
            socket.send_to(&buf, config.remote)?;
            if f.duplicate_rate > 0.0 && rng.random::<f64>() < f.duplicate_rate {
                socket.send_to(&buf, config.remote)?;
                report.duplicated += 1;
            }
        }

        // The answer, until shortly before the next deadline.
        let mut got: Option<CmdPacket> = None;
        if !drop {
            loop {
                let remaining = (cycle_start + period_ns * 9 / 10).saturating_sub(monotonic_ns());
                if remaining < 10_000 {
                    break;
                }
                socket.set_read_timeout(Some(Duration::from_nanos(remaining)))?;
                match socket.recv_from(&mut rx) {
                    Ok((n, _)) => match CmdPacket::decode(&rx[..n]) {
                        Ok(cmd) if cmd.head.refl_seq == seq => {
                            latency_s = (monotonic_ns() - cycle_start) as f32 * 1e-9;
                            got = Some(cmd);
                            break;
                        }
                        _ => report.stale_answers += 1,
                    },
                    Err(e)
                        if matches!(
                            e.kind(),
                            ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                        ) =>
                    {
                        break
                    }
                    Err(e) => return Err(e),
                }
            }
        }
        answered_window[(k % 100) as usize] = got.is_some();
        match got {
            Some(cmd) => {
                report.answered += 1;
                refl = cmd.head.send_seq;
                misses_in_row = 0;
                last_cmd = Some(cmd);
            }
            None => {
                report.missed += 1;
                misses_in_row += 1;
                if state == FriState::Command && misses_in_row > config.fallback_misses {
                    state = FriState::Monitor;
                    report.fallbacks_to_mon += 1;
                    hold.reset();
                    last_trq = Joints::zeros();
                }
            }
        }

        // The KRC's joint-impedance law.
        let inputs = ControlInputs {
            tip_desired: truth.tip,
            tip_desired_velocity: Default::default(),
            trocar: TrocarMotion {
                position: truth.trocar,
                velocity: Default::default(),
            },
            swivel_band: SwivelBand { min: -1.0, max: 1.0 },
            dt,
        };
        let tau = match (state, last_cmd) {
            (FriState::Command, Some(cmd)) => {
                report.cmd_cycles += 1;
                if report.fallbacks_to_mon > 0 {
                    report.cmd_cycles_after_fallback += 1;
                }
                let c = &cmd.cmd;
                if c.jnt_pos.iter().any(|x| !x.is_finite()) {
                    report.non_finite_jnt_pos += 1;
                }
                let mut add = Joints::from_fn(|i, _| f64::from(c.add_jnt_trq[i]));
                if c.cmd_flags & flags::JNTTRQ == 0 {
                    add = Joints::zeros();
                }
                let bad = add
                    .iter()
                    .zip(effort.iter())
                    .any(|(t, e)| !t.is_finite() || t.abs() > *e);
                if bad {
                    report.bad_commands += 1;
                    add = Joints::zeros();
                }
                report.peak_abs_torque_nm = report.peak_abs_torque_nm.max(add.amax());
                report.peak_step_nm = report.peak_step_nm.max((add - last_trq).amax());
                last_trq = add;
                let commanded = |flag: u32, value: &[f32; 7], default: &Joints| {
                    if c.cmd_flags & flag != 0 {
                        Joints::from_fn(|i, _| f64::from(value[i]))
                    } else {
                        *default
                    }
                };
                let k = commanded(
                    flags::JNTSTIFF,
                    &c.jnt_stiffness,
                    &Joints::repeat(DEFAULT_JOINT_STIFFNESS),
                );
                let dn = commanded(flags::JNTDAMP, &c.jnt_damping, &Joints::repeat(DEFAULT_JOINT_DAMPING));
                let q_cmd = commanded(flags::JNTPOS, &c.jnt_pos, &robot.q);
                let tau = add + joint_impedance(&k, &dn, &q_cmd, &robot.q, &robot.qd, &mass.diagonal());
                rcm_sq += truth.rcm_error * truth.rcm_error;
                report.rcm_error_max_m = report.rcm_error_max_m.max(truth.rcm_error);
                tau
            }
            _ => hold.step(&robot, &hold_arm.compute(&robot.q, &robot.qd), &inputs),
        };
        world.advance(&tau);
        on_cycle(&CycleTruth {
            cycle: k,
            commanding: state == FriState::Command && last_cmd.is_some(),
            trocar: TrocarMotion {
                position: world.wall.position,
                velocity: world.wall.velocity,
            },
            truth: &truth,
        });
        let _ = CMD_SIZE;
    }
    report.rcm_error_rms_m = (rcm_sq / report.cmd_cycles.max(1) as f64).sqrt();
    report.last_command_abs_torque_nm = last_trq.amax();
    Ok(report)
}
