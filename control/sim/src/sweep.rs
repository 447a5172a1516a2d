//! Robustness sweep, the simulator's half: the divergence rule, randomised situations drawn from
//! documented ranges, one run's summary, and the per-controller distributions (docs/simulator.md
//! §Robustness sweep). Parallelism, progress, files and plots are the CLI's
//! (`trocar-control sweep`).
//!
//! Every situation is drawn from its own seed, `situation_seed(sweep_seed, index)`, so situation
//! `i` is the same whether a sweep has 10 runs or 10 000 and wherever it runs (a distributed
//! plan gives the same `sweep.json` as a local run).

use super::metrics::{round9, Metrics};
use super::runner::run_with_controller;
use super::scenario::{DirectionSpec, Envelope, PushSpec, Scenario, DEFAULT_Q0};
use super::RunOptions;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use trocar_shared::FieldError;

/// A run diverged (issue 16): tip error max > 25 mm, wall force max > 30 N, any joint end stop,
/// torque saturation in more than 1 % of the cycles, or a non-finite state.
pub const DIVERGENCE_TIP_ERROR_M: f64 = 0.025;
pub const DIVERGENCE_WALL_FORCE_N: f64 = 30.0;
pub const DIVERGENCE_SATURATION_FRACTION: f64 = 0.01;

/// Why a run counts as divergent (empty: it did not diverge).
pub fn divergence(m: &Metrics) -> Vec<&'static str> {
    let cycles = |name: &str| m.event_cycles(name);
    let mut why = Vec::new();
    // NaN maxima (a non-finite run) count too.
    let over = |x: f64, limit: f64| x.is_nan() || x > limit;
    if over(m.tip_error_m.max, DIVERGENCE_TIP_ERROR_M) {
        why.push("tip_error");
    }
    if over(m.wall_force_n.max, DIVERGENCE_WALL_FORCE_N) {
        why.push("wall_force");
    }
    if cycles("joint_end_stop") > 0 {
        why.push("end_stop");
    }
    if m.fraction(cycles("torque_saturation")) > DIVERGENCE_SATURATION_FRACTION {
        why.push("torque_saturation");
    }
    if cycles("non_finite_state") > 0 {
        why.push("non_finite");
    }
    why
}

/// The ranges situations are drawn from (uniform unless said otherwise).
pub mod ranges {
    /// Start pose: each joint of the default q0 moved by up to ± this (rad).
    pub const Q0_OFFSET_RAD: f64 = 0.1;
    /// Task paths (002's three curves, or holding still) and their scale on 15 × 8 cm.
    pub const PATHS: [&str; 4] = ["fixed", "half_ellipse", "sine", "triangle"];
    pub const PATH_SCALE: (f64, f64) = (0.3, 1.0);
    /// Seconds per pass of a curve.
    pub const PATH_PERIOD_S: (f64, f64) = (6.0, 12.0);
    /// Breathing: profile Lujan (exponent 1–3) or sine; peak-to-peak excursion, period (12–20 / min).
    pub const BREATHING_AMPLITUDE_M: (f64, f64) = (0.0, 0.015);
    pub const BREATHING_PERIOD_S: (f64, f64) = (3.0, 5.0);
    /// Payload error (kg at the payload point) and per-link mass error (scale).
    pub const PAYLOAD_KG: (f64, f64) = (0.0, 0.3);
    pub const MASS_SCALE: (f64, f64) = (0.9, 1.1);
    /// Nurse push: peak force, start, ramp, hold; direction swivel± or horizontal at a random angle.
    pub const NURSE_FORCE_N: (f64, f64) = (0.0, 25.0);
    pub const NURSE_START_S: (f64, f64) = (1.0, 5.0);
    pub const NURSE_RAMP_S: (f64, f64) = (0.5, 1.5);
    pub const NURSE_HOLD_S: (f64, f64) = (0.5, 2.0);
    /// Extra command delay on top of the hardware's next cycle (cycles, inclusive).
    pub const EXTRA_DELAY_CYCLES: (usize, usize) = (0, 2);
    /// Probability that the hardware envelope is on.
    pub const ENVELOPE_PROBABILITY: f64 = 0.25;
    /// Run length (s).
    pub const DURATION_S: f64 = 8.0;
}

