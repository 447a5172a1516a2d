//! The Breathing issue's measurement: the trocar the daemon uses against the true trocar at the
//! tick, with vision's respiratory model and with the constant-velocity model side by side on
//! the same inputs — the daemon's own [`TrocarTracker`] run twice, once per [`Prediction`].
//!
//! * [`RunReplay`]: on a pipeline run's recorded inputs (`daemon/inputs.bin`: every
//!   `TrocarEstimate` as it arrived, each tick's clock) against sim-robot's `truth.csv`, over
//!   the teleop window. One run, real rendered images, real transport.
//! * [`simulate`]: the same comparison on a synthetic measurement stream (truth + noise at the
//!   camera rate, vision's filter and predictor, a publish latency), for the irregular profiles
//!   of [`trocar_shared::respiration::Waveform`] that the pipeline's scenario cannot yet select.

use crate::report::{truth_trocar_at, TruthRow};
use anyhow::{Context, Result};
use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use serde::Serialize;
use std::path::Path;
use trocar_daemon::metrics::RunMetrics;
use trocar_daemon::trocar::{Prediction, TrocarCandidate, TrocarGateConfig, TrocarTracker};
use trocar_shared::respiration::{BreathShape, Waveform};
use trocar_shared::{EstimateStatus, Message, TrocarEstimate};
use trocar_sim::metrics::Stats;
use trocar_vision::filter::FilterConfig;
use trocar_vision::motion::TrocarMotion;

/// Errors of the two predictions over the same ticks (mm), and how often the model was used.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    pub ticks: usize,
    pub model_mm: Stats,
    pub constant_velocity_mm: Stats,
    /// Fraction of the ticks predicted with the respiratory model (the rest fell back).
    pub model_share: f64,
    /// The model's error at every scored tick, in time order: (tick time ns, error mm); for
    /// [`Comparison::worst_excursions`], not written to summary.json.
    #[serde(skip)]
    pub model_errors: Vec<(u64, f64)>,
}

impl Comparison {
    /// "respiratory model RMS / p95 / max mm, constant velocity RMS / p95 / max mm", for the
    /// demo's summary line and its report.
    pub fn side_by_side_mm(&self) -> String {
        let three = |s: &Stats| format!("{:.3} / {:.3} / {:.3}", s.rmse, s.p95, s.max);
        format!(
            "respiratory model {} mm, constant velocity {} mm",
            three(&self.model_mm),
            three(&self.constant_velocity_mm)
        )
    }

    /// The model's worst moments, worst first: the worst tick of each excursion, where ticks
    /// closer than `separation_ns` to a worse listed one belong to its excursion; at most `n`.
    pub fn worst_excursions(&self, separation_ns: u64, n: usize) -> Vec<(u64, f64)> {
        let mut by_error = self.model_errors.clone();
        by_error.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut listed: Vec<(u64, f64)> = Vec::new();
        for (t, e) in by_error {
            if listed.len() == n {
                break;
            }
            if listed.iter().all(|&(l, _)| t.abs_diff(l) >= separation_ns) {
                listed.push((t, e));
            }
        }
        listed
    }
}

