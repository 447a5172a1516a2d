//! The loop body, one call per robot cycle: inputs → mode → kinematics → controller →
//! supervisor → torque shaping → black box, log, telemetry. Allocation-free, lock-free and
//! non-blocking after [`Tick::new`] (proved by `tests/daemon_no_alloc.rs`).

use super::config::{DaemonConfig, OperatorSource, StartMode, TrocarSource};
use super::inputs::{Operator, Outgoing, ScriptedPath, TransportIo, TrocarCandidate, TrocarStatus, TrocarTracker};
use super::log::{LogProducer, LogRecord, RegistrationRecord, StatsRecord};
use super::path_follower::PathFollower;
use super::robot::Sample;
use super::state_machine::{decide, Recorder};
use super::stats::LoopStats;
use super::supervisor::{
    BlackBox, CycleRecord, Events, Latch, Reaction, Reason, SafetyEvent, TorqueLimits, TorqueShaper,
};
use anyhow::{Context, Result};
use nalgebra::Vector3;
use trocar_controllers::interface::{ControlInputs, Controller, JointPdGravity, Joints, SwivelBand, TrocarEstimate};
use trocar_model::registration::RegistrationConfig;
use trocar_model::{Data, FrameId, Model, SwivelFrames, LWR4PLUS_ELBOW, LWR4PLUS_SHOULDER, LWR4PLUS_WRIST};
use trocar_shared::{clock::monotonic_ns, ControlTelemetry, ControllerKind, Mode, Reply, ReplyResult, SafetyState};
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
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct TickCounters {
    pub packets_lost: u64,
    pub packets_duplicate: u64,
    pub datagrams_rejected: u64,
    pub silent_cycles: u64,
    pub events: u64,
    pub gravity_mismatch_max_nm: f64,
}

/// Number of [`Reason`] variants (for per-reason throttles).
const REASONS: usize = 22;

pub struct Tick {
    dt: f64,
    model: Model<7>,
    data: Data<7>,
    flange: FrameId,
    swivel_frames: SwivelFrames,
    controller: Box<dyn Controller + Send>,
    controller_kind: ControllerKind,
    hold: JointPdGravity,
    shaper: TorqueShaper,
    pub blackbox: BlackBox,
    events: Events,
    trocar: TrocarTracker,
    trocar_source: TrocarSource,
    fixed_trocar: Vector3<f64>,
    operator: Operator,
    master_max_age_ns: u64,
    recorder: Recorder,
    pub io: Option<TransportIo>,
    pub log: LogProducer,
    pub stats: LoopStats,
    pub counters: TickCounters,
    // Limits.
    lower: Joints,
    upper: Joints,
    velocity_limit: Joints,
    margin: f64,
    tracking_limit: f64,
    rcm_limit: f64,
    settle_s: f64,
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
    latches: [Latch; REASONS],
    last_warn_s: [f64; REASONS],
    safety: SafetyState,
    log_every: u32,
    telemetry_every: u32,
    cycle: u64,
    stats_every_s: f64,
    next_stats_s: f64,
    /// A trocar estimate injected in-process (tests' vision stand-in; bypasses the transport's
    /// validation on purpose, to exercise the supervisor's own NaN check).
    pub injected_trocar: Option<trocar_shared::TrocarEstimate>,
    pub last_record: CycleRecord,
    time_s: f64,
    /// A new vision sample used this tick: (capture, publish stamp, tick start), ns.
    pending_latency: Option<(u64, u64, u64)>,
    /// The trocar was fresh last tick (gates the automatic teleop start).
    trocar_fresh: bool,
    /// `robot.comm_timeout_ms`: a gap this long in the KRC's sequence is a communication loss.
    comm_timeout_ms: f64,
}

fn reason_index(r: Reason) -> usize {
    r as usize
}

