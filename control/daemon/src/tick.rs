//! The loop body, one call per robot cycle, in five stages with typed values between them:
//!
//! 1. **observe** — the robot's sample, this tick's transport arrivals and the clock become an
//!    `Observation`: kinematics computed once (tip, flange, tool axis, swivel angle), the
//!    trocar to use and its status, the master, the desired tip X_d;
//! 2. **supervise** — the observation becomes [`Findings`], one slot per reason, and the
//!    table-driven [`Supervisor`] turns them into events with their reactions;
//! 3. **mode machine** — reactions latch the stop, operator commands and the automatic start
//!    change the mode, a trocar registration records and finishes;
//! 4. **command** — the controller (teleop), the hold PD (safe stop) or nothing, then the torque
//!    shaper; what the shaper had to do is supervised too;
//! 5. **emit** — black box, log records, telemetry and replies.
//!
//! The tick reads no clock and touches no socket: `now` and every message come in the
//! [`TickInput`], telemetry and replies leave in the [`TickOutput`]. So a recorded run replays bit
//! for bit (`crate::replay`). Allocation-free, lock-free and non-blocking after [`Tick::new`]
//! (proved by `tests/daemon_no_alloc.rs`).

use super::blackbox::{BlackBox, CycleRecord};
use super::config::{DaemonConfig, OperatorSource, StartMode, TrocarSource};
use super::entry_hold::EntryHold;
use super::inputs::{Operator, ScriptedPath};
use super::log::{LogProducer, LogRecord, RegistrationRecord, StatsRecord};
use super::path_follower::PathFollower;
use super::robot::{JointHold, LinkQuality, LinkStatus, Sample, Wait};
use super::slew::SlewLimiter;
use super::state_machine::{decide, Recorder};
use super::stats::LoopStats;
use super::stop_hold::StopHold;
use super::supervisor::{Events, Finding, Findings, Reaction, Reason, Supervisor};
use super::tick_io::{Stamped, TickInput, TickOutput};
use super::torque::{TorqueLimits, TorqueShaper};
use super::trocar::{NewSample, Rejection, TrocarCandidate, TrocarStatus, TrocarTracker, TrocarUpdate};
use anyhow::{Context, Result};
use nalgebra::Vector3;
use trocar_controllers::arm::{ArmModel, ArmState};
use trocar_controllers::interface::{
    ControlInputs, Controller, JointPdGravity, Joints, RobotState, SwivelBand, TrocarMotion,
};
use trocar_controllers::ControllerName;
use trocar_model::registration::RegistrationConfig;
use trocar_shared::{
    staleness::Latest, Command, CommandKind, ControlTelemetry, ControllerKind, MasterState, MessageKind, Mode, Reply,
    ReplyResult, SafetyState,
};
use trocar_sim::wall::rcm_error;
use trocar_sim::Scenario;

/// How a safe stop holds the arm.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopStyle {
    /// Joint PD on the configuration at the stop.
    HoldPose,
    /// Zero additional torque: the KRC's gravity compensation holds the arm.
    Gravity,
}

/// Counters for metrics.json.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TickCounters {
    pub packets_lost: u64,
    pub packets_duplicate: u64,
    pub datagrams_rejected: u64,
    /// Datagrams on the FRI port from an address other than the KRC's (dropped).
    pub foreign_datagrams: u64,
    /// Measurements whose sequence went backwards (dropped).
    pub sequence_regressed: u64,
    /// Vision estimates refused on their own quality report (σ, markers, reprojection).
    pub trocar_rejected_quality: u64,
    /// Vision estimates refused as faster than a trocar moves (speed or step).
    pub trocar_rejected_motion: u64,
    pub silent_cycles: u64,
    pub events: u64,
    pub gravity_mismatch_max_nm: f64,
}

/// The limits the supervisor checks (from `[safety]`, the URDF and `[robot]`).
#[derive(Clone, Copy, Debug)]
struct Limits {
    lower: Joints,
    upper: Joints,
    velocity: Joints,
    /// Distance kept from the joint limits (rad).
    margin: f64,
    tracking_m: f64,
    rcm_m: f64,
    /// Tracking and RCM errors are checked once a teleop hand-over has settled (s).
    settle_s: f64,
    comm_timeout_ms: f64,
    master_max_age_ns: u64,
}

/// The arm's geometry at this tick, computed once from the measured q with the daemon's model.
#[derive(Clone, Copy, Debug)]
struct Kinematics {
    tip: Vector3<f64>,
    flange: Vector3<f64>,
    /// Unit tool axis, flange → tip.
    axis: Vector3<f64>,
    swivel: f64,
}

/// Stage 1's result: what this tick knows.
#[derive(Clone, Copy, Debug)]
struct Observation {
    now_ns: u64,
    state: RobotState,
    link: LinkStatus,
    /// How late the sample arrived against its expected time (ns).
    wakeup_late_ns: u64,
    /// The robot state is finite (else kinematics ran on the last finite q).
    finite: bool,
    kin: Kinematics,
    trocar: Vector3<f64>,
    trocar_velocity: Vector3<f64>,
    trocar_status: TrocarStatus,
    /// A vision estimate the gate refused this tick.
    trocar_rejected: Option<Rejection>,
    /// The trocar is vision's, unpredicted: its stamps are on a clock we cannot read.
    trocar_unsynchronised: bool,
    /// A fresh master sample (master operator only).
    master: Option<MasterState>,
    master_age_ns: Option<u64>,
    /// X_d and Ẋ_d (the tip itself outside teleop).
    tip_d: Vector3<f64>,
    tip_d_velocity: Vector3<f64>,
    /// The operator asked X_d to move faster than `operator.max_tip_speed_mps` (m/s asked).
    tip_d_limited_from_mps: Option<f64>,
    /// Distance to the followed vision path (NaN: not following one).
    path_deviation: f64,
    /// An operator command not seen before, still within its age limit.
    command: Option<Command>,
}

