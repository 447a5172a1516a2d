//! The controllers issue's goals (`scenarios/goals.toml`: 10 mm Luján breathing, a 20 N nurse
//! push on the elbow, a heavier instrument and 5 % heavier links, 002's half ellipse) are met by
//! a paper controller at gains the hardware envelope accepts: `secs` with
//! [`SECS_GOALS`] (002 Table I's K_x and D_x, the fuzzy rates γ raised so the compensator follows
//! the model error along the path; docs/controllers.md, "The goals").
//!
//! Claims, over seeds 0–4, on the default plant:
//! - every goal met with a 15 % margin (each metric ≤ 0.85 × its goal), and stable: no
//!   divergence, no saturation, velocity-limit, end-stop or chatter cycle, ψ in its band;
//! - precondition: the same controller with the paper's γ misses the tip and force goals on every
//!   seed, so what meets them is the faster compensator, not an easy scenario.
//!
//! And in the hardware envelope (two cycles of command delay, soft joints, +20 % payload, twice
//! the friction): stable with these gains and with γ doubled (the margin).
//!
//! With the trocar estimate as the pipeline delivers it (`scenarios/goals_vision.toml`: 30
//! frames/s, 35 ms late, predicted to the tick) those gains diverge, as do `ccc` and `secs` at the
//! paper's gains (a pinned failure below); [`SECS_VISION`], with a compliant RCM orientation, is
//! stable there on every seed, in and out of the envelope, at the price of the force goal
//! (docs/controllers.md, "The vision loop").

use rayon::prelude::*;
use std::path::PathBuf;
use trocar_control::reproduce::{GoalsMet, SECS_GOALS, SECS_VISION};
use trocar_controllers::registry;
use trocar_sim::metrics::Metrics;
use trocar_sim::runner::run_with_controller;
use trocar_sim::scenario::Envelope;
use trocar_sim::sweep::divergence;
use trocar_sim::{RunOptions, Scenario};

const SEEDS: [u64; 5] = [0, 1, 2, 3, 4];
/// Each metric must be at most this fraction of its goal.
const MARGIN: f64 = 0.85;
/// `SECS_GOALS` with the paper's γ (002 Table I: 0.3 ×3, 0.03 ×3): the ablation.
const PAPER_RATES: [f64; 6] = [0.3, 0.3, 0.3, 0.03, 0.03, 0.03];
/// `SECS_GOALS` with γ doubled: the stability margin.
const DOUBLED_RATES: [f64; 6] = [4.0, 4.0, 4.0, 0.6, 0.6, 0.6];

fn scenario(envelope: Envelope) -> Scenario {
    scenario_file("goals.toml", envelope)
}

/// `scenarios/<file>` in `envelope`.
fn scenario_file(file: &str, envelope: Envelope) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios")
        .join(file);
    let s = Scenario::from_file(&path).unwrap();
    let mut spec = s.spec.clone();
    spec.envelope = envelope;
    Scenario::from_spec(spec, s.source.clone(), &s.base_dir).unwrap()
}

/// `name` with `gains` on `scenario`, every seed (in parallel, in seed order).
fn seeds(scenario: &Scenario, name: &str, gains: &str) -> Vec<Metrics> {
    let table: toml::Table = gains.parse().unwrap();
    SEEDS
        .par_iter()
        .map(|&seed| {
            let mut c = registry::build(name, Some(&table), scenario.nominal.clone()).unwrap();
            let options = RunOptions {
                seed: Some(seed),
                ..RunOptions::default()
            };
            run_with_controller(scenario, c.as_mut(), &options).unwrap().metrics
        })
        .collect()
}

/// `gains` (`[controller.gains]` TOML) with one key, dotted for a sub-table (`swivel.onset`),
/// set to `value`; the key must already be there, so that a renamed key fails here.
fn with_gain(gains: &str, key: &str, value: impl Into<toml::Value>) -> String {
    let mut table: toml::Table = gains.parse().unwrap();
    let (path, last) = key.rsplit_once('.').map_or((None, key), |(p, l)| (Some(p), l));
    let parent = match path {
        Some(p) => table[p].as_table_mut().unwrap_or_else(|| panic!("{p} is not a table")),
        None => &mut table,
    };
    assert!(parent.contains_key(last), "{key} is not in the gains:\n{gains}");
    parent.insert(last.to_string(), value.into());
    toml::to_string(&table).unwrap()
}

/// `secs` with `SECS_GOALS`, its `fuzzy.rate` replaced by `rates` if given, on every seed.
fn runs(envelope: Envelope, rates: Option<[f64; 6]>) -> Vec<Metrics> {
    let gains = match rates {
        Some(r) => with_gain(
            SECS_GOALS,
            "fuzzy.rate",
            toml::Value::Array(r.map(toml::Value::from).into()),
        ),
        None => SECS_GOALS.to_string(),
    };
    seeds(&scenario(envelope), "secs", &gains)
}