/// Runs both trackers over `(now_ns, arrival)` ticks, scoring ticks where `truth` is known
/// and `score` holds.
fn compare(
    ticks: impl Iterator<Item = (u64, Option<TrocarCandidate>)>,
    truth: impl Fn(u64) -> Option<Vector3<f64>>,
    score: impl Fn(u64) -> bool,
    max_age_ms: f64,
) -> Comparison {
    let gate = TrocarGateConfig::default();
    let mut model = TrocarTracker::new(max_age_ms, 500.0, true, gate).with_prediction(Prediction::Breathing);
    let mut cv = TrocarTracker::new(max_age_ms, 500.0, true, gate).with_prediction(Prediction::ConstantVelocity);
    let (mut em, mut ec, mut at) = (Vec::new(), Vec::new(), Vec::new());
    let mut seeded = false;
    let mut on_model = 0u64;
    for (now, c) in ticks {
        if !seeded {
            if let Some(c) = c {
                model.seed(c.position, c.stamp_ns - 1);
                cv.seed(c.position, c.stamp_ns - 1);
                seeded = true;
            }
        }
        let before = model.model_ticks;
        let um = model.update(c, now);
        let uc = cv.update(c, now);
        if !score(now) {
            continue;
        }
        if let Some(t) = truth(now) {
            em.push((um.position - t).norm() * 1e3);
            at.push(now);
            ec.push((uc.position - t).norm() * 1e3);
            on_model += model.model_ticks - before;
        }
    }
    Comparison {
        model_errors: at.into_iter().zip(em.iter().copied()).collect(),
        ticks: em.len(),
        model_share: on_model as f64 / em.len().max(1) as f64,
        model_mm: Stats::of(&em),
        constant_velocity_mm: Stats::of(&ec),
    }
}

/// A finished run's recorded daemon inputs (`daemon/inputs.bin`), its teleop window and the
/// daemon's estimate age limit, read once and scored on any subset of the teleop ticks.
pub struct RunReplay {
    pub records: Vec<trocar_daemon::tick_io::ReplayRecord>,
    teleop_ns: [u64; 2],
    max_age_ms: f64,
}

impl RunReplay {
    /// Reads the daemon folder of a finished run.
    pub fn read(daemon: &Path) -> Result<Self> {
        let metrics = RunMetrics::read(&daemon.join("metrics.json"))?;
        let teleop_ns = metrics.teleop.mono_ns.context("the run has no teleop window")?;
        let records = trocar_daemon::replay::read_replay_log(&daemon.join(trocar_daemon::replay::REPLAY_FILE))?;
        let config = trocar_daemon::DaemonConfig::load(&daemon.join("config.toml"))?;
        Ok(RunReplay {
            records,
            teleop_ns,
            max_age_ms: config.trocar.max_age_ms,
        })
    }

    /// The side-by-side comparison over the teleop window.
    pub fn side_by_side(&self, truth: &[TruthRow]) -> Comparison {
        self.side_by_side_where(truth, |_| true)
    }

    /// [`RunReplay::side_by_side`] on the teleop ticks where no hand pushes the arm (the true
    /// hand force is zero in the truth row after the tick): the breathing alone, without the
    /// nurse's push, which moves the wall off any breathing model.
    pub fn side_by_side_without_push(&self, truth: &[TruthRow]) -> Comparison {
        self.side_by_side_where(truth, |t| {
            truth
                .get(truth.partition_point(|r| r.mono_ns <= t))
                .is_some_and(|r| r.hand_force_n == 0.0)
        })
    }

    /// Scores only the teleop ticks `keep` accepts.
    fn side_by_side_where(&self, truth: &[TruthRow], keep: impl Fn(u64) -> bool) -> Comparison {
        let [a, b] = self.teleop_ns;
        let ticks = self.records.iter().map(|r| {
            let c = r
                .input
                .arrivals
                .trocar
                .map(|s| TrocarCandidate::from_estimate(&s.value, s.arrival_ns));
            (r.input.now_ns, c)
        });
        compare(
            ticks,
            |t| truth_trocar_at(truth, t).map(Vector3::from),
            |t| t >= a && t <= b && keep(t),
            self.max_age_ms,
        )
    }
}

/// A breathing profile of the offline comparison.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Profile {
    pub name: &'static str,
    /// Nominal peak-to-peak excursion along base z, m.
    pub amplitude_m: f64,
    pub waveform: Waveform,
}