impl Observation {
    fn tip_error(&self) -> f64 {
        (self.tip_d - self.kin.tip).norm()
    }

    fn rcm_error(&self) -> f64 {
        rcm_error(&self.trocar, &self.kin.tip, &self.kin.axis)
    }

    fn master_stale(&self, operator: &Operator) -> bool {
        matches!(operator, Operator::Master { .. }) && self.master.is_none()
    }

    fn frozen_age_s(&self) -> Option<f64> {
        match self.trocar_status {
            TrocarStatus::Frozen { age_s } => Some(age_s),
            _ => None,
        }
    }
}

pub struct Tick {
    dt: f64,
    /// The controllers' arm model (the daemon's own URDF model).
    arm_model: ArmModel,
    /// This tick's kinematics and dynamics (one pass in stage 1), shared by the supervisor,
    /// the mode machine, the controller and the telemetry.
    arm: ArmState,
    controller: Box<dyn Controller + Send>,
    controller_name: ControllerName,
    hold: JointPdGravity,
    /// The load carried over at teleop entry, fading out.
    entry_hold: EntryHold,
    /// The stop's hand-over to the KRC's joint impedance, and this tick's hold.
    stop_hold: StopHold,
    joint_hold: Option<JointHold>,
    shaper: TorqueShaper,
    pub blackbox: BlackBox,
    supervisor: Supervisor,
    events: Events,
    limits: Limits,
    trocar: TrocarTracker,
    /// X_d's speed limit (every operator).
    slew: SlewLimiter,
    trocar_source: TrocarSource,
    fixed_trocar: Vector3<f64>,
    /// The fixed / registered trocar seeds the tracker at the first tick (its clock).
    trocar_seeded: bool,
    operator: Operator,
    recorder: Recorder,
    // Latest value of each transport message, stamped at arrival (ages count from there).
    latest_trocar: Latest<trocar_shared::TrocarEstimate>,
    latest_master: Latest<MasterState>,
    latest_command: Latest<Command>,
    pub log: LogProducer,
    pub stats: LoopStats,
    pub counters: TickCounters,
    // State.
    pub mode: Mode,
    stop_style: StopStyle,
    mode_since_s: f64,
    start_mode: StartMode,
    started: bool,
    first_tick: bool,
    commanding_prev: bool,
    last_command_id: u64,
    swivel_band: Option<SwivelBand>,
    fixed_band: Option<SwivelBand>,
    safety: SafetyState,
    log_every: u32,
    telemetry_every: u32,
    cycle: u64,
    stats_every_s: f64,
    next_stats_s: f64,
    pub last_record: CycleRecord,
    time_s: f64,
    /// A new vision sample used this tick: (capture, publish stamp, tick start), ns.
    pending_latency: Option<(u64, u64, u64)>,
    /// The trocar was fresh last tick (gates the automatic teleop start).
    trocar_fresh: bool,
    /// Ramping down for shutdown (the hand-over to zero has started).
    shutting_down: bool,
    /// This tick's `TickInput::log_failing`.
    log_failing: bool,
}

