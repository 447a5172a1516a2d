//! Run metrics (metrics.json) and the decimated time series (timeseries.csv).
//!
//! Per control cycle: tip tracking error ‖E_X‖ (001 eq. 25 / 002 eq. 16), RCM error d (001 eq. 26,
//! from the *true* trocar), wall force ‖F_e‖ (001 eq. 27), swivel ψ, commanded and motor torques
//! and the commanded torque rate; statistics RMSE / max / p95; safety events (counted, the run
//! goes on); torque chatter ([`Chatter`]). The JSON has a fixed field order and every float rounded to 9 significant digits,
//! so the same scenario and seed give the same bytes.

use super::world::Truth;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use trocar_controllers::interface::{Joints, SwivelBand};
use trocar_shared::serde_nan::nan_if_null;

/// Round to 9 significant digits (stable text across platforms); non-finite → NaN (JSON null).
pub fn round9(x: f64) -> f64 {
    if !x.is_finite() {
        return f64::NAN;
    }
    format!("{x:.8e}").parse().unwrap_or(f64::NAN)
}

/// RMSE, max, 95th percentile and mean of a magnitude over a run. In JSON a non-finite value
/// (a run that met a NaN) is `null` and reads back as NaN.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Stats {
    #[serde(deserialize_with = "nan_if_null")]
    pub rmse: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub max: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub p95: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub mean: f64,
}

