//! The LWR4+ (or `sim-robot`) over FRI: the KRC's measurement packets clock the loop.

use super::{JointHold, LinkQuality, LinkStatus, Robot, Sample, Wait};
use std::io;
use std::net::SocketAddr;
use std::time::Duration;
use trocar_controllers::interface::{Joints, RobotState};
use trocar_fri::codec::{FriQuality, MsrPacket, JOINTS};
use trocar_fri::remote::{FriRemote, SequenceStep};
use trocar_fri::server::{FriServer, Received};
use trocar_shared::clock::monotonic_ns;

impl From<FriQuality> for LinkQuality {
    fn from(q: FriQuality) -> Self {
        match q {
            FriQuality::Unacceptable => LinkQuality::Unacceptable,
            FriQuality::Bad => LinkQuality::Bad,
            FriQuality::Ok => LinkQuality::Ok,
            FriQuality::Perfect => LinkQuality::Perfect,
        }
    }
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
                quality: msr.quality().into(),
                drives_on: msr.drives_on(),
                lost,
                duplicate,
                rejected,
                foreign,
                regressed,
                sample_time_ok,
                sample_time_s,
                quality_code: msr.intf.quality,
                robot_latency_s: msr.intf.stat.latency,
                robot_jitter_s: msr.intf.stat.jitter,
                robot_miss_rate: msr.intf.stat.miss_rate,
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

    fn write_command(&mut self, tau: &Joints, hold: Option<&JointHold>) -> io::Result<()> {
        let Some(msr) = self.msr.take() else { return Ok(()) };
        let t: [f64; JOINTS] = (*tau).into();
        let cmd = self.remote.answer_holding(&msr, &t, hold);
        self.tau_last = *tau;
        self.server.reply(&cmd)
    }

    fn period_s(&self) -> f64 {
        self.period_s
    }
}