impl Tick {
    /// Build everything the loop needs (allocates; call before the loop, in the loop thread).
    pub fn new(config: &DaemonConfig, scenario: &Scenario, log: LogProducer, dt: f64) -> Result<Self> {
        let model = scenario.nominal.clone();
        let controller_name = config.controller.name;
        let controller = controller_name
            .build(config.controller.gains.as_ref(), model.clone())
            .with_context(|| format!("controller.{controller_name}"))?;
        // The robot as the scenario describes it (`[robot]` frame names, resolved in the model).
        let mut arm_model = ArmModel::new(model.clone()).context("robot frames")?;
        let arm = arm_model.compute(&Joints::zeros(), &Joints::zeros());
        let s = &config.safety;
        let effort = Joints::from_fn(|i, _| model.limits[i].effort * s.torque_fraction);
        let rf = &scenario.spec.reference;
        let operator = match config.operator.source {
            OperatorSource::Scripted => Operator::Scripted {
                path: ScriptedPath {
                    path: scenario.path,
                    scale: rf.scale,
                    rotation: trocar_model::spatial::rotation_from_rpy(rf.rotation_rpy),
                    anchor_offset: Vector3::from(rf.anchor_offset_m),
                    k0: rf.k0,
                    hold_after_s: rf.hold_after_s.unwrap_or(f64::INFINITY),
                },
                teleop: None,
                started_s: 0.0,
            },
            OperatorSource::Master => Operator::Master {
                scale: config.operator.scale,
                reference: None,
                desired: Vector3::zeros(),
            },
            OperatorSource::VisionPath => Operator::VisionPath(PathFollower::new(
                config.operator.path_id,
                config.operator.path_period_s,
                config.operator.k0,
            )),
        };
        let g = &config.registration;
        let recorder = Recorder::new(
            RegistrationConfig {
                min_lines: g.min_lines,
                min_spread_rad: g.min_spread_deg.to_radians(),
                max_residual_m: g.max_residual_mm * 1e-3,
                ..RegistrationConfig::default()
            },
            g.sample_hz,
            g.duration_s,
        );
        let fixed_band = match (scenario.spec.swivel.band_min_rad, scenario.spec.swivel.band_max_rad) {
            (Some(min), Some(max)) => Some(SwivelBand { min, max }),
            _ => None,
        };
        let fixed_trocar = config
            .trocar
            .fixed_m
            .map(Vector3::from)
            .unwrap_or_else(|| scenario.trocar_position());
        let age = |kind| config.transport.age_limit(kind);
        Ok(Self {
            dt,
            limits: Limits {
                lower: Joints::from_fn(|i, _| model.limits[i].lower),
                upper: Joints::from_fn(|i, _| model.limits[i].upper),
                velocity: Joints::from_fn(|i, _| model.limits[i].velocity * s.velocity_fraction),
                margin: s.joint_limit_margin_rad,
                tracking_m: s.tracking_error_m,
                rcm_m: s.rcm_error_m,
                settle_s: s.blend_s,
                comm_timeout_ms: config.robot.comm_timeout_ms,
                master_max_age_ns: (config.operator.master_max_age_ms * 1e6) as u64,
            },
            hold: JointPdGravity::new(
                Joints::from(JointPdGravity::DEFAULT_KP),
                Joints::from(JointPdGravity::DEFAULT_KD),
                false,
            ),
            entry_hold: EntryHold::new(config.controller.entry_hold_s, config.controller.entry_hold_max_nm, dt),
            stop_hold: StopHold::new(s.stop_hold_stiffness_nm_rad, s.stop_hold_max_nm),
            joint_hold: None,
            arm_model,
            arm,
            controller,
            controller_name,
            shaper: TorqueShaper::new(TorqueLimits {
                effort,
                step: s.torque_rate_nm_per_ms * dt * 1e3,
                blend_ticks: (s.blend_s / dt).round().max(1.0) as u32,
            }),
            blackbox: BlackBox::new(s.blackbox_cycles),
            supervisor: Supervisor::default(),
            events: Events::default(),
            trocar: TrocarTracker::new(
                config.trocar.max_age_ms,
                config.trocar.stop_age_ms,
                config.trocar.predict,
                config.trocar.gate,
            ),
            slew: SlewLimiter::new(config.operator.max_tip_speed_mps),
            trocar_source: config.trocar.source,
            fixed_trocar,
            trocar_seeded: false,
            operator,
            recorder,
            latest_trocar: Latest::new(age(MessageKind::TrocarEstimate)),
            latest_master: Latest::new(age(MessageKind::MasterState)),
            latest_command: Latest::new(age(MessageKind::Command)),
            log,
            stats: LoopStats::default(),
            counters: TickCounters::default(),
            mode: Mode::Monitor,
            stop_style: StopStyle::HoldPose,
            mode_since_s: 0.0,
            start_mode: config.start.mode,
            started: false,
            first_tick: true,
            commanding_prev: false,
            last_command_id: 0,
            swivel_band: None,
            fixed_band,
            safety: SafetyState::Ok,
            log_every: config.run.log_every,
            telemetry_every: config.run.telemetry_every,
            cycle: 0,
            stats_every_s: config.run.stats_every_s,
            next_stats_s: config.run.stats_every_s,
            last_record: CycleRecord::default(),
            time_s: 0.0,
            pending_latency: None,
            trocar_fresh: false,
            shutting_down: false,
            log_failing: false,
        })
    }

    /// One cycle. After a measurement the output carries the torque to send (finite, limited,
    /// blended); after a silence it carries none.
    pub fn step(&mut self, input: &TickInput) -> TickOutput {
        self.events.clear();
        self.store_arrivals(input);
        self.log_failing = input.log_failing;
        let mut out = TickOutput::default();
        match input.robot {
            Wait::Silence {
                silence_ns,
                rejected,
                foreign,
                regressed,
            } => self.silent_cycle(silence_ns, rejected, foreign, regressed),
            Wait::Sample(sample) => {
                let obs = self.observe(&sample, input.now_ns);
                let findings = self.supervise(&obs);
                self.decide_and_react(&findings);
                self.run_mode_machine(&obs, &mut out);
                let (tau_cmd, tau) = self.command(&obs, input.shutdown);
                self.emit(&obs, &tau_cmd, &tau, &mut out);
                out.torque = Some(tau);
                out.joint_hold = self.joint_hold;
            }
        }
        self.supervise_log();
        self.flush_events();
        out
    }

    // ---- stage 1: observe -------------------------------------------------------------------

    fn store_arrivals(&mut self, input: &TickInput) {
        let a = &input.arrivals;
        if let Some(Stamped { value, arrival_ns }) = a.trocar {
            self.latest_trocar.store(value, arrival_ns);
        }
        if let Some(Stamped { value, arrival_ns }) = a.master {
            self.latest_master.store(value, arrival_ns);
        }
        if let Some(Stamped { value, arrival_ns }) = a.command {
            self.latest_command.store(value, arrival_ns);
        }
        if let (Operator::VisionPath(follower), Some(path)) = (&mut self.operator, a.path) {
            follower.set_path(&path.value);
        }
    }