impl Stats {
    /// Statistics of non-negative magnitudes (sorts a copy; not for the hot path).
    pub fn of(xs: &[f64]) -> Stats {
        if xs.is_empty() {
            return Stats {
                rmse: 0.0,
                max: 0.0,
                p95: 0.0,
                mean: 0.0,
            };
        }
        let n = xs.len() as f64;
        let rmse = (xs.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
        let mean = xs.iter().sum::<f64>() / n;
        let mut sorted = xs.to_vec();
        sorted.sort_by(f64::total_cmp);
        // Nearest-rank percentile.
        let rank = ((0.95 * n).ceil() as usize).clamp(1, sorted.len());
        Stats {
            rmse: round9(rmse),
            max: round9(*sorted.last().unwrap()),
            p95: round9(sorted[rank - 1]),
            mean: round9(mean),
        }
    }
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SwivelStats {
    pub min: f64,
    pub max: f64,
    pub range: f64,
    pub band_min: f64,
    pub band_max: f64,
    pub time_outside_band_s: f64,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TorqueStats {
    /// max |τ_cmd| per joint (controller output, FRI addJntTrq) (Nm).
    pub peak_cmd_nm: [f64; 7],
    /// max |τ_motor| per joint (τ_cmd + KRC compensation, before saturation) (Nm).
    pub peak_motor_nm: [f64; 7],
    /// max |Δτ_cmd / T_c| per joint (Nm/s).
    pub peak_cmd_rate_nm_s: [f64; 7],
    /// The chatter threshold [`CHATTER_STEP_NM`] (Nm per cycle).
    pub chatter_step_nm: f64,
    /// Cycles in which some joint chattered ([`Chatter`]), and per joint.
    pub chatter_cycles: u64,
    pub chatter_cycles_per_joint: [u64; 7],
}

/// The smallest commanded-torque increment (Nm per control cycle) that counts towards chatter:
/// far above what sensor noise through a controller's gains gives, far below the ±85 Nm per
/// cycle of a controller banging between limits.
pub const CHATTER_STEP_NM: f64 = 1.0;

/// Torque chatter (docs/simulator.md §8): joint i chatters in cycle k when its commanded-torque
/// increment reverses sign, `Δτ_k · Δτ_{k−1} < 0`, with both `|Δτ_k|` and `|Δτ_{k−1}|` at least
/// [`CHATTER_STEP_NM`]. A smooth command reverses only at its extrema, where its increments are
/// near zero; a bang-bang one reverses every cycle by its full swing.
#[derive(Clone, Debug, Default)]
pub struct Chatter {
    last: Option<Joints>,
    last_delta: Option<Joints>,
    /// Cycles in which any joint chattered.
    pub cycles: u64,
    pub per_joint: [u64; 7],
}

impl Chatter {
    /// Feed the command of the next cycle; true when some joint chattered in it.
    pub fn push(&mut self, tau_cmd: &Joints) -> bool {
        let delta = self.last.map(|last| tau_cmd - last);
        let mut any = false;
        if let (Some(d), Some(p)) = (delta, self.last_delta) {
            for i in 0..7 {
                if d[i] * p[i] < 0.0 && d[i].abs() >= CHATTER_STEP_NM && p[i].abs() >= CHATTER_STEP_NM {
                    self.per_joint[i] += 1;
                    any = true;
                }
            }
        }
        self.cycles += u64::from(any);
        self.last = Some(*tau_cmd);
        self.last_delta = delta;
        any
    }
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SafetyEvent {
    pub name: &'static str,
    /// Control cycles in which it held, and the first time (s; null if never).
    pub cycles: u64,
    pub first_time_s: Option<f64>,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Metrics {
    pub scenario: String,
    pub controller: String,
    pub seed: u64,
    pub duration_s: f64,
    pub control_hz: f64,
    pub physics_hz: f64,
    pub cycles: u64,
    pub tip_error_m: Stats,
    pub rcm_error_m: Stats,
    pub wall_force_n: Stats,
    pub hand_force_n: Stats,
    pub swivel_rad: SwivelStats,
    pub torque: TorqueStats,
    pub safety_events: Vec<SafetyEvent>,
}

impl Metrics {
    /// Cycles in which the safety event `name` held (0 for an unknown name).
    pub fn event_cycles(&self, name: &str) -> u64 {
        self.safety_events
            .iter()
            .find(|e| e.name == name)
            .map_or(0, |e| e.cycles)
    }

    /// `cycles` as a fraction of the run's control cycles.
    pub fn fraction(&self, cycles: u64) -> f64 {
        cycles as f64 / self.cycles.max(1) as f64
    }

    /// The JSON text written to metrics.json (pretty, fixed order, trailing newline).
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("metrics serialise");
        s.push('\n');
        s
    }
}

/// Thresholds that count safety events.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EventLimits {
    pub tip_error_m: f64,
    pub rcm_error_m: f64,
    pub wall_force_n: f64,
    pub velocity: Joints,
}

const EVENT_NAMES: [&str; 10] = [
    "torque_saturation",
    "joint_end_stop",
    "joint_velocity_limit",
    "tip_error_limit",
    "rcm_error_limit",
    "wall_force_limit",
    "swivel_outside_band",
    "tool_out_of_trocar",
    "non_finite_state",
    // The KRC's own torque-step supervision (axismaxdeltatrq, `krc.max_delta_torque_nm`):
    // on hardware it would refuse the command.
    "krc_torque_step",
];

/// What the plant and the KRC flagged during one control cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CycleFlags {
    /// A commanded torque was clipped at the effort limit.
    pub saturated: bool,
    /// A joint was beyond its end stop.
    pub end_stop: bool,
    /// The command stepped by more than the KRC's `axismaxdeltatrq` on some joint.
    pub krc_torque_step: bool,
}

/// One logged row (at the log rate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    pub truth: Truth,
    pub tau_cmd: Joints,
    pub tau_motor: Joints,
}

/// Collects per-cycle values (buffers allocate, outside the world step).
pub struct Recorder {
    limits: EventLimits,
    band: SwivelBand,
    control_dt: f64,
    tip: Vec<f64>,
    rcm: Vec<f64>,
    force: Vec<f64>,
    hand: Vec<f64>,
    swivel_min: f64,
    swivel_max: f64,
    outside: u64,
    peak_cmd: Joints,
    peak_motor: Joints,
    peak_rate: Joints,
    last_cmd: Option<Joints>,
    chatter: Chatter,
    events: [(u64, Option<f64>); EVENT_NAMES.len()],
    pub rows: Vec<Row>,
}

impl Recorder {
    pub fn new(limits: EventLimits, band: SwivelBand, control_dt: f64, cycles: usize, rows: usize) -> Self {
        Self {
            limits,
            band,
            control_dt,
            tip: Vec::with_capacity(cycles),
            rcm: Vec::with_capacity(cycles),
            force: Vec::with_capacity(cycles),
            hand: Vec::with_capacity(cycles),
            swivel_min: f64::INFINITY,
            swivel_max: f64::NEG_INFINITY,
            outside: 0,
            peak_cmd: Joints::zeros(),
            peak_motor: Joints::zeros(),
            peak_rate: Joints::zeros(),
            last_cmd: None,
            chatter: Chatter::default(),
            events: [(0, None); EVENT_NAMES.len()],
            rows: Vec::with_capacity(rows + 1),
        }
    }