impl Tick {
    /// Build everything the loop needs (allocates; call before the loop, in the loop thread).
    pub fn new(
        config: &DaemonConfig,
        scenario: &Scenario,
        io: Option<TransportIo>,
        log: LogProducer,
        dt: f64,
    ) -> Result<Self> {
        let model = scenario.nominal.clone();
        let controller = trocar_controllers::registry::build(
            &config.controller.name,
            config.controller.gains.as_ref(),
            model.clone(),
        )
        .with_context(|| format!("controller.{}", config.controller.name))?;
        let controller_kind = match config.controller.name.as_str() {
            "ccc" => ControllerKind::Ccc,
            "secs" => ControllerKind::Secs,
            "dcac" => ControllerKind::Dcac,
            "ihrcc" => ControllerKind::Ihrcc,
            "decoupled" => ControllerKind::DecoupledNullspace,
            "neural-admittance" => ControllerKind::NeuralAdmittance,
            _ => ControllerKind::None,
        };
        let flange = model.frame_id(&scenario.spec.robot.flange).context("robot.flange")?;
        let swivel_frames = model
            .swivel_frames(LWR4PLUS_SHOULDER, LWR4PLUS_ELBOW, LWR4PLUS_WRIST)
            .context("swivel frames")?;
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
        let mut trocar = TrocarTracker::new(
            config.trocar.max_age_ms,
            config.trocar.stop_age_ms,
            config.trocar.predict,
        );
        let fixed_trocar = config
            .trocar
            .fixed_m
            .map(Vector3::from)
            .unwrap_or_else(|| scenario.trocar_position());
        if matches!(config.trocar.source, TrocarSource::Fixed | TrocarSource::Registered) {
            trocar.seed(fixed_trocar, monotonic_ns());
        }
        Ok(Self {
            dt,
            lower: Joints::from_fn(|i, _| model.limits[i].lower),
            upper: Joints::from_fn(|i, _| model.limits[i].upper),
            velocity_limit: Joints::from_fn(|i, _| model.limits[i].velocity * s.velocity_fraction),
            hold: JointPdGravity::new(
                model.clone(),
                Joints::from(JointPdGravity::DEFAULT_KP),
                Joints::from(JointPdGravity::DEFAULT_KD),
                false,
            ),
            model,
            data: Data::new(),
            flange,
            swivel_frames,
            controller,
            controller_kind,
            shaper: TorqueShaper::new(TorqueLimits {
                effort,
                step: s.torque_rate_nm_per_ms * dt * 1e3,
                blend_ticks: (s.blend_s / dt).round().max(1.0) as u32,
            }),
            blackbox: BlackBox::new(s.blackbox_cycles),
            events: Events::default(),
            trocar,
            trocar_source: config.trocar.source,
            fixed_trocar,
            operator,
            master_max_age_ns: (config.operator.master_max_age_ms * 1e6) as u64,
            recorder,
            io,
            log,
            stats: LoopStats::default(),
            counters: TickCounters::default(),
            margin: s.joint_limit_margin_rad,
            tracking_limit: s.tracking_error_m,
            rcm_limit: s.rcm_error_m,
            settle_s: s.blend_s,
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
            latches: [Latch::default(); REASONS],
            last_warn_s: [f64::NEG_INFINITY; REASONS],
            safety: SafetyState::Ok,
            log_every: config.run.log_every,
            telemetry_every: config.run.telemetry_every,
            cycle: 0,
            stats_every_s: config.run.stats_every_s,
            next_stats_s: config.run.stats_every_s,
            injected_trocar: None,
            last_record: CycleRecord::default(),
            time_s: 0.0,
            pending_latency: None,
            trocar_fresh: false,
            comm_timeout_ms: config.robot.comm_timeout_ms,
        })
    }

    fn raise(&mut self, reason: Reason, reaction: Reaction, value: f64, limit: f64, joint: i32) {
        self.events.push(SafetyEvent {
            time_s: self.time_s,
            reason,
            reaction,
            value,
            limit,
            joint,
        });
        if reaction.stops() {
            let style = if reaction == Reaction::SafeStop {
                StopStyle::HoldPose
            } else {
                StopStyle::Gravity
            };
            // A stop never softens an earlier, stricter one (gravity hold after a NaN stays).
            let style = if self.mode == Mode::SafeStop && self.stop_style == StopStyle::Gravity {
                StopStyle::Gravity
            } else {
                style
            };
            if self.mode != Mode::SafeStop || style != self.stop_style {
                self.stop_style = style;
                self.enter(Mode::SafeStop);
                self.blackbox.trigger();
            }
        }
    }