    fn observe(&mut self, sample: &Sample, now_ns: u64) -> Observation {
        self.time_s = sample.state.time;
        let state = sample.state;
        let link = sample.link;
        self.counters.packets_lost += link.lost;
        self.counters.datagrams_rejected += link.rejected;
        self.counters.foreign_datagrams += link.foreign;
        self.counters.sequence_regressed += link.regressed;
        if link.duplicate {
            self.counters.packets_duplicate += 1;
        }
        let finite = state
            .q
            .iter()
            .chain(state.qd.iter())
            .chain(state.tau_measured.iter())
            .chain(state.gravity_krc.iter())
            .all(|x| x.is_finite());

        // Kinematics, once per tick (a non-finite q is not propagated into FK).
        let q_fk = if finite {
            state.q
        } else {
            Joints::from(self.last_record.q)
        };
        let qd_fk = if finite { state.qd } else { Joints::zeros() };
        self.arm = self.arm_model.compute(&q_fk, &qd_fk);
        let (tip, flange) = (self.arm.tip, self.arm.flange);
        let kin = Kinematics {
            tip,
            flange,
            axis: (tip - flange).normalize(),
            swivel: self.arm.swivel.angle,
        };

        // Trocar.
        if !self.trocar_seeded {
            self.trocar_seeded = true;
            if matches!(self.trocar_source, TrocarSource::Fixed | TrocarSource::Registered) {
                self.trocar.seed(self.fixed_trocar, now_ns);
            }
        }
        let candidate = self.trocar_candidate(sample, now_ns);
        let TrocarUpdate {
            position: trocar,
            velocity: trocar_velocity,
            status: trocar_status,
            rejected: trocar_rejected,
            unsynchronised: trocar_unsynchronised,
        } = self.trocar.update(candidate, now_ns);
        match trocar_rejected {
            Some(Rejection::Quality { .. }) => self.counters.trocar_rejected_quality += 1,
            Some(Rejection::Speed { .. } | Rejection::Step { .. }) => self.counters.trocar_rejected_motion += 1,
            Some(Rejection::Lost) | None => {}
        }

        // Master.
        let (master, master_age_ns) = if matches!(self.operator, Operator::Master { .. }) {
            let age = self.latest_master.stamp_ns().map(|s| now_ns.saturating_sub(s));
            let fresh = age.is_some_and(|a| a <= self.limits.master_max_age_ns);
            (if fresh { self.latest_master.get().copied() } else { None }, age)
        } else {
            (None, None)
        };

        // Operator: X_d (teleop only; elsewhere the tip itself).
        let teleop = self.mode == Mode::Teleop;
        let master_stale = matches!(self.operator, Operator::Master { .. }) && master.is_none();
        let (tip_d, tip_d_velocity, tip_d_limited_from_mps) = if teleop {
            let (p, v) = self.operator.desired(
                self.time_s,
                now_ns,
                self.dt,
                master.as_ref(),
                &trocar_velocity,
                master_stale,
            );
            let slewed = self.slew.limit(p, v, self.dt);
            (slewed.position, slewed.velocity, slewed.limited_from_mps)
        } else {
            self.slew.restart(tip);
            (tip, Vector3::zeros(), None)
        };
        let path_deviation = match &self.operator {
            Operator::VisionPath(f) if teleop && f.on_path(self.time_s) => f.deviation(&tip),
            _ => f64::NAN,
        };

        // A command not handled before, within its age limit.
        let command = self
            .latest_command
            .fresh(now_ns)
            .copied()
            .filter(|c| c.request_id != self.last_command_id);

        Observation {
            now_ns,
            state,
            link,
            wakeup_late_ns: sample.wakeup_late_ns,
            finite,
            kin,
            trocar,
            trocar_velocity,
            trocar_status,
            trocar_rejected,
            trocar_unsynchronised,
            master,
            master_age_ns,
            tip_d,
            tip_d_velocity,
            tip_d_limited_from_mps,
            path_deviation,
            command,
        }
    }

    fn trocar_candidate(&self, sample: &Sample, now_ns: u64) -> Option<TrocarCandidate> {
        match self.trocar_source {
            TrocarSource::Transport => Some(TrocarCandidate::from_estimate(
                self.latest_trocar.get()?,
                self.latest_trocar.stamp_ns()?,
            )),
            TrocarSource::Sim => sample
                .sim_trocar
                .map(|t| TrocarCandidate::at(t.position, t.velocity, now_ns)),
            TrocarSource::Fixed | TrocarSource::Registered => {
                Some(TrocarCandidate::at(self.fixed_trocar, Vector3::zeros(), now_ns))
            }
        }
    }

    // ---- stage 2: supervise -----------------------------------------------------------------