    fn event(&mut self, k: usize, on: bool, t: f64) {
        if on {
            let e = &mut self.events[k];
            e.0 += 1;
            e.1.get_or_insert(t);
        }
    }

    /// Record one control cycle: the truth at its start, the torques applied during it and the
    /// plant's and the KRC's flags raised during it.
    pub fn record(&mut self, truth: &Truth, tau_cmd: &Joints, tau_motor: &Joints, flags: CycleFlags) {
        let CycleFlags {
            saturated,
            end_stop,
            krc_torque_step,
        } = flags;
        let t = truth.time;
        let wall = truth.wall_force.norm();
        self.tip.push(truth.tip_error);
        self.rcm.push(truth.rcm_error);
        self.force.push(wall);
        self.hand.push(truth.hand_force.norm());
        self.swivel_min = self.swivel_min.min(truth.swivel);
        self.swivel_max = self.swivel_max.max(truth.swivel);
        let outside = !self.band.contains(truth.swivel);
        if outside {
            self.outside += 1;
        }
        for i in 0..7 {
            self.peak_cmd[i] = self.peak_cmd[i].max(tau_cmd[i].abs());
            self.peak_motor[i] = self.peak_motor[i].max(tau_motor[i].abs());
            if let Some(last) = self.last_cmd {
                self.peak_rate[i] = self.peak_rate[i].max(((tau_cmd[i] - last[i]) / self.control_dt).abs());
            }
        }
        self.last_cmd = Some(*tau_cmd);
        self.chatter.push(tau_cmd);
        let over_velocity = (0..7).any(|i| truth.qd[i].abs() > self.limits.velocity[i]);
        let finite =
            truth.q.iter().chain(truth.qd.iter()).all(|x| x.is_finite()) && tau_cmd.iter().all(|x| x.is_finite());
        let l = self.limits;
        self.event(0, saturated, t);
        self.event(1, end_stop, t);
        self.event(2, over_velocity, t);
        self.event(3, truth.tip_error > l.tip_error_m, t);
        self.event(4, truth.rcm_error > l.rcm_error_m, t);
        self.event(5, wall > l.wall_force_n, t);
        self.event(6, outside, t);
        self.event(7, truth.out_of_trocar, t);
        self.event(8, !finite, t);
        self.event(9, krc_torque_step, t);
    }

    pub fn log_row(&mut self, truth: &Truth, tau_cmd: &Joints, tau_motor: &Joints) {
        self.rows.push(Row {
            truth: *truth,
            tau_cmd: *tau_cmd,
            tau_motor: *tau_motor,
        });
    }