    /// Raise on the rising edge of `active` only.
    fn raise_edge(&mut self, active: bool, reason: Reason, reaction: Reaction, value: f64, limit: f64, joint: i32) {
        if self.latches[reason_index(reason)].rising(active) {
            self.raise(reason, reaction, value, limit, joint);
        }
    }

    /// A warning at most once per second per reason (`value` = the count since the last one).
    fn warn(&mut self, reason: Reason, value: f64) {
        let i = reason_index(reason);
        if self.time_s - self.last_warn_s[i] >= 1.0 {
            self.last_warn_s[i] = self.time_s;
            self.raise(reason, Reaction::Warn, value, 0.0, -1);
        }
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
        match mode {
            Mode::Teleop => {
                self.controller.reset();
                let tip = self.model.frame_position(&self.data, self.model.tip_frame());
                self.operator.start(&tip, self.time_s);
                let psi = self.model.swivel(&self.data, &self.swivel_frames).angle;
                self.swivel_band = Some(self.fixed_band.unwrap_or(SwivelBand {
                    min: psi - 0.35,
                    max: psi + 0.35,
                }));
            }
            Mode::SafeStop => self.hold.reset(),
            Mode::RegisterTrocar => self.recorder.start(self.time_s),
            _ => {}
        }
    }

    /// Operator commands over the transport, with replies. Non-blocking.
    fn handle_commands(&mut self, now_ns: u64, commanding: bool) {
        let Some(io) = self.io.as_mut() else { return };
        let _ = io.command.receive();
        let Some(cmd) = io.command.latest().fresh(now_ns).copied() else {
            return;
        };
        if cmd.request_id == self.last_command_id {
            return;
        }
        self.last_command_id = cmd.request_id;
        let Some(kind) = cmd.command() else { return };
        let decision = decide(self.mode, kind, commanding);
        if kind == trocar_shared::CommandKind::Stop {
            self.raise(Reason::OperatorStop, Reaction::SafeStop, 0.0, 0.0, -1);
        } else if let Some(mode) = decision.enter {
            if mode == Mode::HandsOn {
                // Leaving a stop: clear the edge latches so a persisting fault is raised again.
                self.latches = [Latch::default(); REASONS];
            }
            self.enter(mode);
        }
        let reply = Reply::to(&cmd, decision.result, self.mode);
        if let Some(io) = self.io.as_mut() {
            io.send(Outgoing::Reply(reply));
        }
    }

    fn reply_completed(&mut self, result: ReplyResult) {
        let mode = self.mode;
        if let Some(io) = self.io.as_mut() {
            let mut cmd = trocar_shared::Command::new(
                self.last_command_id.max(1),
                trocar_shared::CommandKind::RegisterTrocar,
                ControllerKind::None,
            );
            cmd.header = Default::default();
            io.send(Outgoing::Reply(Reply::to(&cmd, result, mode)));
        }
    }

    fn trocar_candidate(&mut self, sample: &Sample, now_ns: u64) -> Option<TrocarCandidate> {
        if let Some(e) = self.injected_trocar.take() {
            return Some(TrocarCandidate {
                position: Vector3::from(e.position_m),
                velocity: Vector3::from(e.velocity_mps),
                stamp_ns: now_ns,
                capture_ns: now_ns,
                published_ns: now_ns,
                lost: e.status() == Some(trocar_shared::EstimateStatus::Lost),
            });
        }
        match self.trocar_source {
            TrocarSource::Transport => {
                let io = self.io.as_mut()?;
                let _ = io.trocar.receive();
                let latest = io.trocar.latest();
                let e = latest.get()?;
                Some(TrocarCandidate {
                    position: Vector3::from(e.position_m),
                    velocity: Vector3::from(e.velocity_mps),
                    stamp_ns: latest.stamp_ns()?,
                    capture_ns: e.capture_ns,
                    published_ns: e.header.stamp_ns,
                    lost: e.status() == Some(trocar_shared::EstimateStatus::Lost),
                })
            }
            TrocarSource::Sim => sample.sim_trocar.map(|t| TrocarCandidate {
                position: t.position,
                velocity: t.velocity,
                stamp_ns: now_ns,
                capture_ns: now_ns,
                published_ns: now_ns,
                lost: false,
            }),
            TrocarSource::Fixed | TrocarSource::Registered => Some(TrocarCandidate {
                position: self.fixed_trocar,
                velocity: Vector3::zeros(),
                stamp_ns: now_ns,
                capture_ns: now_ns,
                published_ns: now_ns,
                lost: false,
            }),
        }
    }