/// The profiles of docs/pipeline.md, "Breathing prediction": the demo's regular Lujan breath
/// and four that are not a sine (ranges: docs/vision.md, "Breathing that is not a sine").
pub fn profiles() -> Vec<Profile> {
    let lujan = Waveform {
        period_s: 4.0,
        shape: BreathShape::Lujan { n: 3 },
        ..Waveform::default()
    };
    vec![
        Profile {
            name: "lujan (regular, 10 mm, 4 s, n = 3)",
            amplitude_m: 0.010,
            waveform: lujan,
        },
        Profile {
            name: "ventilated (volume control, 5 s, I:E 1:2, square flow)",
            amplitude_m: 0.010,
            waveform: Waveform {
                period_s: 5.0,
                period_cv: 0.01,
                amplitude_cv: 0.02,
                shape: BreathShape::Ventilator {
                    ie_ratio: 2.0,
                    tau_fraction: 0.06,
                },
                seed: 3,
                ..Waveform::default()
            },
        },
        Profile {
            name: "free breathing (period CV 15 %, amplitude CV 15 %, sighs, drift)",
            amplitude_m: 0.010,
            waveform: Waveform {
                period_s: 4.0,
                period_cv: 0.15,
                amplitude_cv: 0.15,
                sigh_every: 10,
                sigh_gain: 1.8,
                drift: 0.1,
                drift_period_s: 45.0,
                seed: 5,
                ..lujan
            },
        },
        Profile {
            name: "free breathing, period CV 25 %",
            amplitude_m: 0.010,
            waveform: Waveform {
                period_s: 4.0,
                period_cv: 0.25,
                amplitude_cv: 0.2,
                seed: 9,
                ..lujan
            },
        },
        Profile {
            name: "lujan with a 10 s breath hold at 40 s",
            amplitude_m: 0.010,
            waveform: Waveform {
                hold_start_s: 40.0,
                hold_s: 10.0,
                seed: 1,
                ..lujan
            },
        },
    ]
}

/// The synthetic measurement stream of [`simulate`].
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Stream {
    pub duration_s: f64,
    pub fps: f64,
    /// Measurement noise per base axis (1 σ), m, and the σ vision's pose claims for it: the
    /// demo's refined pose, measured against its truth (docs/vision.md, "Measurement noise
    /// matched to the innovations"): 0.21 mm along the camera's depth (≈ base z), claimed 0.052.
    pub noise_m: [f64; 3],
    pub claimed_m: [f64; 3],
    /// Capture → publish, ms (vision's processing; 18 ms p50 in the demo).
    pub latency_ms: f64,
    /// Ticks before this are not scored (start-up; the model needs `min_span_s`), s.
    pub score_from_s: f64,
    pub seed: u64,
}

impl Default for Stream {
    fn default() -> Self {
        Stream {
            duration_s: 90.0,
            fps: 30.0,
            noise_m: [0.8e-5, 2.7e-5, 2.1e-4],
            claimed_m: [0.95e-5, 0.57e-5, 5.2e-5],
            latency_ms: 20.0,
            score_from_s: 10.0,
            seed: 1,
        }
    }
}

/// The comparison on `profile` measured as `stream` says: vision's filter and predictor on the
/// noisy measurements, the daemon's two trackers at 1 kHz against the truth.
pub fn simulate(profile: &Profile, stream: &Stream) -> Comparison {
    simulate_on(profile_truth(profile), stream, FilterConfig::default())
}

/// [`simulate`] with vision's respiratory predictor off: the filter alone, neither aided nor
/// publishing a model — the constant-velocity pipeline the predictor is measured against.
pub fn simulate_without_model(profile: &Profile, stream: &Stream) -> Comparison {
    let mut config = FilterConfig::default();
    config.breathing.enabled = false;
    simulate_on(profile_truth(profile), stream, config)
}

fn profile_truth(profile: &Profile) -> impl Fn(f64) -> Vector3<f64> + '_ {
    let r0 = Vector3::new(-0.23, 0.49, 0.31);
    move |t: f64| r0 + Vector3::z() * (profile.amplitude_m * profile.waveform.displacement(t).0)
}