fn summary(m: &Metrics) -> String {
    format!(
        "seed {}: tip RMSE {:.3} mm, RCM RMSE {:.3} / max {:.3} mm, wall force RMS {:.3} N, {:.2} s outside the band",
        m.seed,
        m.tip_error_m.rmse * 1e3,
        m.rcm_error_m.rmse * 1e3,
        m.rcm_error_m.max * 1e3,
        m.wall_force_n.rmse,
        m.swivel_rad.time_outside_band_s
    )
}

#[test]
fn secs_with_a_faster_compensator_meets_every_goal_with_margin_and_the_papers_rates_do_not() {
    let fast = runs(Envelope::None, None);
    let paper = runs(Envelope::None, Some(PAPER_RATES));
    for (m, p) in fast.iter().zip(&paper) {
        eprintln!("fast γ  {}", summary(m));
        eprintln!("paper γ {}", summary(p));
    }
    for m in &fast {
        let s = summary(m);
        assert!(divergence(m).is_empty(), "{s}: divergent {:?}", divergence(m));
        for event in [
            "torque_saturation",
            "joint_velocity_limit",
            "joint_end_stop",
            "krc_torque_step",
        ] {
            assert_eq!(m.event_cycles(event), 0, "{s}: {event}");
        }
        assert_eq!(m.torque.chatter_cycles, 0, "{s}: chatter");
        assert!(m.swivel_rad.time_outside_band_s <= 0.05, "{s}: ψ left the band");
        assert!(m.tip_error_m.rmse <= MARGIN * GoalsMet::TIP_RMSE_M, "{s}: tip RMSE");
        assert!(m.rcm_error_m.rmse <= MARGIN * GoalsMet::RCM_RMSE_M, "{s}: RCM RMSE");
        assert!(m.rcm_error_m.max <= MARGIN * GoalsMet::RCM_MAX_M, "{s}: RCM max");
        assert!(m.wall_force_n.rmse <= MARGIN * GoalsMet::FORCE_RMS_N, "{s}: force RMS");
        assert!(GoalsMet::of(m).all());
    }
    // Precondition: with the paper's γ the scenario is not met, on any seed.
    for p in &paper {
        let met = GoalsMet::of(p);
        assert!(!met.tip_rmse && !met.force_rms, "paper γ {}", summary(p));
    }
}

#[test]
fn the_goal_gains_stay_stable_in_the_hardware_envelope_with_the_rates_doubled() {
    for (label, rates) in [("γ as shipped", None), ("γ doubled", Some(DOUBLED_RATES))] {
        for m in runs(Envelope::Hardware, rates) {
            let s = summary(&m);
            eprintln!("envelope, {label}: {s}");
            assert!(
                divergence(&m).is_empty(),
                "{label}, {s}: divergent {:?}",
                divergence(&m)
            );
            assert_eq!(m.torque.chatter_cycles, 0, "{label}, {s}: chatter");
            assert_eq!(
                m.event_cycles("joint_velocity_limit"),
                0,
                "{label}, {s}: velocity limit"
            );
        }
    }
}

/// A known failure, pinned so that its fix shows (then turn this into a claim): with the trocar
/// estimate as the pipeline delivers it — 30 frames/s, 35 ms late, 0.1 mm of noise, predicted to
/// the tick (`scenarios/goals_vision.toml`) — the pose controllers at 002's orientation stiffness
/// (`ccc`, `secs` with the paper's and the fast γ) diverge on the goals scenario, while `ihrcc`,
/// whose RCM task is soft against the wall, stays stable. 002 eq. 3 aims the tool straight at
/// the estimate with 300 Nm/rad; the shaft drags the compliant trocar, and the late estimate
/// closes a loop through the wall (docs/controllers.md, "The vision loop").
#[test]
fn with_a_vision_like_trocar_estimate_the_pose_controllers_diverge_and_ihrcc_does_not() {
    let vision_like = scenario_file("goals_vision.toml", Envelope::None);
    let truth = scenario(Envelope::None);
    let run = |scenario: &Scenario, name: &str, gains: &str| {
        let table: toml::Table = gains.parse().unwrap();
        let mut c = registry::build(name, Some(&table), scenario.nominal.clone()).unwrap();
        run_with_controller(scenario, c.as_mut(), &RunOptions::default())
            .unwrap()
            .metrics
    };
    for (name, gains) in [("ccc", ""), ("secs", ""), ("secs", SECS_GOALS)] {
        let on_truth = run(&truth, name, gains);
        let on_estimate = run(&vision_like, name, gains);
        eprintln!(
            "{name} {gains:?}: truth {}; vision-like {}",
            summary(&on_truth),
            summary(&on_estimate)
        );
        // Precondition: on the true trocar the tip tracks (the scenario is not what breaks it;
        // `ccc`'s divergence there is the nurse pushing its elbow into an end stop).
        assert!(
            on_truth.tip_error_m.max < 0.01,
            "{name} on the truth: {}",
            summary(&on_truth)
        );
        let why = divergence(&on_estimate);
        assert!(
            why.contains(&"tip_error") && on_estimate.tip_error_m.max > 0.05,
            "{name} {gains:?} no longer diverges on the estimate ({why:?}): make this a claim"
        );
    }
    let ihrcc = run(&vision_like, "ihrcc", "");
    eprintln!("ihrcc: vision-like {}", summary(&ihrcc));
    assert!(divergence(&ihrcc).is_empty(), "ihrcc: {:?}", divergence(&ihrcc));
}