    /// Every condition of this tick, one slot per reason. Pure: reads the observation and the
    /// mode, changes nothing.
    fn supervise(&self, obs: &Observation) -> Findings {
        let mut f = Findings::default();
        let link = &obs.link;
        let state = &obs.state;
        let l = &self.limits;

        // Link.
        f.count(Reason::PacketLost, link.lost);
        f.count(Reason::DatagramRejected, link.rejected);
        f.set_if(link.duplicate, Reason::PacketDuplicate, Finding::new(1.0, 0.0, -1));
        // Consecutive measurements missing from the KRC's sequence are silence the KRC itself
        // produced: a communication loss even when this process was not scheduled while it
        // lasted (then no silent cycle ever saw the quiet socket, only this gap afterwards).
        let period_ns = self.dt * 1e9;
        let gap_ms = link.lost as f64 * period_ns * 1e-6;
        f.set_if(
            self.commanding_prev && gap_ms > l.comm_timeout_ms,
            Reason::CommunicationTimeout,
            Finding::new(gap_ms, l.comm_timeout_ms, -1),
        );
        let late_ms = obs.wakeup_late_ns as f64 * 1e-6;
        f.set_if(
            late_ms > 0.5 * period_ns * 1e-6 && link.quality != LinkQuality::Perfect,
            Reason::PacketLate,
            Finding::new(late_ms, 0.0, -1),
        );
        if self.commanding_prev && !link.drives_on {
            let active = !matches!(self.mode, Mode::Monitor | Mode::SafeStop);
            f.set_if(
                active || self.mode == Mode::SafeStop,
                Reason::DrivesOff,
                Finding::flag(),
            );
        }
        // Quality: also when it fell so far that the KRC took command mode away this cycle.
        f.set_if(
            (link.commanding || self.commanding_prev) && link.quality < LinkQuality::Ok,
            Reason::FriQualityLow,
            Finding::new(f64::from(link.quality_code), f64::from(LinkQuality::Ok.level()), -1),
        );
        // Command authority: the KRC left command mode while the drives stay on (an operator
        // on the KRC, a KRL program, the KRC's own supervision). Latched: when command mode
        // returns, teleop resumes only on an operator command, blended.
        let active = !matches!(self.mode, Mode::Monitor | Mode::SafeStop);
        f.set_if(
            active && self.commanding_prev && !link.commanding && link.drives_on,
            Reason::CommandAuthorityLost,
            Finding::flag(),
        );
        f.set_if(
            !link.sample_time_ok,
            Reason::FriSampleTimeMismatch,
            Finding::new(f64::from(link.sample_time_s), self.dt, -1),
        );
        f.count(Reason::ForeignFriSource, link.foreign);
        f.count(Reason::FriSequenceRegressed, link.regressed);

        // State: finite, inside the limits.
        f.set_if(!obs.finite, Reason::NonFiniteState, Finding::new(f64::NAN, 0.0, -1));
        let near_limit = (0..7).find(|&i| state.q[i] < l.lower[i] + l.margin || state.q[i] > l.upper[i] - l.margin);
        let too_fast = (0..7).find(|&i| state.qd[i].abs() > l.velocity[i]);
        match near_limit {
            Some(i) => {
                let reason = if self.first_tick {
                    Reason::StartupJointLimit
                } else {
                    Reason::JointPositionLimit
                };
                let limit = if state.q[i] > 0.0 {
                    l.upper[i] - l.margin
                } else {
                    l.lower[i] + l.margin
                };
                f.set(reason, Finding::new(state.q[i], limit, i as i32));
            }
            // Re-armed only outside a stop, so a stopped arm hovering at the margin logs once.
            None if self.mode == Mode::SafeStop => {}
            None => f.clear(Reason::JointPositionLimit),
        }
        match too_fast {
            Some(i) => f.set(
                Reason::JointVelocityLimit,
                Finding::new(state.qd[i], l.velocity[i], i as i32),
            ),
            None if self.mode == Mode::SafeStop => {}
            None => f.clear(Reason::JointVelocityLimit),
        }

        // Trocar and master (teleop).
        let teleop = self.mode == Mode::Teleop;
        f.set_if(
            teleop && obs.trocar_status == TrocarStatus::NonFinite,
            Reason::NonFiniteInput,
            Finding::new(f64::NAN, 0.0, -1),
        );
        let frozen = obs.frozen_age_s();
        f.set_if(
            teleop && frozen.is_some(),
            Reason::TrocarStale,
            Finding::new(frozen.unwrap_or(0.0), 0.0, -1),
        );
        match obs.trocar_status {
            TrocarStatus::Timeout { age_s } => f.set_if(teleop, Reason::TrocarTimeout, Finding::new(age_s, 0.0, -1)),
            TrocarStatus::Frozen { .. } => f.clear(Reason::TrocarTimeout),
            TrocarStatus::Missing => f.set_if(teleop, Reason::TrocarTimeout, Finding::new(f64::INFINITY, 0.0, -1)),
            _ => {}
        }
        if teleop && matches!(self.operator, Operator::Master { .. }) {
            f.set_if(
                obs.master.is_none(),
                Reason::MasterStale,
                Finding::new(
                    obs.master_age_ns.map_or(f64::INFINITY, |a| a as f64 * 1e-6),
                    l.master_max_age_ns as f64 * 1e-6,
                    -1,
                ),
            );
        }

        // Vision's estimate refused by the gate (the last good one is used meanwhile).
        let (quality, motion) = match obs.trocar_rejected {
            Some(Rejection::Quality { value, limit }) => (Some(Finding::new(value, limit, -1)), None),
            Some(Rejection::Speed { value, limit } | Rejection::Step { value, limit }) => {
                (None, Some(Finding::new(value, limit, -1)))
            }
            Some(Rejection::Lost) | None => (None, None),
        };
        f.set_or_clear(Reason::TrocarQualityLow, quality);
        f.set_or_clear(Reason::TrocarJump, motion);
        // Vision on another host without a usable clock offset: its trocar is used as the
        // camera saw it, never predicted (value 1: the condition holds).
        f.set_if(
            teleop && obs.trocar_unsynchronised,
            Reason::ClockUnsynchronised,
            Finding::new(1.0, 0.0, -1),
        );
        // X_d held to its speed limit (a path or master jump).
        f.set_or_clear(
            Reason::DesiredSpeedLimited,
            obs.tip_d_limited_from_mps
                .map(|v| Finding::new(v, self.slew.max_speed_mps(), -1)),
        );

        // Tracking errors are limited once the hand-over has settled; the RCM error from the
        // first teleop cycle (the tool must pass through the trocar before teleop begins).
        // Neither while the daemon stops: the arm is being released on purpose.
        let guarded = teleop && !self.shutting_down;
        let settled = guarded && self.time_s - self.mode_since_s > l.settle_s;
        let tip_error = obs.tip_error();
        f.set_if(
            settled && tip_error > l.tracking_m,
            Reason::TrackingError,
            Finding::new(tip_error, l.tracking_m, -1),
        );
        let rcm = obs.rcm_error();
        f.set_if(
            guarded && rcm > l.rcm_m,
            Reason::RcmError,
            Finding::new(rcm, l.rcm_m, -1),
        );

        // An operator stop.
        f.set_if(
            obs.command.and_then(|c| c.command()) == Some(CommandKind::Stop),
            Reason::OperatorStop,
            Finding::flag(),
        );
        f
    }