/// [`simulate`] on any `truth(t)` (m, t in s from the start) with vision's filter configured
/// as `config`.
pub fn simulate_on(truth: impl Fn(f64) -> Vector3<f64>, stream: &Stream, config: FilterConfig) -> Comparison {
    let (noise, claimed) = (Vector3::from(stream.noise_m), Vector3::from(stream.claimed_m));
    let mut rng = rand::rngs::StdRng::seed_from_u64(stream.seed);
    let mut normal = move || trocar_vision::render::standard_normal(&mut rng);
    let mut motion = TrocarMotion::new(config);
    let t0_ns = 1_000_000_000u64;
    let ns = |t: f64| t0_ns + (t * 1e9) as u64;
    let frame_ns = 1e9 / stream.fps;
    let latency_ns = (stream.latency_ms * 1e6) as u64;
    // Every frame's estimate, published at capture + latency, arriving 0.5 ms later.
    let mut arrivals: Vec<(u64, TrocarEstimate)> = Vec::new();
    let r = Matrix3::from_diagonal(&claimed.component_mul(&claimed));
    let frames = (stream.duration_s * stream.fps) as u64;
    for k in 0..frames {
        let capture = t0_ns + (k as f64 * frame_ns) as u64;
        let t = (capture - t0_ns) as f64 * 1e-9;
        let z = truth(t) + Vector3::new(normal(), normal(), normal()).component_mul(&noise);
        motion.measure(capture, &z, &r);
        let Some((e, breathing)) = motion.estimate(capture) else {
            continue;
        };
        let msg = TrocarEstimate {
            capture_ns: capture,
            frame_seq: k + 1,
            position_m: e.position_m.into(),
            velocity_mps: e.velocity_mps.into(),
            position_std_m: e.position_std_m().into(),
            reprojection_error_px: 0.3,
            markers_used: 20,
            status: EstimateStatus::Tracking.code(),
            breathing,
            ..TrocarEstimate::default()
        }
        .stamped(k + 1, capture + latency_ns);
        arrivals.push((capture + latency_ns + 500_000, msg));
    }
    let end = ns(stream.duration_s);
    let mut next = 0;
    let ticks = (t0_ns..end).step_by(1_000_000).map(move |now| {
        let mut c = None;
        while next < arrivals.len() && arrivals[next].0 <= now {
            c = Some(TrocarCandidate::from_estimate(&arrivals[next].1, arrivals[next].0));
            next += 1;
        }
        (now, c)
    });
    let from = ns(stream.score_from_s);
    compare(
        ticks,
        |now| Some(truth((now - t0_ns) as f64 * 1e-9)),
        |now| now >= from,
        100.0,
    )
}

