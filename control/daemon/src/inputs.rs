//! The loop's inputs besides the robot: the operator (scripted path or haptic master) and the
//! transport ports (the trocar they carry is judged in `trocar.rs`). Everything here is read without blocking: `receive()` drains what
//! arrived and keeps the newest valid sample.

use super::metrics::TransportDrops;
use super::path_follower::PathFollower;
use super::tick_io::{Arrivals, Stamped, TickOutput};
use anyhow::{Context, Result};
use nalgebra::{Matrix3, Vector3};
use trocar_shared::clock_link::{ClockResponder, ClockThread};
use trocar_shared::udp::VerifyBudget;
use trocar_shared::{
    Command, ControlTelemetry, MasterState, Publisher, Reply, Subscriber, TaskPath as PublishedPath, Transport,
    TransportKind, TrocarEstimate,
};
use trocar_sim::teleoperator::{TaskPath, Teleoperator};

/// HMAC verifications the tick spends on its UDP inputs (≈ 0.9 µs each with SHA-NI; the
/// genuine streams need ≤ 3 per tick: one master frame, a vision frame, rarely a command).
pub const VERIFY_BUDGET_PER_TICK: u32 = 16;

/// A message the loop hands to the publisher thread.
#[derive(Clone, Copy, Debug)]
pub enum Outgoing {
    Telemetry(ControlTelemetry),
    Reply(Reply),
}

/// The loop's inputs from the transport (subscribers: `receive()` is non-blocking and
/// allocation-free) and its outbox. Publishing goes through a bounded SPSC ring to a publisher
/// thread because an iceoryx2 `publish()` allocates once per call (measured by
/// `tests/daemon_no_alloc.rs`); the ring drops and counts instead of blocking.
/// Created in the loop thread (iceoryx2 ports are not `Send`).
pub struct TransportIo {
    pub trocar: Subscriber<TrocarEstimate>,
    pub master: Subscriber<MasterState>,
    pub command: Subscriber<Command>,
    /// The AR task paths vision publishes (followed by `operator.source = "vision-path"`).
    pub paths: Subscriber<PublishedPath>,
    outbox: rtrb::Producer<Outgoing>,
    /// Messages dropped because the outbox was full.
    pub outbox_dropped: u64,
    /// Over UDP vision may be on another host: its clock probes are answered in a thread of
    /// their own (`trocar_shared::clock_link`; not in the tick, whose inputs are what replay
    /// records). Ends with this.
    _clock_responder: Option<ClockThread>,
    _transport: Transport,
}

impl TransportIo {
    pub fn new(config: &trocar_shared::Config) -> Result<Self> {
        let transport = Transport::new(config).context("transport")?;
        let (outbox, rx) = rtrb::RingBuffer::new(256);
        let publisher_config = config.clone();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        std::thread::Builder::new()
            .name("trocar-publisher".into())
            .spawn(move || publisher_thread(publisher_config, rx, ready_tx))?;
        ready_rx.recv().context("publisher thread")??;
        let clock_responder = match config.transport {
            TransportKind::Udp => {
                let responder =
                    ClockResponder::new(&transport).context("clock_probe port (the clock exchange with vision)")?;
                Some(ClockThread::spawn("trocar-clock", move |stop| {
                    responder.run(stop);
                })?)
            }
            TransportKind::Iceoryx2 => None,
        };
        Ok(Self {
            trocar: transport.subscriber().context("trocar_estimate subscriber")?,
            master: transport.subscriber().context("master_state subscriber")?,
            command: transport.subscriber().context("command subscriber")?,
            paths: transport.subscriber().context("task_path subscriber")?,
            outbox,
            outbox_dropped: 0,
            _clock_responder: clock_responder,
            _transport: transport,
        })
    }

    /// Messages each subscriber dropped (malformed, unauthenticated, replayed …), by reason.
    pub fn drops(&self) -> TransportDrops {
        let counts = |d: &trocar_shared::drops::DropCounters| {
            trocar_shared::drops::DropReason::ALL
                .iter()
                .filter(|r| d.count(**r) > 0)
                .map(|r| (r.name().to_string(), d.count(*r)))
                .collect()
        };
        TransportDrops {
            trocar_estimate: counts(self.trocar.drops()),
            task_path: counts(self.paths.drops()),
            master_state: counts(self.master.drops()),
            command: counts(self.command.drops()),
        }
    }

    /// What arrived on each port since the last call, stamped with its arrival. Never blocks,
    /// never allocates; a port error counts as nothing arrived (the subscriber counted it).
    pub fn poll(&mut self) -> Arrivals {
        fn take<T: trocar_shared::messages::Message>(
            sub: &mut Subscriber<T>,
            budget: &mut VerifyBudget,
        ) -> Option<Stamped<T>> {
            match sub.receive_within(budget) {
                Ok(Some(_)) => {
                    let latest = sub.latest();
                    Some(Stamped {
                        value: *latest.get()?,
                        arrival_ns: latest.stamp_ns()?,
                    })
                }
                _ => None,
            }
        }
        // One HMAC budget for all four UDP ports per tick (docs/safety.md U12): a flood costs
        // the tick at most VERIFY_BUDGET_PER_TICK verifications. Commands first, so an operator's
        // stop is verified before anything else; then the 1 kHz master, then vision.
        let mut budget = VerifyBudget::new(VERIFY_BUDGET_PER_TICK);
        let command = take(&mut self.command, &mut budget);
        let master = take(&mut self.master, &mut budget);
        let trocar = take(&mut self.trocar, &mut budget);
        let path = take(&mut self.paths, &mut budget);
        Arrivals {
            trocar,
            master,
            command,
            path,
        }
    }

