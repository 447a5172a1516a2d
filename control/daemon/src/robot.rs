//! One trait for "wait for the robot's state / write the torque" — the swap point between the
//! real LWR4+ (FRI over UDP, clocked by the KRC's packets) and the in-process simulator (clocked
//! by absolute-deadline sleeps). The loop, the controllers and the supervisor never know which
//! one they drive (Drake's "same diagram, one block swapped").

use std::io;
use std::net::SocketAddr;
use std::time::Duration;
use trocar_controllers::interface::{Joints, RobotState, TrocarEstimate};
use trocar_fri::codec::{FriQuality, MsrPacket, JOINTS};
use trocar_fri::remote::FriRemote;
use trocar_fri::server::{FriServer, Received};
use trocar_shared::clock::monotonic_ns;
use trocar_shared::timing::DeadlineClock;
use trocar_sim::World;

/// The link as the robot reports it with one sample.
#[derive(Clone, Copy, Debug, PartialEq)]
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
            krc_latency_s: 0.0,
            krc_jitter_s: 0.0,
            krc_miss_rate: 0.0,
        }
    }
}

/// One cycle's input from the robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub state: RobotState,
    pub link: LinkStatus,
    /// The KRC's joint-space mass matrix from the packet (FRI only; row-major 7×7).
    pub krc_mass_matrix: Option<[f32; 49]>,
    /// The simulator's vision stand-in (sim backend only).
    pub sim_trocar: Option<TrocarEstimate>,
    /// How late this sample arrived against its expected time (wake-up jitter), ns.
    pub wakeup_late_ns: u64,
    /// When the torque for this sample must be written (ns, CLOCK_MONOTONIC).
    pub deadline_ns: u64,
}

/// What [`Robot::wait_state`] produced.
// Inline on purpose: boxing the large variant would put a heap allocation on the hot path.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Wait {
    Sample(Sample),
    /// Nothing within the receive timeout; `silence_ns` since the last sample.
    Silence {
        silence_ns: u64,
        rejected: u64,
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
    start_ns: u64,
    period_s: f64,
}

impl FriRobot {
    pub fn bind(addr: SocketAddr, recv_timeout: Duration) -> io::Result<Self> {
        let now = monotonic_ns();
        Ok(Self {
            server: FriServer::bind(addr, recv_timeout)?,
            remote: FriRemote::new(),
            msr: None,
            q_prev: None,
            qd_prev: Joints::zeros(),
            tau_last: Joints::zeros(),
            last_rx_ns: now,
            last_lost: 0,
            last_rejected: 0,
            start_ns: now,
            period_s: 0.001,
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

    fn sample(&mut self, msr: &MsrPacket, now: u64) -> Sample {
        let prev_duplicates = self.remote.stats.duplicates;
        self.remote.observe(msr);
        let lost = self.remote.stats.lost - self.last_lost;
        self.last_lost = self.remote.stats.lost;
        let duplicate = self.remote.stats.duplicates > prev_duplicates;
        let rejected = self.server.counters.rejected - self.last_rejected;
        self.last_rejected = self.server.counters.rejected;
        let dt = f64::from(msr.intf.desired_msr_sample_time);
        self.period_s = if dt.is_finite() && dt > 0.0 { dt } else { 0.001 };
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
                krc_latency_s: msr.intf.stat.latency,
                krc_jitter_s: msr.intf.stat.jitter,
                krc_miss_rate: msr.intf.stat.miss_rate,
            },
            krc_mass_matrix: Some(d.mass_matrix),
            sim_trocar: None,
            wakeup_late_ns: gap.saturating_sub(period_ns),
            // The KRC expects the answer within its cycle.
            deadline_ns: now + period_ns,
        }
    }
}

impl Robot for FriRobot {
    fn wait_state(&mut self) -> io::Result<Wait> {
        match self.server.recv()? {
            Received::Msr(msr) => {
                let now = monotonic_ns();
                let s = self.sample(&msr, now);
                self.msr = Some(msr);
                Ok(Wait::Sample(s))
            }
            Received::Timeout | Received::Rejected(_) => {
                self.msr = None;
                let rejected = self.server.counters.rejected - self.last_rejected;
                self.last_rejected = self.server.counters.rejected;
                Ok(Wait::Silence {
                    silence_ns: monotonic_ns().saturating_sub(self.last_rx_ns),
                    rejected,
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
            krc_mass_matrix: None,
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