/// The seed of situation `index` of a sweep seeded `seed` (SplitMix64 of both).
pub fn situation_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed
        ^ index
            .wrapping_mul(0x9e37_79b9_7f4a_7c15)
            .wrapping_add(0x632b_e59b_d9b4_e019);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// One randomised situation (what the sweep varies; everything else is the base scenario's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Situation {
    pub index: u64,
    pub seed: u64,
    pub q0: [f64; 7],
    pub path: String,
    pub path_scale: f64,
    pub path_period_s: f64,
    pub breathing_profile: String,
    pub breathing_amplitude_m: f64,
    pub breathing_period_s: f64,
    pub breathing_exponent: u32,
    pub payload_kg: f64,
    pub mass_scale: [f64; 7],
    pub nurse_force_n: f64,
    /// `swivel+`, `swivel-`, or a horizontal base-frame angle (rad) as `angle:<rad>`.
    pub nurse_direction: String,
    pub nurse_start_s: f64,
    pub nurse_ramp_s: f64,
    pub nurse_hold_s: f64,
    pub extra_delay_cycles: usize,
    pub envelope: bool,
}

fn uniform(rng: &mut ChaCha8Rng, (lo, hi): (f64, f64)) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

impl Situation {
    /// Situation `index` of the sweep seeded `seed`.
    pub fn draw(seed: u64, index: u64) -> Self {
        use ranges::*;
        let s = situation_seed(seed, index);
        let mut rng = ChaCha8Rng::seed_from_u64(s);
        let q0 = std::array::from_fn(|i| DEFAULT_Q0[i] + uniform(&mut rng, (-Q0_OFFSET_RAD, Q0_OFFSET_RAD)));
        let path = PATHS[rng.random_range(0..PATHS.len())].to_string();
        let path_scale = uniform(&mut rng, PATH_SCALE);
        let path_period_s = uniform(&mut rng, PATH_PERIOD_S);
        let breathing_profile = if rng.random::<f64>() < 0.75 { "lujan" } else { "sine" }.to_string();
        let breathing_amplitude_m = uniform(&mut rng, BREATHING_AMPLITUDE_M);
        let breathing_period_s = uniform(&mut rng, BREATHING_PERIOD_S);
        let breathing_exponent = rng.random_range(1..=3);
        let payload_kg = uniform(&mut rng, PAYLOAD_KG);
        let mass_scale = std::array::from_fn(|_| uniform(&mut rng, MASS_SCALE));
        let nurse_force_n = uniform(&mut rng, NURSE_FORCE_N);
        let nurse_direction = match rng.random_range(0..3) {
            0 => "swivel+".to_string(),
            1 => "swivel-".to_string(),
            _ => format!("angle:{:.6}", uniform(&mut rng, (0.0, std::f64::consts::TAU))),
        };
        let nurse_start_s = uniform(&mut rng, NURSE_START_S);
        let nurse_ramp_s = uniform(&mut rng, NURSE_RAMP_S);
        let nurse_hold_s = uniform(&mut rng, NURSE_HOLD_S);
        let extra_delay_cycles = rng.random_range(EXTRA_DELAY_CYCLES.0..=EXTRA_DELAY_CYCLES.1);
        let envelope = rng.random::<f64>() < ENVELOPE_PROBABILITY;
        Self {
            index,
            seed: s,
            q0,
            path,
            path_scale,
            path_period_s,
            breathing_profile,
            breathing_amplitude_m,
            breathing_period_s,
            breathing_exponent,
            payload_kg,
            mass_scale,
            nurse_force_n,
            nurse_direction,
            nurse_start_s,
            nurse_ramp_s,
            nurse_hold_s,
            extra_delay_cycles,
            envelope,
        }
    }