    /// The supervisor's decision on `findings`; every stopping reaction latches the stop.
    fn decide_and_react(&mut self, findings: &Findings) {
        let first = self.events.len();
        self.supervisor.decide(findings, self.time_s, &mut self.events);
        for k in first..self.events.len() {
            let reaction = self.events.get(k).reaction;
            self.react(reaction);
        }
    }

    fn react(&mut self, reaction: Reaction) {
        if !reaction.stops() {
            return;
        }
        let style = if reaction == Reaction::SafeStop && self.stop_style_allows_hold() {
            StopStyle::HoldPose
        } else {
            StopStyle::Gravity
        };
        if self.mode != Mode::SafeStop || style != self.stop_style {
            self.stop_style = style;
            self.enter(Mode::SafeStop);
            self.blackbox.trigger();
        }
    }

    /// A stop never softens an earlier, stricter one (a gravity hold after a NaN stays).
    fn stop_style_allows_hold(&self) -> bool {
        !(self.mode == Mode::SafeStop && self.stop_style == StopStyle::Gravity)
    }

    // ---- stage 3: mode machine --------------------------------------------------------------

    fn run_mode_machine(&mut self, obs: &Observation, out: &mut TickOutput) {
        let link = &obs.link;
        if let Some(cmd) = obs.command {
            self.last_command_id = cmd.request_id;
            if let Some(kind) = cmd.command() {
                let decision = decide(self.mode, kind, link.commanding, !self.log_failing);
                if kind != CommandKind::Stop {
                    if let Some(mode) = decision.enter {
                        if mode == Mode::HandsOn {
                            // Leaving a stop: a persisting fault is raised again.
                            self.supervisor.rearm();
                            // A trocar refused as a jump (the patient moved) is taken anew.
                            self.trocar.reacquire_anywhere();
                        }
                        self.enter(mode);
                    }
                }
                out.reply(Reply::to(&cmd, decision.result, self.mode));
            }
        }
        // An automatic teleop start waits (in monitor) for a fresh trocar: teleop without one
        // would be an immediate TrocarTimeout stop. It also waits while the records fail.
        let start_ready = self.start_mode != StartMode::Teleop || (self.trocar_fresh && !self.log_failing);
        if !self.started && link.commanding && link.sample_time_ok && obs.finite && start_ready {
            self.started = true;
            // A start-up fault (joint limits) already stopped: no automatic start then.
            if self.mode == Mode::Monitor {
                match self.start_mode {
                    StartMode::Monitor => {}
                    StartMode::HandsOn => self.enter(Mode::HandsOn),
                    StartMode::Teleop => self.enter(Mode::Teleop),
                }
            }
        }
        self.trocar_fresh = obs.trocar_status == TrocarStatus::Fresh;
        self.first_tick = false;
        self.commanding_prev = link.commanding;
        if self.mode == Mode::RegisterTrocar {
            self.register_trocar(obs, out);
        }
    }

    fn register_trocar(&mut self, obs: &Observation, out: &mut TickOutput) {
        let Some((lines, result)) = self.recorder.step(self.time_s, &obs.kin.flange, &obs.kin.tip) else {
            return;
        };
        let record = match &result {
            Ok(r) => RegistrationRecord {
                time_s: self.time_s,
                accepted: true,
                lines,
                trocar_m: r.trocar.into(),
                residual_rms_mm: r.residual_rms_mm,
                inliers: r.inliers,
                spread_deg: r.spread_deg,
            },
            Err(_) => RegistrationRecord {
                time_s: self.time_s,
                accepted: false,
                lines,
                trocar_m: [0.0; 3],
                residual_rms_mm: f64::NAN,
                inliers: 0,
                spread_deg: f64::NAN,
            },
        };
        self.log.push(LogRecord::Registration(record));
        let reply = match result {
            Ok(r) => {
                self.fixed_trocar = r.trocar;
                if self.trocar_source == TrocarSource::Registered {
                    self.trocar.seed(r.trocar, obs.now_ns);
                }
                ReplyResult::Completed
            }
            Err(_) => {
                let mut f = Findings::default();
                f.set(Reason::RegistrationRefused, Finding::new(lines as f64, 0.0, -1));
                self.decide_and_react(&f);
                ReplyResult::Rejected
            }
        };
        self.enter(Mode::HandsOn);
        let mut cmd = Command::new(
            self.last_command_id.max(1),
            CommandKind::RegisterTrocar,
            ControllerKind::None,
        );
        cmd.header = Default::default();
        out.reply(Reply::to(&cmd, reply, self.mode));
    }

    fn enter(&mut self, mode: Mode) {
        if mode == self.mode {
            return;
        }
        self.log.push(LogRecord::ModeChange {
            time_s: self.time_s,
            from: self.mode.code(),
            to: mode.code(),
        });
        self.mode = mode;
        self.mode_since_s = self.time_s;
        self.shaper.hand_over();
        self.entry_hold.stop();
        match mode {
            Mode::Teleop => {
                self.controller.reset();
                if self.entry_hold.start(self.time_s) {
                    // Blend from what holds the arm now (the KRC's hold or stiction carried
                    // −τ̂_ext), not from our last command (zero outside teleop).
                    self.shaper.hand_over_from(self.entry_hold.torque(self.time_s));
                }
                self.operator.start(&self.arm.tip, self.time_s);
                let psi = self.arm.swivel.angle;
                self.swivel_band = Some(self.fixed_band.unwrap_or(SwivelBand::around(psi)));
            }
            Mode::SafeStop => self.hold.reset(),
            Mode::RegisterTrocar => self.recorder.start(self.time_s),
            _ => {}
        }
    }

    // ---- stage 4: command -------------------------------------------------------------------

