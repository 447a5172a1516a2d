//! One trait for "wait for the robot's state / write the torque" — the swap point between the
//! real LWR4+ (FRI over UDP, clocked by the KRC's packets) and the in-process simulator (clocked
//! by absolute-deadline sleeps). The loop, the controllers and the supervisor never know which
//! one they drive (Drake's "same diagram, one block swapped").

use serde::{Deserialize, Serialize};
use std::io;
use std::net::SocketAddr;
use std::time::Duration;
use trocar_controllers::interface::{Joints, RobotState, TrocarMotion};
use trocar_fri::codec::{FriQuality, MsrPacket, JOINTS};
use trocar_fri::remote::{FriRemote, SequenceStep};
use trocar_fri::server::{FriServer, Received};
use trocar_shared::clock::monotonic_ns;
use trocar_shared::timing::DeadlineClock;
use trocar_sim::World;

/// The link as the robot reports it with one sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinkStatus {
    /// Our torque is applied (FRI: command mode, drives on, quality above UNACCEPTABLE).
    pub commanding: bool,
    pub quality: FriQuality,
    pub drives_on: bool,
    /// Measurements missing right before this one (sequence gap).
    pub lost: u64,
    /// This measurement repeats the previous sequence number.
    pub duplicate: bool,
    /// Non-FRI datagrams refused since the previous sample.
    pub rejected: u64,
    /// Datagrams from an address other than the KRC's since the previous sample (dropped).
    pub foreign: u64,
    /// Measurements whose sequence went backwards since the previous sample (dropped).
    pub regressed: u64,
    /// The KRC's `desiredMsrSampleTime` is the configured control period (else the daemon
    /// must not command: its q̇ and every rate would be wrong).
    pub sample_time_ok: bool,
    /// `desiredMsrSampleTime` as the packet says (s).
    pub sample_time_s: f32,
    /// `intf.quality` as on the wire (a value FRI does not define reads as UNACCEPTABLE).
    pub quality_wire: u16,
    /// The KRC's own link statistics (s, s, ratio).
    pub krc_latency_s: f32,
    pub krc_jitter_s: f32,
    pub krc_miss_rate: f32,
}

impl Default for LinkStatus {
    fn default() -> Self {
        Self {
            commanding: true,
            quality: FriQuality::Perfect,
            drives_on: true,
            lost: 0,
            duplicate: false,
            rejected: 0,
            foreign: 0,
            regressed: 0,
            sample_time_ok: true,
            sample_time_s: 0.001,
            quality_wire: FriQuality::Perfect.to_wire(),
            krc_latency_s: 0.0,
            krc_jitter_s: 0.0,
            krc_miss_rate: 0.0,
        }
    }
}

/// One cycle's input from the robot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub state: RobotState,
    pub link: LinkStatus,
    /// The simulator's vision stand-in (sim backend only).
    pub sim_trocar: Option<TrocarMotion>,
    /// How late this sample arrived against its expected time (wake-up jitter), ns.
    pub wakeup_late_ns: u64,
    /// When the torque for this sample must be written (ns, CLOCK_MONOTONIC).
    pub deadline_ns: u64,
}

/// What [`Robot::wait_state`] produced.
// Inline on purpose: boxing the large variant would put a heap allocation on the hot path.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Wait {
    Sample(Sample),
    /// Nothing usable within the receive timeout; `silence_ns` since the last sample. What
    /// arrived instead and was dropped is counted.
    Silence {
        silence_ns: u64,
        /// Non-FRI datagrams.
        rejected: u64,
        /// Datagrams from another address than the KRC's.
        foreign: u64,
        /// Measurements whose sequence went backwards.
        regressed: u64,
    },
}

pub trait Robot {
    /// Block until the next state (the loop's clock) or a timeout.
    fn wait_state(&mut self) -> io::Result<Wait>;
    /// Answer the last sample with `tau` (FRI `addJntTrq`, Nm; finite and limited by the caller).
    fn write_torque(&mut self, tau: &Joints) -> io::Result<()>;
    /// Control period (s).
    fn period_s(&self) -> f64;
}

fn joints_from_f32(v: &[f32; JOINTS]) -> Joints {
    Joints::from_fn(|i, _| f64::from(v[i]))
}

/// The LWR4+ (or `sim-robot`) over FRI.
pub struct FriRobot {
    server: FriServer,
    remote: FriRemote,
    msr: Option<MsrPacket>,
    q_prev: Option<Joints>,
    qd_prev: Joints,
    tau_last: Joints,
    last_rx_ns: u64,
    last_lost: u64,
    last_rejected: u64,
    last_foreign: u64,
    last_regressed: u64,
    start_ns: u64,
    /// The configured control period (s): the KRC must run at it.
    period_s: f64,
}