/// [`SECS_VISION`] holds where [`SECS_GOALS`] diverges (the pinned failure above is the
/// precondition): on `goals_vision.toml`, every seed, in and out of the hardware envelope,
/// stable — no divergence, saturation, velocity-limit, end-stop or chatter cycle, ψ in its band —
/// and out of it with the tip within 15 % of its goal and the RCM RMSE within 25 % (measured
/// ≈ 1.04 mm: the RCM and force goals are the price of the compliant orientation,
/// docs/controllers.md). The latency margin: on the demo's world (`pipeline.toml` on the elastic
/// plant, the AR task's 60 × 30 mm half ellipse) in the hardware envelope with the estimate
/// 60 ms late (1.7× the nominal 35 ms), stable on every seed with the RCM and the wall force
/// within their goals, where [`SECS_GOALS`] diverges at the nominal latency.
#[test]
fn secs_with_a_compliant_rcm_orientation_is_stable_on_the_vision_like_estimate() {
    let stable = |m: &Metrics, s: &str| {
        assert!(divergence(m).is_empty(), "{s}: divergent {:?}", divergence(m));
        assert_eq!(m.torque.chatter_cycles, 0, "{s}: chatter");
        for event in ["torque_saturation", "joint_velocity_limit", "joint_end_stop"] {
            assert_eq!(m.event_cycles(event), 0, "{s}: {event}");
        }
        assert!(m.swivel_rad.time_outside_band_s <= 0.05, "{s}: ψ left the band");
    };
    for envelope in [Envelope::None, Envelope::Hardware] {
        for m in seeds(&scenario_file("goals_vision.toml", envelope), "secs", SECS_VISION) {
            let s = format!("goals_vision, {envelope:?}, {}", summary(&m));
            eprintln!("{s}");
            stable(&m, &s);
            if envelope == Envelope::None {
                assert!(m.tip_error_m.rmse <= MARGIN * GoalsMet::TIP_RMSE_M, "{s}: tip RMSE");
                assert!(m.rcm_error_m.rmse <= 1.25 * GoalsMet::RCM_RMSE_M, "{s}: RCM RMSE");
            }
        }
    }
    let demo_world_predicted = |envelope: Envelope, delay_ms: f64, predict: bool| {
        let vision = scenario_file("goals_vision.toml", Envelope::None).spec.trocar;
        let s = scenario_file("pipeline.toml", envelope);
        let mut spec = s.spec.clone();
        assert_eq!(
            spec.drive.model,
            trocar_sim::plant::DriveModel::Elastic,
            "the demo's plant"
        );
        spec.trocar.estimate_rate_hz = vision.estimate_rate_hz;
        spec.trocar.estimate_delay_ms = delay_ms;
        spec.trocar.estimate_noise_m = vision.estimate_noise_m;
        spec.trocar.estimate_predict = predict && vision.estimate_predict;
        // The AR task the demo's operator follows (tests/src/rig.rs): 60 × 30 mm, 10 s a pass.
        let r = &mut spec.reference;
        (r.path, r.width_m, r.height_m, r.period_s) = ("half_ellipse".into(), 0.06, 0.03, 10.0);
        Scenario::from_spec(spec, s.source.clone(), &s.base_dir).unwrap()
    };
    let demo_world = |envelope: Envelope, delay_ms: f64| demo_world_predicted(envelope, delay_ms, true);
    // Predicted to the tick (a synchronised clock), and as the camera saw it (no clock offset:
    // `pipeline_udp_unsynchronised`), where the estimate is its latency plus its own age late.
    for (predict, label) in [(true, "predicted"), (false, "not predicted")] {
        for m in seeds(
            &demo_world_predicted(Envelope::Hardware, 60.0, predict),
            "secs",
            SECS_VISION,
        ) {
            let s = format!("demo world, envelope, 60 ms, {label}, {}", summary(&m));
            eprintln!("{s}");
            stable(&m, &s);
            assert!(m.rcm_error_m.rmse <= GoalsMet::RCM_RMSE_M, "{s}: RCM RMSE");
            assert!(m.wall_force_n.rmse <= GoalsMet::FORCE_RMS_N, "{s}: force RMS");
        }
    }
    let goal_gains = &seeds(&demo_world(Envelope::None, 35.0), "secs", SECS_GOALS)[0];
    eprintln!("SECS_GOALS on the demo world, 35 ms: {}", summary(goal_gains));
    assert!(
        !divergence(goal_gains).is_empty(),
        "precondition: SECS_GOALS diverges on the demo's world"
    );
}