    /// (τ_cmd before shaping, τ to send).
    fn command(&mut self, obs: &Observation, shutdown: bool) -> (Joints, Joints) {
        let inputs = ControlInputs {
            tip_desired: obs.tip_d,
            tip_desired_velocity: obs.tip_d_velocity,
            trocar: TrocarMotion {
                position: obs.trocar,
                velocity: obs.trocar_velocity,
            },
            swivel_band: self.swivel_band.unwrap_or(SwivelBand::around(obs.kin.swivel)),
            dt: self.dt,
        };
        if obs.finite {
            self.entry_hold.observe(&obs.state.tau_ext_estimate);
        }
        let tau_cmd = match self.mode {
            Mode::Teleop if obs.finite => {
                self.controller.step(&obs.state, &self.arm, &inputs) + self.entry_hold.torque(self.time_s)
            }
            Mode::SafeStop if obs.finite && self.stop_style == StopStyle::HoldPose => {
                self.hold.step(&obs.state, &self.arm, &inputs)
            }
            _ => Joints::zeros(),
        };
        let mut f = Findings::default();
        f.set_if(
            !tau_cmd.iter().all(|x| x.is_finite()),
            Reason::NonFiniteOutput,
            Finding::new(f64::NAN, 0.0, -1),
        );
        if shutdown && !self.shutting_down {
            // Stopping: blend from the torque the arm has now to zero (never a step), and where
            // the daemon was holding the arm, hand it to the KRC's joint impedance meanwhile.
            self.shutting_down = true;
            let handed_over = self.shaper.last();
            self.shaper.hand_over();
            let holding =
                self.mode == Mode::Teleop || (self.mode == Mode::SafeStop && self.stop_style == StopStyle::HoldPose);
            if holding && obs.finite && obs.link.commanding {
                self.stop_hold.start(&obs.state.q, &handed_over);
            }
        }
        let tau = if !obs.link.commanding {
            self.shaper.idle();
            Joints::zeros()
        } else if shutdown {
            self.shaper.shape(&Joints::zeros()).0
        } else if !obs.link.sample_time_ok {
            // A KRC at another rate than ours: refuse to command (ramp to zero, stay there).
            self.shaper.shape(&Joints::zeros()).0
        } else {
            let (tau, shaped) = self.shaper.shape(&tau_cmd);
            if let Some(i) = shaped.clamped_joint {
                f.set(Reason::TorqueLimit, Finding::new(tau_cmd[i], 0.0, -1));
            }
            if let Some(i) = shaped.rate_limited_joint {
                f.set(Reason::TorqueRate, Finding::new(tau_cmd[i], 0.0, -1));
            }
            tau
        };
        self.joint_hold = if shutdown && obs.link.commanding {
            self.stop_hold.at(self.shaper.share())
        } else {
            None
        };
        self.decide_and_react(&f);
        (tau_cmd, tau)
    }

    // ---- stage 5: emit ----------------------------------------------------------------------

    fn emit(&mut self, obs: &Observation, tau_cmd: &Joints, tau: &Joints, out: &mut TickOutput) {
        let teleop = self.mode == Mode::Teleop;
        // Capture-to-torque latency of a vision sample, measured when a torque that used it
        // leaves (`torque_written`).
        let measured = teleop && obs.link.commanding && self.trocar_source == TrocarSource::Transport;
        match self.trocar.new_sample.take() {
            Some(NewSample::OnOurClock {
                capture_ns,
                published_ns,
            }) if measured => self.pending_latency = Some((capture_ns, published_ns, obs.now_ns)),
            Some(NewSample::Unsynchronised) if measured => self.stats.vision.unsynchronised += 1,
            _ => {}
        }
        let frozen = obs.frozen_age_s().is_some();
        self.safety = match self.mode {
            Mode::SafeStop if self.stop_style == StopStyle::Gravity => SafetyState::GravityHold,
            Mode::SafeStop => SafetyState::Stopped,
            _ if self.shutting_down => SafetyState::ShuttingDown,
            _ if frozen && teleop => SafetyState::FreezeTrocar,
            _ if obs.master_stale(&self.operator) && teleop => SafetyState::Hold,
            _ => SafetyState::Ok,
        };
        let tip_error = obs.tip_error();
        let rcm = obs.rcm_error();

        // Black box every cycle, log every `log_every`.
        let state = &obs.state;
        let record = CycleRecord {
            time_s: self.time_s,
            mode: self.mode.code(),
            safety: self.safety.code(),
            q: state.q.into(),
            qd: state.qd.into(),
            tau_cmd: (*tau_cmd).into(),
            tau_sent: (*tau).into(),
            tau_measured: state.tau_measured.into(),
            tau_ext_nm: state.tau_ext_estimate.into(),
            tip_m: obs.kin.tip.into(),
            tip_desired_m: obs.tip_d.into(),
            trocar_m: obs.trocar.into(),
            tip_error_m: tip_error,
            rcm_error_m: rcm,
            swivel_rad: obs.kin.swivel,
            mono_ns: obs.now_ns,
            path_deviation_m: obs.path_deviation,
            trocar_std_m: match self.trocar_source {
                TrocarSource::Transport => self.latest_trocar.get().map_or([0.0; 3], |e| e.position_std_m),
                _ => [0.0; 3],
            },
            swivel_band_rad: {
                let band = self.swivel_band.unwrap_or(SwivelBand::around(obs.kin.swivel));
                [band.min, band.max]
            },
        };
        self.blackbox.push(&record);
        self.last_record = record;
        if self.cycle.is_multiple_of(u64::from(self.log_every)) {
            self.log.push(LogRecord::Cycle(record));
            if obs.finite {
                // ĝ(q) of this tick's pass (q is the measured one: `finite`).
                let g = self.arm.gravity;
                let mismatch = (g - state.gravity_krc).amax();
                self.counters.gravity_mismatch_max_nm = self.counters.gravity_mismatch_max_nm.max(mismatch);
            }
        }
        self.drain_blackbox();

        if self.cycle.is_multiple_of(u64::from(self.telemetry_every)) {
            let clamp3 = |v: Vector3<f64>| -> [f64; 3] {
                v.map(|x| if x.is_finite() { x.clamp(-3.0, 3.0) } else { 0.0 }).into()
            };
            out.telemetry = Some(ControlTelemetry {
                tip_actual_m: clamp3(obs.kin.tip),
                tip_desired_m: clamp3(obs.tip_d),
                trocar_used_m: clamp3(obs.trocar),
                // No trocar yet: there is no RCM error to show (not the distance to the origin).
                rcm_error_m: if rcm.is_finite() && obs.trocar_status != TrocarStatus::Missing {
                    rcm.clamp(0.0, 3.0)
                } else {
                    0.0
                },
                swivel_angle_rad: if obs.kin.swivel.is_finite() {
                    obs.kin.swivel
                } else {
                    0.0
                },
                controller: if teleop {
                    self.controller_name.wire_code()
                } else {
                    ControllerKind::None
                }
                .code(),
                safety: self.safety.code(),
                mode: self.mode.code(),
                timing: self.stats.timing(),
                ..ControlTelemetry::default()
            });
        }
        if self.time_s >= self.next_stats_s {
            self.next_stats_s += self.stats_every_s;
            let s = self.stats_record(&obs.link);
            self.log.push(LogRecord::Stats(s));
        }
        self.cycle += 1;
    }

