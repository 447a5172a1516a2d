//! Valid, deterministic example messages for tests, the probe, the benchmark and the fuzz
//! seeds. `example(n)` differs in every field for different `n`, so a round trip that mixed up
//! or dropped a field fails an equality test.

use crate::messages::*;

/// A message with a deterministic valid example.
pub trait Example: Message {
    /// A valid message (header unset: the publisher stamps it) that depends on `n`.
    fn example(n: u64) -> Self;
}

/// A small value in `-0.5..0.5` that differs per `n` and per `salt`.
fn wobble(n: u64, salt: u64) -> f64 {
    let x = n
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(salt.wrapping_mul(1_442_695_040_888_963_407));
    ((x >> 11) as f64 / (1u64 << 53) as f64) - 0.5
}

fn vec3(n: u64, salt: u64, scale: f64) -> [f64; 3] {
    [
        scale * wobble(n, salt),
        scale * wobble(n, salt + 1),
        scale * wobble(n, salt + 2),
    ]
}

fn pick<E: Copy>(all: &[E], n: u64) -> E {
    all[(n % all.len() as u64) as usize]
}

impl Example for TrocarEstimate {
    fn example(n: u64) -> Self {
        TrocarEstimate {
            header: Header::default(),
            capture_ns: 1_000 + n,
            frame_seq: n,
            position_m: vec3(n, 1, 1.0),
            velocity_mps: vec3(n, 4, 0.1),
            position_std_m: vec3(n, 7, 0.001).map(f64::abs),
            reprojection_error_px: 0.3 + wobble(n, 10).abs(),
            markers_used: (n % 24) as u32 + 1,
            status: pick(EstimateStatus::ALL, n).code(),
            breathing: if n.is_multiple_of(2) {
                crate::messages::BreathingModel::default()
            } else {
                let mut m = crate::messages::BreathingModel {
                    kind: crate::respiration::MODEL_PERIODIC,
                    harmonics: 2,
                    omega_rad_s: 1.5 + 0.1 * wobble(n, 11),
                    mean_m: vec3(n, 1, 1.0),
                    drift_mps: vec3(n, 12, 0.001),
                    std_m: 1e-4,
                    std_growth_mps: 1e-3,
                    ..Default::default()
                };
                m.cos_m[0] = vec3(n, 13, 0.004);
                m.sin_m[1] = vec3(n, 14, 0.001);
                m
            },
            clock: pick(CaptureClock::ALL, n).code(),
            // One host carries no offset (validated); another any signed offset.
            clock_offset_ns: if n.is_multiple_of(3) {
                0
            } else {
                (wobble(n, 15) * 1e11) as i64
            },
            clock_bound_ns: if n.is_multiple_of(3) { 0 } else { 1_000 + n % 100_000 },
        }
    }
}

impl Example for TaskPath {
    fn example(n: u64) -> Self {
        let count = (n % MAX_PATH_POINTS as u64) as usize + 1;
        let mut points = [[0.0; 3]; MAX_PATH_POINTS];
        for (i, p) in points.iter_mut().take(count).enumerate() {
            *p = vec3(n + i as u64, 20, 0.3);
        }
        TaskPath::new((n % 1000) as u32, pick(PathKind::ALL, n), 1_000 + n, &points[..count])
    }
}

impl Example for ControlTelemetry {
    fn example(n: u64) -> Self {
        ControlTelemetry {
            header: Header::default(),
            tip_actual_m: vec3(n, 30, 1.0),
            tip_desired_m: vec3(n, 33, 1.0),
            trocar_used_m: vec3(n, 36, 1.0),
            rcm_error_m: wobble(n, 39).abs() * 0.01,
            swivel_angle_rad: wobble(n, 40) * 3.0,
            controller: pick(ControllerKind::ALL, n).code(),
            safety: pick(SafetyState::ALL, n).code(),
            mode: pick(Mode::ALL, n).code(),
            reserved: 0,
            timing: TimingStats {
                ticks: n,
                last_tick_ns: 100 + n % 50,
                max_tick_ns: 200,
                max_wakeup_jitter_ns: 3 * n,
                missed_deadlines: n / 1000,
            },
        }
    }
}

impl Example for MasterState {
    fn example(n: u64) -> Self {
        MasterState {
            header: Header::default(),
            position_m: vec3(n, 50, 0.4),
            velocity_mps: vec3(n, 53, 0.5),
            clutch: (n % 2) as u32,
            buttons: (n % 256) as u32,
        }
    }
}

impl Example for Command {
    fn example(n: u64) -> Self {
        Command::new(n + 1, pick(CommandKind::ALL, n), pick(ControllerKind::ALL, n / 4))
    }
}

impl Example for ClockProbe {
    fn example(_n: u64) -> Self {
        ClockProbe::default()
    }
}

impl Example for ClockReply {
    fn example(n: u64) -> Self {
        // The publisher stamps t₃ at send, after this arrival (and past any example stamp).
        ClockReply {
            header: Header::default(),
            probe_stamp_ns: 1_000 + n,
            probe_arrival_ns: 1 + n % 1_000,
        }
    }
}

impl Example for Reply {
    fn example(n: u64) -> Self {
        let command = Command::example(n);
        Reply::to(&command, pick(ReplyResult::ALL, n), pick(Mode::ALL, n / 3))
    }
}

/// Run `$body` with `$T` bound to the message type of the runtime [`MessageKind`] `$kind`.
///
/// ```
/// use trocar_shared::{with_message_type, MessageKind, messages::encoded_len};
/// let len = with_message_type!(MessageKind::Reply, T => encoded_len::<T>());
/// assert_eq!(len, 40);
/// ```
#[macro_export]
macro_rules! with_message_type {
    ($kind:expr, $T:ident => $body:expr) => {
        match $kind {
            $crate::MessageKind::TrocarEstimate => {
                type $T = $crate::TrocarEstimate;
                $body
            }
            $crate::MessageKind::TaskPath => {
                type $T = $crate::TaskPath;
                $body
            }
            $crate::MessageKind::ControlTelemetry => {
                type $T = $crate::ControlTelemetry;
                $body
            }
            $crate::MessageKind::MasterState => {
                type $T = $crate::MasterState;
                $body
            }
            $crate::MessageKind::Command => {
                type $T = $crate::Command;
                $body
            }
            $crate::MessageKind::Reply => {
                type $T = $crate::Reply;
                $body
            }
            $crate::MessageKind::ClockProbe => {
                type $T = $crate::ClockProbe;
                $body
            }
            $crate::MessageKind::ClockReply => {
                type $T = $crate::ClockReply;
                $body
            }
        }
    };
}