impl FriRobot {
    /// Bind the FRI port. `krc`: the KRC's address (`None`: latched at its first measurement);
    /// `period_s`: the control period the KRC must send at (`desiredMsrSampleTime`).
    pub fn bind(addr: SocketAddr, recv_timeout: Duration, krc: Option<SocketAddr>, period_s: f64) -> io::Result<Self> {
        let now = monotonic_ns();
        Ok(Self {
            server: FriServer::bind(addr, recv_timeout, krc)?,
            remote: FriRemote::new(),
            msr: None,
            q_prev: None,
            qd_prev: Joints::zeros(),
            tau_last: Joints::zeros(),
            last_rx_ns: now,
            last_lost: 0,
            last_rejected: 0,
            last_foreign: 0,
            last_regressed: 0,
            start_ns: now,
            period_s,
        })
    }

    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.server.local_addr()
    }

    pub fn remote(&self) -> &FriRemote {
        &self.remote
    }

    pub fn server(&self) -> &FriServer {
        &self.server
    }

    /// Dropped datagrams since the last call: (rejected, foreign, regressed).
    fn dropped_since(&mut self) -> (u64, u64, u64) {
        let c = self.server.counters;
        let regressed = self.remote.stats.regressed;
        let out = (
            c.rejected - self.last_rejected,
            c.foreign - self.last_foreign,
            regressed - self.last_regressed,
        );
        (self.last_rejected, self.last_foreign, self.last_regressed) = (c.rejected, c.foreign, regressed);
        out
    }

    fn sample(&mut self, msr: &MsrPacket, now: u64, duplicate: bool) -> Sample {
        let lost = self.remote.stats.lost - self.last_lost;
        self.last_lost = self.remote.stats.lost;
        let (rejected, foreign, regressed) = self.dropped_since();
        // The packet's own period is checked, never used: a forged or misconfigured value must
        // not scale q̇ (tiny: huge velocities; huge: blind velocity supervision).
        let sample_time_s = msr.intf.desired_msr_sample_time;
        let sample_time_ok =
            ((f64::from(sample_time_s) - self.period_s).abs() <= 1e-3 * self.period_s) && sample_time_s.is_finite();
        let d = &msr.data;
        let q = joints_from_f32(&d.msr_jnt_pos);
        // FRI carries no velocity: differentiate over the real gap (a lost packet doubles it).
        let qd = match (self.q_prev, duplicate) {
            (_, true) => self.qd_prev,
            (Some(p), false) => (q - p) / (self.period_s * (lost + 1) as f64),
            (None, false) => Joints::zeros(),
        };
        self.q_prev = Some(q);
        self.qd_prev = qd;
        let period_ns = (self.period_s * 1e9) as u64;
        let gap = now.saturating_sub(self.last_rx_ns);
        self.last_rx_ns = now;
        Sample {
            state: RobotState {
                time: (now - self.start_ns) as f64 * 1e-9,
                q,
                qd,
                tau_measured: joints_from_f32(&d.msr_jnt_trq),
                tau_ext_estimate: joints_from_f32(&d.est_ext_jnt_trq),
                gravity_krc: joints_from_f32(&d.gravity),
                tau_cmd_last: self.tau_last,
            },
            link: LinkStatus {
                commanding: FriRemote::authority(msr) == trocar_fri::remote::CommandAuthority::Torque,
                quality: msr.quality(),
                drives_on: msr.drives_on(),
                lost,
                duplicate,
                rejected,
                foreign,
                regressed,
                sample_time_ok,
                sample_time_s,
                quality_wire: msr.intf.quality,
                krc_latency_s: msr.intf.stat.latency,
                krc_jitter_s: msr.intf.stat.jitter,
                krc_miss_rate: msr.intf.stat.miss_rate,
            },
            sim_trocar: None,
            wakeup_late_ns: gap.saturating_sub(period_ns),
            // The KRC expects the answer within its cycle.
            deadline_ns: now + period_ns,
        }
    }
}

impl Robot for FriRobot {
    fn wait_state(&mut self) -> io::Result<Wait> {
        let received = self.server.recv()?;
        let step = match &received {
            Received::Msr(msr) => Some(self.remote.observe(msr)),
            _ => None,
        };
        match (received, step) {
            (Received::Msr(msr), Some(step)) if step != SequenceStep::Regressed => {
                let now = monotonic_ns();
                let s = self.sample(&msr, now, step == SequenceStep::Duplicate);
                self.msr = Some(msr);
                Ok(Wait::Sample(s))
            }
            // Nothing usable: a timeout, a non-FRI or foreign datagram, an old measurement.
            _ => {
                self.msr = None;
                let (rejected, foreign, regressed) = self.dropped_since();
                Ok(Wait::Silence {
                    silence_ns: monotonic_ns().saturating_sub(self.last_rx_ns),
                    rejected,
                    foreign,
                    regressed,
                })
            }
        }
    }

    fn write_torque(&mut self, tau: &Joints) -> io::Result<()> {
        let Some(msr) = self.msr.take() else { return Ok(()) };
        let t: [f64; JOINTS] = (*tau).into();
        let cmd = self.remote.answer(&msr, &t);
        self.tau_last = *tau;
        self.server.reply(&cmd)
    }

    fn period_s(&self) -> f64 {
        self.period_s
    }
}

/// The in-process simulator, one control cycle per tick.
pub struct SimRobot {
    pub world: World,
    clock: Option<DeadlineClock>,
    period_ns: u64,
}

impl SimRobot {
    /// `paced`: sleep to absolute deadlines (real time); otherwise run as fast as possible
    /// (tests, benchmarks of compute time).
    pub fn new(world: World, paced: bool) -> Self {
        let period_ns = (world.control_dt() * 1e9).round() as u64;
        Self {
            clock: paced.then(|| DeadlineClock::new(period_ns)),
            world,
            period_ns,
        }
    }
}

impl Robot for SimRobot {
    fn wait_state(&mut self) -> io::Result<Wait> {
        let late = self.clock.as_mut().map_or(0, |c| c.wait());
        let now = monotonic_ns();
        let deadline = self.clock.as_ref().map_or(now + self.period_ns, |c| c.deadline_ns());
        let (state, inputs) = self.world.observe();
        Ok(Wait::Sample(Sample {
            state,
            link: LinkStatus::default(),
            sim_trocar: Some(inputs.trocar),
            wakeup_late_ns: late,
            deadline_ns: deadline,
        }))
    }

    fn write_torque(&mut self, tau: &Joints) -> io::Result<()> {
        self.world.advance(tau);
        Ok(())
    }

    fn period_s(&self) -> f64 {
        self.world.control_dt()
    }
}