/// The swivel spring's soft onset ([`SECS_VISION`]'s `swivel.onset`, docs/controllers.md,
/// "Swivel onset") on the demo's world (`pipeline.toml`: the 15 N nurse push on the elastic
/// plant, the true trocar), every seed: the same spring without the onset stops the elbow
/// abruptly when ψ reaches the activation point, and the deceleration reaches the RCM. Claim:
/// the RCM error max with the onset is at most 0.85 × the one without (measured 0.423 vs
/// 0.574 mm, 0.74 ×), and in the hardware envelope no larger;
/// precondition: the push drives ψ at least 0.04 rad past the activation point in both runs (the
/// spring engaged: 12 N at k_ψ 300 without the onset); and with the onset ψ stays in its band.
#[test]
fn a_soft_swivel_onset_keeps_the_push_from_kicking_the_rcm() {
    let gains: toml::Table = SECS_VISION.parse().unwrap();
    let swivel = |key: &str| gains["swivel"][key].as_float().unwrap();
    let world = |envelope| scenario_file("pipeline.toml", envelope);
    let band_max = world(Envelope::None).spec.swivel.band_max_rad.unwrap();
    let (onset, activation) = (swivel("onset"), band_max - swivel("rho"));
    assert!(onset > 0.0, "SECS_VISION has a soft onset");
    let without_onset = with_gain(SECS_VISION, "swivel.onset", 0.0);
    for envelope in [Envelope::None, Envelope::Hardware] {
        let soft = seeds(&world(envelope), "secs", SECS_VISION);
        let abrupt = seeds(&world(envelope), "secs", &without_onset);
        for (s, a) in soft.iter().zip(&abrupt) {
            let label = format!("{envelope:?}: with the onset {}; without {}", summary(s), summary(a));
            eprintln!("{label}");
            for m in [s, a] {
                assert!(divergence(m).is_empty(), "{label}: divergent");
                assert!(
                    m.swivel_rad.max >= activation + 0.04,
                    "{label}: precondition, ψ max {}",
                    m.swivel_rad.max
                );
            }
            assert_eq!(s.swivel_rad.time_outside_band_s, 0.0, "{label}: ψ left the band");
            // In the envelope the largest RCM error is elsewhere (the soft joints' sway under
            // the push: 0.64 vs 0.65 mm): there the onset only must not make it worse.
            let margin = if envelope == Envelope::None { 0.85 } else { 1.0 };
            assert!(s.rcm_error_m.max <= margin * a.rcm_error_m.max, "{label}: RCM max");
        }
    }
}

/// The soft joint limits (`trocar_controllers::soft_limits`, docs/controllers.md, "Soft joint
/// limits") on the goals scenario, seeds 0–4: every controller that leaves the swivel free
/// (`decoupled`, `neural-admittance`, `dcac`, `ccc`) stays off its end stops and stable by the
/// divergence rule; precondition, the ablation (`soft_joint_limits = false`): the 20 N nurse
/// pushes each of them into an end stop (≥ 1 s of end-stop cycles) on every seed. ψ leaves the
/// band in both (these controllers have no swivel term): what the limits buy is a stable arm,
/// not the band.
#[test]
fn soft_joint_limits_keep_the_free_swivel_controllers_off_their_end_stops() {
    let goals = scenario(Envelope::None);
    for name in ["decoupled", "neural-admittance", "dcac", "ccc"] {
        let soft = seeds(&goals, name, "");
        let hard = seeds(&goals, name, "soft_joint_limits = false");
        for (s, h) in soft.iter().zip(&hard) {
            let label = format!("{name}: soft limits {}; without {}", summary(s), summary(h));
            eprintln!("{label}");
            assert!(
                h.event_cycles("joint_end_stop") >= 1000,
                "{label}: precondition, end stop without"
            );
            assert_eq!(s.event_cycles("joint_end_stop"), 0, "{label}: end stop");
            assert!(divergence(s).is_empty(), "{label}: divergent {:?}", divergence(s));
        }
    }
}