    /// A cycle without a measurement (FRI receive timeout): supervise the silence.
    pub fn silence(&mut self, silence_ns: u64, rejected: u64) {
        self.events.clear();
        self.counters.silent_cycles += 1;
        if rejected > 0 {
            self.counters.datagrams_rejected += rejected;
            self.warn(Reason::DatagramRejected, rejected as f64);
        }
        if self.commanding_prev && silence_ns as f64 * 1e-6 > self.comm_timeout_ms {
            self.raise_edge(
                true,
                Reason::CommunicationTimeout,
                Reaction::SafeStop,
                silence_ns as f64 * 1e-6,
                self.comm_timeout_ms,
                -1,
            );
        }
        self.flush_events();
    }

    fn flush_events(&mut self) {
        for i in 0..16 {
            let Some(e) = self.events.iter().nth(i).copied() else {
                break;
            };
            self.counters.events += 1;
            self.log.push(LogRecord::Event {
                event: e,
                mode: self.mode.code(),
            });
        }
        self.events.clear();
    }

    /// One cycle: returns the torque to send (finite, limited, blended).
    pub fn tick(&mut self, sample: &Sample) -> Joints {
        let now_ns = monotonic_ns();
        self.events.clear();
        self.time_s = sample.state.time;
        let state = &sample.state;
        let link = sample.link;

        // Link.
        self.counters.packets_lost += link.lost;
        self.counters.datagrams_rejected += link.rejected;
        if link.lost > 0 {
            self.warn(Reason::PacketLost, link.lost as f64);
        }
        if link.rejected > 0 {
            self.warn(Reason::DatagramRejected, link.rejected as f64);
        }
        if link.duplicate {
            self.counters.packets_duplicate += 1;
            self.warn(Reason::PacketDuplicate, 1.0);
        }
        let period_ns = self.dt * 1e9;
        // Consecutive measurements missing from the KRC's sequence are silence the KRC itself
        // produced: a communication loss even when this process was not scheduled while it
        // lasted (then `silence()` never sees the quiet socket, only this gap afterwards).
        let gap_ms = link.lost as f64 * period_ns * 1e-6;
        if self.commanding_prev && gap_ms > self.comm_timeout_ms {
            self.raise_edge(
                true,
                Reason::CommunicationTimeout,
                Reaction::SafeStop,
                gap_ms,
                self.comm_timeout_ms,
                -1,
            );
        }
        if sample.wakeup_late_ns as f64 > 0.5 * period_ns && link.quality != trocar_fri::FriQuality::Perfect {
            self.warn(Reason::PacketLate, sample.wakeup_late_ns as f64 * 1e-6);
        }
        let active = !matches!(self.mode, Mode::Monitor | Mode::SafeStop);
        if self.commanding_prev && !link.drives_on {
            self.raise_edge(
                active || self.mode == Mode::SafeStop,
                Reason::DrivesOff,
                Reaction::GravityCompHold,
                0.0,
                0.0,
                -1,
            );
        }
        self.raise_edge(
            link.commanding && link.quality < trocar_fri::FriQuality::Ok,
            Reason::FriQualityLow,
            Reaction::GravityCompHold,
            f64::from(link.quality.to_wire()),
            f64::from(trocar_fri::FriQuality::Ok.to_wire()),
            -1,
        );
        self.commanding_prev = link.commanding;

        // State: finite, inside the limits.
        let finite = state
            .q
            .iter()
            .chain(state.qd.iter())
            .chain(state.tau_measured.iter())
            .chain(state.gravity_krc.iter())
            .all(|x| x.is_finite());
        self.raise_edge(
            !finite,
            Reason::NonFiniteState,
            Reaction::GravityCompHold,
            f64::NAN,
            0.0,
            -1,
        );
        let mut near_limit = None;
        let mut too_fast = None;
        for i in 0..7 {
            let q = state.q[i];
            if q < self.lower[i] + self.margin || q > self.upper[i] - self.margin {
                near_limit.get_or_insert(i);
            }
            if state.qd[i].abs() > self.velocity_limit[i] {
                too_fast.get_or_insert(i);
            }
        }
        if let Some(i) = near_limit {
            let reason = if self.first_tick {
                Reason::StartupJointLimit
            } else {
                Reason::JointPositionLimit
            };
            let limit = if state.q[i] > 0.0 {
                self.upper[i] - self.margin
            } else {
                self.lower[i] + self.margin
            };
            self.raise_edge(true, reason, Reaction::SafeStop, state.q[i], limit, i as i32);
        } else if self.mode != Mode::SafeStop {
            // Re-armed only outside a stop, so a stopped arm hovering at the margin logs once.
            self.latches[reason_index(Reason::JointPositionLimit)].rising(false);
        }
        if let Some(i) = too_fast {
            self.raise_edge(
                true,
                Reason::JointVelocityLimit,
                Reaction::SafeStop,
                state.qd[i],
                self.velocity_limit[i],
                i as i32,
            );
        } else if self.mode != Mode::SafeStop {
            self.latches[reason_index(Reason::JointVelocityLimit)].rising(false);
        }
        self.first_tick = false;

        // Kinematics (own model; a non-finite q is not propagated into FK).
        let q_fk = if finite { state.q } else { self.last_q() };
        self.model.forward_kinematics(&mut self.data, &q_fk);
        let tip = self.model.frame_position(&self.data, self.model.tip_frame());
        let flange = self.model.frame_position(&self.data, self.flange);
        let axis = (tip - flange).normalize();
        let swivel = self.model.swivel(&self.data, &self.swivel_frames).angle;

        // Commands and automatic start.
        self.handle_commands(now_ns, link.commanding);
        // An automatic teleop start waits (in monitor) for a fresh trocar: teleop without one
        // would be an immediate TrocarTimeout stop.
        let start_ready = self.start_mode != StartMode::Teleop || self.trocar_fresh;
        if !self.started && link.commanding && finite && start_ready {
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

        // Trocar.
        let candidate = self.trocar_candidate(sample, now_ns);
        let (trocar, trocar_velocity, trocar_status) = self.trocar.update(candidate, now_ns);
        self.trocar_fresh = trocar_status == TrocarStatus::Fresh;
        let teleop = self.mode == Mode::Teleop;
        self.raise_edge(
            teleop && trocar_status == TrocarStatus::NonFinite,
            Reason::NonFiniteInput,
            Reaction::SafeStop,
            f64::NAN,
            0.0,
            -1,
        );
        let frozen_age = match trocar_status {
            TrocarStatus::Frozen { age_s } => Some(age_s),
            _ => None,
        };
        self.raise_edge(
            self.mode == Mode::Teleop && frozen_age.is_some(),
            Reason::TrocarStale,
            Reaction::FreezeTrocar,
            frozen_age.unwrap_or(0.0),
            0.0,
            -1,
        );
        if let TrocarStatus::Timeout { age_s } | TrocarStatus::Frozen { age_s } = trocar_status {
            let timeout = matches!(trocar_status, TrocarStatus::Timeout { .. });
            self.raise_edge(
                self.mode == Mode::Teleop && timeout,
                Reason::TrocarTimeout,
                Reaction::SafeStop,
                age_s,
                0.0,
                -1,
            );
        }
        if self.mode == Mode::Teleop && trocar_status == TrocarStatus::Missing {
            self.raise(Reason::TrocarTimeout, Reaction::SafeStop, f64::INFINITY, 0.0, -1);
        }

        // Operator.
        let is_master = matches!(self.operator, Operator::Master { .. });
        let (master, master_age) = match self.io.as_mut() {
            Some(io) if is_master => {
                let _ = io.master.receive();
                let latest = io.master.latest();
                let age = latest.stamp_ns().map(|s| now_ns.saturating_sub(s));
                let fresh = age.is_some_and(|a| a <= self.master_max_age_ns);
                (if fresh { latest.get().copied() } else { None }, age)
            }
            _ => (None, None),
        };
        if is_master && self.mode == Mode::Teleop {
            let limit_ms = self.master_max_age_ns as f64 * 1e-6;
            let age_ms = master_age.map_or(f64::INFINITY, |a| a as f64 * 1e-6);
            self.raise_edge(
                master.is_none(),
                Reason::MasterStale,
                Reaction::HoldPose,
                age_ms,
                limit_ms,
                -1,
            );
        }
        let master_stale = matches!(self.operator, Operator::Master { .. }) && master.is_none();
        if let (Operator::VisionPath(follower), Some(io)) = (&mut self.operator, self.io.as_mut()) {
            if let Ok(Some(path)) = io.paths.receive() {
                follower.set_path(path);
            }
        }
        let (tip_d, tip_d_velocity) = if self.mode == Mode::Teleop {
            self.operator.desired(
                self.time_s,
                now_ns,
                self.dt,
                master.as_ref(),
                &trocar_velocity,
                master_stale,
            )
        } else {
            (tip, Vector3::zeros())
        };
        let path_deviation = match &self.operator {
            Operator::VisionPath(f) if teleop && f.on_path(self.time_s) => f.deviation(&tip),
            _ => f64::NAN,
        };

        // Registration.
        if self.mode == Mode::RegisterTrocar {
            if let Some((lines, result)) = self.recorder.step(self.time_s, &flange, &tip) {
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
                match result {
                    Ok(r) => {
                        self.fixed_trocar = r.trocar;
                        if self.trocar_source == TrocarSource::Registered {
                            self.trocar.seed(r.trocar, now_ns);
                        }
                        self.reply_completed(ReplyResult::Completed);
                    }
                    Err(_) => {
                        self.raise(Reason::RegistrationRefused, Reaction::Warn, lines as f64, 0.0, -1);
                        self.reply_completed(ReplyResult::Rejected);
                    }
                }
                self.enter(Mode::HandsOn);
            }
        }

        // Errors the supervisor limits in teleop (after the hand-over has settled).
        let tip_error = (tip_d - tip).norm();
        let rcm = rcm_error(&trocar, &tip, &axis);
        let settled = self.mode == Mode::Teleop && self.time_s - self.mode_since_s > self.settle_s;
        if settled && tip_error > self.tracking_limit {
            self.raise(
                Reason::TrackingError,
                Reaction::SafeStop,
                tip_error,
                self.tracking_limit,
                -1,
            );
        }
        if settled && rcm > self.rcm_limit {
            self.raise(Reason::RcmError, Reaction::SafeStop, rcm, self.rcm_limit, -1);
        }

        // Controller.
        let inputs = ControlInputs {
            tip_position: tip_d,
            tip_velocity: tip_d_velocity,
            trocar: TrocarEstimate {
                position: trocar,
                velocity: trocar_velocity,
            },
            swivel_band: self.swivel_band.unwrap_or(SwivelBand { min: -0.35, max: 0.35 }),
            dt: self.dt,
        };
        let tau_cmd = match self.mode {
            Mode::Teleop if finite => self.controller.step(state, &inputs),
            Mode::SafeStop if finite && self.stop_style == StopStyle::HoldPose => self.hold.step(state, &inputs),
            _ => Joints::zeros(),
        };
        if !tau_cmd.iter().all(|x| x.is_finite()) {
            self.raise(Reason::NonFiniteOutput, Reaction::GravityCompHold, f64::NAN, 0.0, -1);
        }
        let tau = if !link.commanding {
            self.shaper.idle();
            Joints::zeros()
        } else {
            let (tau, shaped) = self.shaper.shape(&tau_cmd);
            if let Some(i) = shaped.clamped_joint {
                self.warn(Reason::TorqueLimit, tau_cmd[i]);
            }
            if let Some(i) = shaped.rate_limited_joint {
                self.warn(Reason::TorqueRate, tau_cmd[i]);
            }
            tau
        };

        // Capture-to-torque latency of a vision sample, measured when a torque that used it
        // leaves (`torque_written`).
        if let Some((capture_ns, published_ns)) = self.trocar.new_sample.take() {
            if teleop && link.commanding && self.trocar_source == TrocarSource::Transport {
                self.pending_latency = Some((capture_ns, published_ns, now_ns));
            }
        }

        // Safety state for telemetry.
        self.safety = match self.mode {
            Mode::SafeStop if self.stop_style == StopStyle::Gravity => SafetyState::GravityHold,
            Mode::SafeStop => SafetyState::Stopped,
            _ if frozen_age.is_some() && teleop => SafetyState::FreezeTrocar,
            _ if master_stale && teleop => SafetyState::Hold,
            _ => SafetyState::Ok,
        };

        // Record: black box every cycle, log every `log_every`.
        let record = CycleRecord {
            time_s: self.time_s,
            mode: self.mode.code(),
            safety: self.safety.code(),
            q: state.q.into(),
            qd: state.qd.into(),
            tau_cmd: tau_cmd.into(),
            tau_sent: tau.into(),
            tau_measured: state.tau_measured.into(),
            tip_m: tip.into(),
            tip_desired_m: tip_d.into(),
            trocar_m: trocar.into(),
            tip_error_m: tip_error,
            rcm_error_m: rcm,
            swivel_rad: swivel,
            mono_ns: now_ns,
            path_deviation_m: path_deviation,
        };
        self.blackbox.push(&record);
        self.last_record = record;
        if self.cycle % u64::from(self.log_every) == 0 {
            self.log.push(LogRecord::Cycle(record));
            if finite {
                let g = self.model.gravity_torque(&mut self.data, &state.q);
                let mismatch = (g - state.gravity_krc).amax();
                self.counters.gravity_mismatch_max_nm = self.counters.gravity_mismatch_max_nm.max(mismatch);
            }
        }
        // Hand a frozen black box to the writer a few records per tick.
        if self.log.free() > 64 {
            if let Some((dump, records, last)) = self.blackbox.drain(16) {
                let n = records.len();
                for (k, r) in records.iter().enumerate() {
                    self.log.push(LogRecord::BlackBox {
                        dump,
                        record: *r,
                        last: last && k + 1 == n,
                    });
                }
            }
        }
        self.flush_events();

        // Telemetry (non-blocking publish).
        if self.cycle % u64::from(self.telemetry_every) == 0 {
            let timing = self.stats.timing();
            if let Some(io) = self.io.as_mut() {
                let clamp3 = |v: Vector3<f64>| -> [f64; 3] {
                    v.map(|x| if x.is_finite() { x.clamp(-3.0, 3.0) } else { 0.0 }).into()
                };
                let msg = ControlTelemetry {
                    tip_actual_m: clamp3(tip),
                    tip_desired_m: clamp3(tip_d),
                    trocar_used_m: clamp3(trocar),
                    // No trocar yet: there is no RCM error to show (not the distance to the origin).
                    rcm_error_m: if rcm.is_finite() && trocar_status != TrocarStatus::Missing {
                        rcm.clamp(0.0, 3.0)
                    } else {
                        0.0
                    },
                    swivel_angle_rad: if swivel.is_finite() { swivel } else { 0.0 },
                    controller: if teleop {
                        self.controller_kind.code()
                    } else {
                        ControllerKind::None.code()
                    },
                    safety: self.safety.code(),
                    mode: self.mode.code(),
                    timing,
                    ..ControlTelemetry::default()
                };
                io.send(Outgoing::Telemetry(msg));
            }
        }
        if self.time_s >= self.next_stats_s {
            self.next_stats_s += self.stats_every_s;
            let s = self.stats_record(&link);
            self.log.push(LogRecord::Stats(s));
        }
        self.cycle += 1;
        tau
    }

    /// The torque of the last tick left at `written_ns`: closes a pending vision latency.
    pub fn torque_written(&mut self, written_ns: u64) {
        if let Some((capture, stamp, tick_start)) = self.pending_latency.take() {
            self.stats.vision.record(capture, stamp, tick_start, written_ns);
        }
    }

    fn last_q(&self) -> Joints {
        Joints::from(self.last_record.q)
    }

    /// The stats snapshot (also written at exit).
    pub fn stats_record(&self, link: &super::robot::LinkStatus) -> StatsRecord {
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
            krc_latency_ms: f64::from(link.krc_latency_s) * 1e3,
            krc_jitter_ms: f64::from(link.krc_jitter_s) * 1e3,
            krc_miss_rate: f64::from(link.krc_miss_rate),
        }
    }

    pub fn shaper(&self) -> &TorqueShaper {
        &self.shaper
    }

    pub fn safety(&self) -> SafetyState {
        self.safety
    }

    pub fn time_s(&self) -> f64 {
        self.time_s
    }
}