    pub fn finish(&self, scenario: &str, controller: &str, seed: u64, control_hz: f64, physics_hz: f64) -> Metrics {
        let cycles = self.tip.len() as u64;
        let r7 = |v: &Joints| -> [f64; 7] { std::array::from_fn(|i| round9(v[i])) };
        let (lo, hi) = if cycles > 0 {
            (self.swivel_min, self.swivel_max)
        } else {
            (0.0, 0.0)
        };
        Metrics {
            scenario: scenario.to_string(),
            controller: controller.to_string(),
            seed,
            duration_s: round9(cycles as f64 * self.control_dt),
            control_hz,
            physics_hz,
            cycles,
            tip_error_m: Stats::of(&self.tip),
            rcm_error_m: Stats::of(&self.rcm),
            wall_force_n: Stats::of(&self.force),
            hand_force_n: Stats::of(&self.hand),
            swivel_rad: SwivelStats {
                min: round9(lo),
                max: round9(hi),
                range: round9(hi - lo),
                band_min: round9(self.band.min),
                band_max: round9(self.band.max),
                time_outside_band_s: round9(self.outside as f64 * self.control_dt),
            },
            torque: TorqueStats {
                peak_cmd_nm: r7(&self.peak_cmd),
                peak_motor_nm: r7(&self.peak_motor),
                peak_cmd_rate_nm_s: r7(&self.peak_rate),
                chatter_step_nm: CHATTER_STEP_NM,
                chatter_cycles: self.chatter.cycles,
                chatter_cycles_per_joint: self.chatter.per_joint,
            },
            safety_events: EVENT_NAMES
                .iter()
                .zip(self.events.iter())
                .map(|(name, (cycles, first))| SafetyEvent {
                    name,
                    cycles: *cycles,
                    first_time_s: first.map(round9),
                })
                .collect(),
        }
    }
}

/// The CSV text of the logged rows (fixed formatting).
pub fn timeseries_csv(rows: &[Row]) -> String {
    let mut s = String::with_capacity(rows.len() * 600 + 600);
    s.push_str(
        "t,tip_x,tip_y,tip_z,tip_d_x,tip_d_y,tip_d_z,trocar_x,trocar_y,trocar_z,tip_error,rcm_error,\
         wall_fx,wall_fy,wall_fz,wall_force,hand_force,tissue_force,swivel",
    );
    for i in 1..=7 {
        let _ = write!(s, ",q{i}");
    }
    for i in 1..=7 {
        let _ = write!(s, ",tau_cmd{i}");
    }
    for i in 1..=7 {
        let _ = write!(s, ",tau_motor{i}");
    }
    s.push('\n');
    for r in rows {
        let t = &r.truth;
        let _ = write!(s, "{:.4}", t.time);
        let mut put = |x: f64| {
            let _ = write!(s, ",{x:.7}");
        };
        for v in [&t.tip, &t.desired_tip, &t.trocar] {
            v.iter().for_each(|x| put(*x));
        }
        put(t.tip_error);
        put(t.rcm_error);
        t.wall_force.iter().for_each(|x| put(*x));
        put(t.wall_force.norm());
        put(t.hand_force.norm());
        put(t.tissue_force.norm());
        put(t.swivel);
        t.q.iter().for_each(|x| put(*x));
        r.tau_cmd.iter().for_each(|x| put(*x));
        r.tau_motor.iter().for_each(|x| put(*x));
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fraction of cycles a trace of A7 (joint 7) commands chatters.
    fn chatter_of(trace: impl Iterator<Item = f64>) -> (f64, Chatter) {
        let mut c = Chatter::default();
        let mut n = 0;
        for tau in trace {
            let mut t = Joints::zeros();
            t[6] = tau;
            c.push(&t);
            n += 1;
        }
        (c.cycles as f64 / n as f64, c)
    }

    #[test]
    fn bang_bang_torque_chatters_and_a_smooth_one_does_not() {
        // CCC on 002's tasks (issue 16): ±85 Nm on A7, reversing every cycle.
        let (bang, c) = chatter_of((0..1000).map(|k| if k % 2 == 0 { 85.0 } else { -85.0 }));
        assert!(bang > 0.99, "bang-bang scored {bang}");
        assert_eq!(c.per_joint[6], c.cycles);
        assert_eq!(c.per_joint[..6], [0; 6]);
        // Smooth but fast and large: a 5 Hz, 85 Nm sine (increments up to 2.7 Nm per cycle)
        // with ±0.2 Nm of deterministic noise on top. It reverses only at its extrema.
        let mut lcg = 12345u64;
        let (smooth, _) = chatter_of((0..1000).map(|k| {
            lcg = lcg.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let noise = 0.4 * ((lcg >> 11) as f64 / (1u64 << 53) as f64 - 0.5);
            85.0 * (std::f64::consts::TAU * 5.0 * k as f64 * 1e-3).sin() + noise
        }));
        assert_eq!(smooth, 0.0);
        // A single large step is not chatter either.
        let (step, _) = chatter_of((0..1000).map(|k| if k < 500 { 0.0 } else { 85.0 }));
        assert_eq!(step, 0.0);
    }

    #[test]
    fn chatter_counts_only_the_cycles_that_chatter() {
        // 100 chattering cycles in 1000, the rest constant: ≈ 10 %.
        let (f, c) = chatter_of((0..1000).map(|k| {
            if (400..500).contains(&k) && k % 2 == 0 {
                10.0
            } else {
                0.0
            }
        }));
        assert!((0.09..=0.1).contains(&f), "{f}");
        assert_eq!(c.per_joint[6], c.cycles);
        // Reversals below the threshold do not count.
        let small = CHATTER_STEP_NM * 0.9;
        let (f, _) = chatter_of((0..1000).map(|k| if k % 2 == 0 { small / 2.0 } else { -small / 2.0 }));
        assert_eq!(f, 0.0);
    }
}