    /// The base scenario with this situation applied (validated like a file).
    pub fn scenario(&self, base: &Scenario) -> Result<Scenario, FieldError> {
        let mut spec = base.spec.clone();
        spec.name = format!("{}#{}", base.spec.name, self.index);
        spec.seed = self.seed;
        spec.duration_s = ranges::DURATION_S;
        spec.envelope = if self.envelope {
            Envelope::Hardware
        } else {
            Envelope::None
        };
        spec.robot.q0 = self.q0;
        spec.robot.payload_kg = self.payload_kg;
        spec.robot.mass_scale = self.mass_scale;
        spec.krc.command_delay_cycles = 1 + self.extra_delay_cycles;
        let r = &mut spec.reference;
        r.path = self.path.clone();
        r.scale = self.path_scale;
        r.period_s = self.path_period_s;
        let b = &mut spec.breathing;
        b.profile = self.breathing_profile.clone();
        b.amplitude_m = self.breathing_amplitude_m;
        b.period_s = self.breathing_period_s;
        b.frequency_hz = 1.0 / self.breathing_period_s;
        b.exponent = self.breathing_exponent;
        let direction = match self.nurse_direction.strip_prefix("angle:") {
            Some(a) => {
                let a: f64 = a.parse().unwrap_or(0.0);
                DirectionSpec::Vector([a.cos(), a.sin(), 0.0])
            }
            None => DirectionSpec::Named(self.nurse_direction.clone()),
        };
        spec.nurse = vec![PushSpec {
            start_s: self.nurse_start_s,
            ramp_s: self.nurse_ramp_s,
            hold_s: self.nurse_hold_s,
            release_s: self.nurse_ramp_s,
            force_n: self.nurse_force_n,
            direction,
        }];
        Scenario::from_spec(spec, base.source.clone(), &base.base_dir)
    }
}

/// A controller with its gains (TOML for `[controller.gains]`, "" = its defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GainSet {
    pub label: String,
    pub name: String,
    pub gains: String,
}

impl GainSet {
    pub fn defaults(name: &str) -> Self {
        Self {
            label: name.to_string(),
            name: name.to_string(),
            gains: String::new(),
        }
    }
}

/// One run of a sweep (floats rounded to 9 significant digits).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub controller: String,
    pub situation: u64,
    pub tip_error_max_m: f64,
    pub tip_error_rmse_m: f64,
    pub rcm_error_max_m: f64,
    pub rcm_error_rmse_m: f64,
    pub wall_force_max_n: f64,
    pub swivel_outside_band_s: f64,
    pub end_stop_cycles: u64,
    pub saturation_cycles: u64,
    /// Cycles in which some joint's commanded torque chattered (`metrics::Chatter`).
    pub chatter_cycles: u64,
    pub cycles: u64,
    pub divergence: Vec<String>,
}

/// A non-finite metric (a run that blew up) as a finite, obviously huge number, so `sweep.json`
/// stays plain JSON numbers and a merge reads it back.
pub const NON_FINITE: f64 = 1e300;

fn finite(x: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        NON_FINITE
    }
}

impl RunSummary {
    pub fn of(controller: &str, situation: u64, m: &Metrics) -> Self {
        let cycles = |name: &str| m.event_cycles(name);
        Self {
            controller: controller.to_string(),
            situation,
            tip_error_max_m: finite(m.tip_error_m.max),
            tip_error_rmse_m: finite(m.tip_error_m.rmse),
            rcm_error_max_m: finite(m.rcm_error_m.max),
            rcm_error_rmse_m: finite(m.rcm_error_m.rmse),
            wall_force_max_n: finite(m.wall_force_n.max),
            swivel_outside_band_s: finite(m.swivel_rad.time_outside_band_s),
            end_stop_cycles: cycles("joint_end_stop"),
            saturation_cycles: cycles("torque_saturation"),
            chatter_cycles: m.torque.chatter_cycles,
            cycles: m.cycles,
            divergence: divergence(m).into_iter().map(String::from).collect(),
        }
    }
}

/// Run `gains` in situation `situation` of the sweep on `base`. An error names the situation
/// (`situation[7].robot.q0: …`) or the gain set (`<label>.gains.kp: …`).
pub fn run_situation(base: &Scenario, gains: &GainSet, situation: &Situation) -> Result<RunSummary, FieldError> {
    let in_situation = |e: FieldError| e.under(&format!("situation[{}]", situation.index));
    let scenario = situation.scenario(base).map_err(in_situation)?;
    let table: Option<toml::Table> = if gains.gains.trim().is_empty() {
        None
    } else {
        Some(gains.gains.parse().map_err(|e: toml::de::Error| {
            FieldError::from_toml(&gains.gains, &e)
                .under("gains")
                .under(&gains.label)
        })?)
    };
    let mut controller = trocar_controllers::registry::build(&gains.name, table.as_ref(), scenario.nominal.clone())
        .map_err(|e| FieldError::new(e.field(), e.rule()).under(&gains.label))?;
    let run = run_with_controller(&scenario, controller.as_mut(), &RunOptions::default()).map_err(in_situation)?;
    Ok(RunSummary::of(&gains.label, situation.index, &run.metrics))
}