    /// Hand a tick's telemetry and replies to the publisher thread.
    pub fn send_output(&mut self, out: &TickOutput) {
        for reply in out.replies.iter().flatten() {
            self.send(Outgoing::Reply(*reply));
        }
        if let Some(t) = out.telemetry {
            self.send(Outgoing::Telemetry(t));
        }
    }

    /// Hand a message to the publisher thread; never blocks (full: dropped and counted).
    pub fn send(&mut self, message: Outgoing) {
        if self.outbox.push(message).is_err() {
            self.outbox_dropped += 1;
        }
    }
}

/// Publishes what the loop hands over: every reply, and the newest telemetry of each batch
/// (latest-value semantics, like the transport itself). Ends when the loop drops its outbox.
fn publisher_thread(
    config: trocar_shared::Config,
    mut rx: rtrb::Consumer<Outgoing>,
    ready: std::sync::mpsc::Sender<Result<()>>,
) {
    let ports = Transport::new(&config).map_err(anyhow::Error::from).and_then(|t| {
        let telemetry: Publisher<ControlTelemetry> = t.publisher()?;
        let reply: Publisher<Reply> = t.publisher()?;
        Ok((t, telemetry, reply))
    });
    let (_transport, mut telemetry, mut reply) = match ports {
        Ok(p) => {
            let _ = ready.send(Ok(()));
            p
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return;
        }
    };
    loop {
        let mut newest = None;
        while let Ok(m) = rx.pop() {
            match m {
                Outgoing::Telemetry(t) => newest = Some(t),
                Outgoing::Reply(r) => {
                    let _ = reply.publish(&r);
                }
            }
        }
        if let Some(t) = newest {
            let _ = telemetry.publish(&t);
        }
        if rx.is_abandoned() && rx.is_empty() {
            return;
        }
        std::thread::sleep(std::time::Duration::from_micros(500));
    }
}

/// The scripted operator's path, from the scenario's `[reference]` (001 eq. 15 mapping).
#[derive(Clone, Copy, Debug)]
pub struct ScriptedPath {
    pub path: TaskPath,
    pub scale: f64,
    pub rotation: Matrix3<f64>,
    pub anchor_offset: Vector3<f64>,
    pub k0: f64,
    pub hold_after_s: f64,
}

/// Where X_d comes from during teleop.
// Inline on purpose: boxing the large variant would put a heap allocation on the hot path.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug)]
pub enum Operator {
    Scripted {
        path: ScriptedPath,
        teleop: Option<Teleoperator>,
        started_s: f64,
    },
    Master {
        scale: f64,
        /// (tip X_d, master position) when the clutch engaged.
        reference: Option<(Vector3<f64>, Vector3<f64>)>,
        desired: Vector3<f64>,
    },
    VisionPath(PathFollower),
}

impl Operator {
    /// Teleop starts at the current tip.
    pub fn start(&mut self, tip: &Vector3<f64>, now_s: f64) {
        match self {
            Operator::Scripted {
                path,
                teleop,
                started_s,
            } => {
                *teleop = Some(Teleoperator::new(
                    path.path,
                    path.scale,
                    path.rotation,
                    tip + path.anchor_offset,
                    path.k0,
                    path.hold_after_s,
                    *tip,
                ));
                *started_s = now_s;
            }
            Operator::Master { reference, desired, .. } => {
                *reference = None;
                *desired = *tip;
            }
            Operator::VisionPath(f) => f.start(tip, now_s),
        }
    }

    /// X_d, Ẋ_d this tick. `master`: the fresh master sample, or None when stale (→ hold);
    /// `board_velocity`: the trocar's, which a vision path moves with.
    #[allow(clippy::too_many_arguments)]
    pub fn desired(
        &mut self,
        now_s: f64,
        now_ns: u64,
        dt: f64,
        master: Option<&MasterState>,
        board_velocity: &Vector3<f64>,
        hold: bool,
    ) -> (Vector3<f64>, Vector3<f64>) {
        match self {
            Operator::VisionPath(f) => f.desired(now_s, now_ns, dt, board_velocity, hold),
            Operator::Scripted { teleop, started_s, .. } => match teleop.as_mut() {
                Some(t) => {
                    let out = (t.desired, t.desired_velocity);
                    if !hold {
                        t.advance(now_s - *started_s, dt);
                    }
                    out
                }
                None => (Vector3::zeros(), Vector3::zeros()),
            },
            Operator::Master {
                scale,
                reference,
                desired,
            } => match master.filter(|m| m.clutch_engaged() && !hold) {
                Some(m) => {
                    let p = Vector3::from(m.position_m);
                    let (tip_ref, p_ref) = *reference.get_or_insert((*desired, p));
                    *desired = tip_ref + (p - p_ref) * *scale;
                    (*desired, Vector3::from(m.velocity_mps) * *scale)
                }
                None => {
                    // Clutch open or master stale: X_d stays, and re-engaging re-anchors.
                    *reference = None;
                    (*desired, Vector3::zeros())
                }
            },
        }
    }
}
