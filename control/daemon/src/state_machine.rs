//! Operating modes and the operator's commands: monitor → hands-on (gravity compensation,
//! 002 Fig. 6 step 1) → trocar registration → teleop → safe stop.
//!
//! | command | allowed from | result |
//! |---|---|---|
//! | `hands-on` | monitor, teleop, register-trocar (abort), safe-stop (clears the latch) | hands-on |
//! | `register-trocar` | hands-on | records shaft lines for `registration.duration_s`, solves, back to hands-on (`Completed` or `Rejected`) |
//! | `teleop` | monitor, hands-on, while the run's records are written (`log_write_failed` clear) | teleop with the configured controller |
//! | `stop` | any | safe-stop |
//!
//! Commands that need torque authority are rejected while the robot does not accept commands
//! (FRI monitor mode, drives off).

use nalgebra::Vector3;
use trocar_model::registration::{register_trocar, Registration, RegistrationConfig, RegistrationError, ShaftLine};
use trocar_shared::{CommandKind, Mode, ReplyResult};

/// Most shaft lines one registration records.
pub const MAX_SHAFT_LINES: usize = 1024;

/// Records shaft lines while the nurse pivots the tool, then solves.
pub struct Recorder {
    lines: Box<[ShaftLine]>,
    len: usize,
    period_s: f64,
    duration_s: f64,
    started_s: f64,
    next_s: f64,
    pub config: RegistrationConfig,
}

impl Recorder {
    pub fn new(config: RegistrationConfig, sample_hz: f64, duration_s: f64) -> Self {
        Self {
            lines: vec![
                ShaftLine {
                    point: Vector3::zeros(),
                    direction: Vector3::z()
                };
                MAX_SHAFT_LINES
            ]
            .into_boxed_slice(),
            len: 0,
            period_s: 1.0 / sample_hz,
            duration_s,
            started_s: 0.0,
            next_s: 0.0,
            config,
        }
    }

    pub fn start(&mut self, now_s: f64) {
        self.len = 0;
        self.started_s = now_s;
        self.next_s = now_s;
    }

    /// Record the shaft (flange → tip) if a sample is due; `Some(result)` when the recording time
    /// is over.
    pub fn step(
        &mut self,
        now_s: f64,
        flange: &Vector3<f64>,
        tip: &Vector3<f64>,
    ) -> Option<(usize, Result<Registration, RegistrationError>)> {
        if now_s >= self.next_s && self.len < self.lines.len() {
            self.lines[self.len] = ShaftLine {
                point: *flange,
                direction: tip - flange,
            };
            self.len += 1;
            self.next_s += self.period_s;
        }
        if now_s - self.started_s >= self.duration_s {
            let n = self.len;
            self.len = 0;
            return Some((n, register_trocar(&mut self.lines[..n], &self.config)));
        }
        None
    }
}

/// What a command asks the loop to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Decision {
    pub result: ReplyResult,
    /// Mode to enter (None: stay).
    pub enter: Option<Mode>,
}

/// The transition table above; `records_ok`: the run's log is being written.
pub fn decide(mode: Mode, command: CommandKind, commanding: bool, records_ok: bool) -> Decision {
    use Mode::*;
    let go = |m| Decision {
        result: ReplyResult::Accepted,
        enter: Some(m),
    };
    let no = Decision {
        result: ReplyResult::Rejected,
        enter: None,
    };
    match command {
        CommandKind::Stop => go(SafeStop),
        _ if !commanding => no,
        CommandKind::HandsOn if mode != HandsOn => go(HandsOn),
        CommandKind::RegisterTrocar if mode == HandsOn => go(RegisterTrocar),
        CommandKind::Teleop if matches!(mode, Monitor | HandsOn) && records_ok => go(Teleop),
        _ => no,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transitions_follow_the_table() {
        use CommandKind::*;
        assert_eq!(decide(Mode::Monitor, Teleop, true, true).enter, Some(Mode::Teleop));
        assert_eq!(decide(Mode::Monitor, Teleop, false, true).result, ReplyResult::Rejected);
        assert_eq!(
            decide(Mode::Monitor, RegisterTrocar, true, true).result,
            ReplyResult::Rejected
        );
        assert_eq!(
            decide(Mode::HandsOn, RegisterTrocar, true, true).enter,
            Some(Mode::RegisterTrocar)
        );
        assert_eq!(decide(Mode::SafeStop, Teleop, true, true).result, ReplyResult::Rejected);
        assert_eq!(decide(Mode::SafeStop, HandsOn, true, true).enter, Some(Mode::HandsOn));
        assert_eq!(decide(Mode::Teleop, Stop, false, true).enter, Some(Mode::SafeStop));
        // A failing log refuses teleop but nothing else (the arm keeps its mode).
        assert_eq!(decide(Mode::HandsOn, Teleop, true, false).result, ReplyResult::Rejected);
        assert_eq!(decide(Mode::Teleop, Stop, true, false).enter, Some(Mode::SafeStop));
        assert_eq!(decide(Mode::SafeStop, HandsOn, true, false).enter, Some(Mode::HandsOn));
    }
}