/// p50 / p95 / max (nearest rank) of a metric over a controller's runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Distribution {
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
}

impl Distribution {
    pub fn of(values: &[f64]) -> Self {
        let mut v: Vec<f64> = values.to_vec();
        v.sort_by(f64::total_cmp);
        let rank = |p: f64| -> f64 {
            if v.is_empty() {
                return 0.0;
            }
            let r = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
            round9(v[r - 1])
        };
        Self {
            p50: rank(0.5),
            p95: rank(0.95),
            max: rank(1.0),
        }
    }
}

/// One controller's results over the sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerSummary {
    pub controller: String,
    pub runs: usize,
    pub divergent: usize,
    /// Divergent runs by reason (a run may have several).
    pub divergent_tip_error: usize,
    pub divergent_wall_force: usize,
    pub divergent_end_stop: usize,
    pub divergent_torque_saturation: usize,
    pub divergent_non_finite: usize,
    pub tip_error_max_m: Distribution,
    pub tip_error_rmse_m: Distribution,
    pub rcm_error_max_m: Distribution,
    pub rcm_error_rmse_m: Distribution,
    pub wall_force_max_n: Distribution,
    pub swivel_outside_band_s: Distribution,
    /// Fraction of a run's cycles that chattered.
    pub chatter_fraction: Distribution,
}

/// `sweep.json`: the sweep's parameters, each controller's distributions, every run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepReport {
    pub seed: u64,
    pub runs: u64,
    pub base_scenario: String,
    pub controllers: Vec<ControllerSummary>,
    pub results: Vec<RunSummary>,
}

impl SweepReport {
    /// Fold run summaries (any order) into the report: sorted by controller order, then situation.
    pub fn fold(seed: u64, runs: u64, base_scenario: &str, gains: &[GainSet], mut results: Vec<RunSummary>) -> Self {
        let order = |label: &str| gains.iter().position(|g| g.label == label).unwrap_or(usize::MAX);
        results.sort_by_key(|r| (order(&r.controller), r.situation));
        let controllers = gains
            .iter()
            .map(|g| {
                let mine: Vec<&RunSummary> = results.iter().filter(|r| r.controller == g.label).collect();
                let dist = |f: fn(&RunSummary) -> f64| Distribution::of(&mine.iter().map(|r| f(r)).collect::<Vec<_>>());
                let count = |why: &str| mine.iter().filter(|r| r.divergence.iter().any(|d| d == why)).count();
                ControllerSummary {
                    controller: g.label.clone(),
                    runs: mine.len(),
                    divergent: mine.iter().filter(|r| !r.divergence.is_empty()).count(),
                    divergent_tip_error: count("tip_error"),
                    divergent_wall_force: count("wall_force"),
                    divergent_end_stop: count("end_stop"),
                    divergent_torque_saturation: count("torque_saturation"),
                    divergent_non_finite: count("non_finite"),
                    tip_error_max_m: dist(|r| r.tip_error_max_m),
                    tip_error_rmse_m: dist(|r| r.tip_error_rmse_m),
                    rcm_error_max_m: dist(|r| r.rcm_error_max_m),
                    rcm_error_rmse_m: dist(|r| r.rcm_error_rmse_m),
                    wall_force_max_n: dist(|r| r.wall_force_max_n),
                    swivel_outside_band_s: dist(|r| r.swivel_outside_band_s),
                    chatter_fraction: dist(|r| r.chatter_cycles as f64 / r.cycles.max(1) as f64),
                }
            })
            .collect();
        Self {
            seed,
            runs,
            base_scenario: base_scenario.to_string(),
            controllers,
            results,
        }
    }

    /// The JSON text of `sweep.json` (pretty, fixed order, trailing newline; non-finite → null).
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("sweep serialises");
        s.push('\n');
        s
    }
}