/// The offline table of docs/pipeline.md: every profile, the daemon's two predictions on
/// vision's estimates, and the filter alone (vision's predictor off).
pub fn offline_table(stream: &Stream) -> String {
    let mut out = String::from(
        "| profile | model RMS / p95 / max (mm) | constant velocity, same estimates | filter alone (no model in vision) | ticks on the model |\n|---|---|---|---|---|\n",
    );
    let cell = |s: &Stats| format!("{:.3} / {:.3} / {:.3}", s.rmse, s.p95, s.max);
    for p in profiles() {
        let c = simulate(&p, stream);
        let alone = simulate_without_model(&p, stream);
        out += &format!(
            "| {} | {} | {} | {} | {:.0} % |\n",
            p.name,
            cell(&c.model_mm),
            cell(&c.constant_velocity_mm),
            cell(&alone.constant_velocity_mm),
            c.model_share * 100.0
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_worst_excursions_list_one_tick_per_event_worst_first() {
        const MS: u64 = 1_000_000;
        // Two events (around 100 ms and 900 ms) and a lesser one at 500 ms.
        let errors = [
            (90, 0.3),
            (100, 0.9),
            (110, 0.8),
            (500, 0.4),
            (890, 0.5),
            (900, 0.7),
            (905, 0.6),
        ];
        let c = Comparison {
            ticks: errors.len(),
            model_mm: Stats::of(&[]),
            constant_velocity_mm: Stats::of(&[]),
            model_share: 1.0,
            model_errors: errors.iter().map(|&(t, e)| (t * MS, e)).collect(),
        };
        assert_eq!(
            c.worst_excursions(50 * MS, 10),
            vec![(100 * MS, 0.9), (900 * MS, 0.7), (500 * MS, 0.4)]
        );
        assert_eq!(c.worst_excursions(50 * MS, 2).len(), 2);
        // Closer than the separation: the same event; farther: listed apart.
        assert_eq!(c.worst_excursions(5 * MS, 10)[1], (110 * MS, 0.8));
    }

    /// `cargo test --release -p trocar-pipeline --lib print_offline_table -- --ignored
    /// --nocapture`: the offline table of docs/pipeline.md.
    #[test]
    #[ignore = "prints the offline table of docs/pipeline.md (1 min)"]
    fn print_offline_table() {
        eprintln!("{}", offline_table(&Stream::default()));
    }

    #[test]
    fn the_regular_breath_is_predicted_within_half_a_millimetre_and_an_irregular_one_no_worse_than_the_filter_alone() {
        let stream = Stream {
            duration_s: 60.0,
            ..Stream::default()
        };
        let profiles = profiles();
        let (lujan, free) = (&profiles[0], &profiles[3]);
        let (with, alone) = (simulate(lujan, &stream), simulate_without_model(lujan, &stream));
        // Precondition: the sharp inhale defeats the filter alone (its max is above the goal).
        assert!(alone.constant_velocity_mm.max > 0.8, "{:?}", alone.constant_velocity_mm);
        assert!(with.model_share > 0.95, "{}", with.model_share);
        // The goal, max ≤ 0.5 mm, with half of it to spare against the filter alone.
        assert!(with.model_mm.max <= 0.5, "{:?}", with.model_mm);
        assert!(
            with.model_mm.max < 0.5 * alone.constant_velocity_mm.max,
            "{:?} vs {:?}",
            with.model_mm,
            alone.constant_velocity_mm
        );
        // Free breathing, period CV 25 %: the series rarely predicts it; where it is used it
        // must not cost more than a tenth of the filter alone's p95.
        let (with, alone) = (simulate(free, &stream), simulate_without_model(free, &stream));
        assert!(
            with.model_mm.p95 < 1.1 * alone.constant_velocity_mm.p95,
            "{:?} vs {:?}",
            with.model_mm,
            alone.constant_velocity_mm
        );
    }
}

#[cfg(test)]
mod on_a_run {
    use super::*;

    /// `TROCAR_RUN=<demo run folder> cargo test --release -p trocar-pipeline --lib
    /// side_by_side_on_a_run -- --ignored --nocapture`: the comparison on a finished run.
    #[test]
    #[ignore = "reads a finished run folder named by TROCAR_RUN"]
    fn side_by_side_on_a_run() {
        let dir = std::path::PathBuf::from(std::env::var("TROCAR_RUN").expect("TROCAR_RUN"));
        let truth = crate::report::read_truth(&dir.join("truth.csv")).unwrap();
        let replay = RunReplay::read(&dir.join("daemon")).unwrap();
        let estimates: Vec<_> = replay.records.iter().filter_map(|r| r.input.arrivals.trocar).collect();
        let periodic = estimates.iter().filter(|e| e.value.breathing.is_periodic()).count();
        eprintln!("{} estimates, {periodic} with a periodic model", estimates.len());
        let whole = replay.side_by_side(&truth);
        let without_push = replay.side_by_side_without_push(&truth);
        eprintln!("whole teleop ({} ticks): {}", whole.ticks, whole.side_by_side_mm());
        eprintln!(
            "without the push ({} ticks): {}",
            without_push.ticks,
            without_push.side_by_side_mm()
        );
        let start = truth.first().map_or(0, |r| r.mono_ns);
        // One line per excursion: ticks within 0.2 s of a worse listed one are the same event.
        for (t, e) in whole.worst_excursions(200_000_000, 10) {
            eprintln!(
                "worst: t = {:.3} s (sim-robot's clock), {e:.3} mm",
                (t - start) as f64 * 1e-9
            );
        }
    }
}