    /// A cycle without a measurement (FRI receive timeout): supervise the silence.
    fn silent_cycle(&mut self, silence_ns: u64, rejected: u64, foreign: u64, regressed: u64) {
        self.counters.silent_cycles += 1;
        self.counters.datagrams_rejected += rejected;
        self.counters.foreign_datagrams += foreign;
        self.counters.sequence_regressed += regressed;
        let silence_ms = silence_ns as f64 * 1e-6;
        let l = self.limits;
        let mut f = Findings::default();
        f.count(Reason::DatagramRejected, rejected);
        f.count(Reason::ForeignFriSource, foreign);
        f.count(Reason::FriSequenceRegressed, regressed);
        f.set_if(
            self.commanding_prev && silence_ms > l.comm_timeout_ms,
            Reason::CommunicationTimeout,
            Finding::new(silence_ms, l.comm_timeout_ms, -1),
        );
        // Nothing else is evaluated: a silence says nothing about the joints or the trocar,
        // whose edges stay as they are.
        self.decide_and_react(&f);
        // A dump after a dead link must reach disk without waiting for the link.
        self.drain_blackbox();
    }

    /// Hand a frozen black box to the writer a few records per tick, so the bounded log ring
    /// is not flooded in one.
    fn drain_blackbox(&mut self) {
        if self.log.free() > 64 {
            self.blackbox.drain_into(&mut self.log, 16);
        }
    }

    /// The run's records failing (the writer's or the replay recorder's files): a warning on
    /// the edge. The arm keeps its mode — stopping a surgery because its log failed is the
    /// greater hazard — but teleop is not entered while it holds (`run_mode_machine`).
    fn supervise_log(&mut self) {
        let mut f = Findings::default();
        f.set_if(self.log_failing, Reason::LogWriteFailed, Finding::flag());
        self.decide_and_react(&f);
    }

    fn flush_events(&mut self) {
        for k in 0..self.events.len() {
            let event = self.events.get(k);
            self.counters.events += 1;
            self.log.push(LogRecord::Event {
                event,
                mode: self.mode.code(),
            });
        }
        self.events.clear();
    }

    /// The torque of the last tick left at `written_ns`: closes a pending vision latency.
    pub fn torque_written(&mut self, written_ns: u64) {
        if let Some((capture, stamp, tick_start)) = self.pending_latency.take() {
            self.stats.vision.record(capture, stamp, tick_start, written_ns);
        }
    }

    /// The stats snapshot (also written at exit).
    pub fn stats_record(&self, link: &LinkStatus) -> StatsRecord {
        let c = self.stats.compute.summary();
        let w = self.stats.wakeup.summary();
        StatsRecord {
            time_s: self.time_s,
            ticks: self.stats.ticks,
            compute_p50_us: c.p50_us,
            compute_p99_us: c.p99_us,
            compute_max_us: c.max_us,
            wakeup_p50_us: w.p50_us,
            wakeup_p99_us: w.p99_us,
            wakeup_max_us: w.max_us,
            missed_deadlines: self.stats.missed_deadlines,
            packets_lost: self.counters.packets_lost,
            packets_duplicate: self.counters.packets_duplicate,
            datagrams_rejected: self.counters.datagrams_rejected,
            recv_timeouts: self.counters.silent_cycles,
            log_dropped: self.log.dropped,
            krc_latency_ms: f64::from(link.robot_latency_s) * 1e3,
            krc_jitter_ms: f64::from(link.robot_jitter_s) * 1e3,
            krc_miss_rate: f64::from(link.robot_miss_rate),
        }
    }

    pub fn shaper(&self) -> &TorqueShaper {
        &self.shaper
    }

    /// The joint-impedance hold sent with the last torque (during the stop).
    pub fn joint_hold(&self) -> Option<JointHold> {
        self.joint_hold
    }

    pub fn safety(&self) -> SafetyState {
        self.safety
    }

    pub fn time_s(&self) -> f64 {
        self.time_s
    }
}
