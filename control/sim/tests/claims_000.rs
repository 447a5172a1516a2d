//! Paper 000's claim on the default, hardware-faithful plant (elastic joints, rotor inertia, the
//! KRC torque loop, next-cycle FRI command): `neural-admittance` (000 eqs. 32–33) beats its
//! baseline `decoupled` (ref. \[10\]) on trajectory RMSE and RCM RMSE, and both are stable on
//! every 000 experiment. Every claim over 5 seeds, with its margin and a precondition that the
//! experiment exercises it (docs/controllers.md, "Neural admittance and decoupled").

mod common;

use common::run_one;
use rayon::prelude::*;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::OnceLock;
use trocar_controllers::registry;
use trocar_sim::metrics::Metrics;
use trocar_sim::Scenario;

/// The seeds every 000 claim is asserted over (sensor noise and its streams).
const SEEDS: [u64; 5] = [0, 1, 2, 3, 4];

/// Every 000 experiment of `reproduce`.
const SCENARIOS: [&str; 6] = [
    "000_line.toml",
    "000_sine.toml",
    "000_helix.toml",
    "000_line_breathing.toml",
    "000_sine_breathing.toml",
    "000_helix_breathing.toml",
];

/// `(label, controller, [controller.gains] TOML)`.
const VARIANTS: [(&str, &str, &str); 4] = [
    ("decoupled", "decoupled", ""),
    ("neural-admittance", "neural-admittance", ""),
    // The ablation: the same controller with the compensator off (γ = 0, Ω stays 0).
    (
        "neural-admittance (compensator off)",
        "neural-admittance",
        "rbf_rate = 0.0",
    ),
    // The tip-accuracy ablation: the baseline with K₁ doubled (and D₁ for the same damping
    // ratio), an oracle of "a more accurate tip" with no network at all.
    (
        "decoupled (tip stiffness ×2)",
        "decoupled",
        "tip_stiffness = [6000.0, 6000.0, 6000.0]\ntip_damping = [42.0, 42.0, 42.0]",
    ),
];

type Key = (&'static str, &'static str, u64);

/// Every (scenario, variant, seed) once, on all cores, shared by the tests.
fn runs() -> &'static HashMap<Key, Metrics> {
    static RUNS: OnceLock<HashMap<Key, Metrics>> = OnceLock::new();
    RUNS.get_or_init(|| {
        let jobs: Vec<(&'static str, (&'static str, &'static str, &'static str), u64)> = SCENARIOS
            .iter()
            .flat_map(|&s| {
                VARIANTS
                    .iter()
                    .flat_map(move |&v| SEEDS.iter().map(move |&seed| (s, v, seed)))
            })
            .collect();
        jobs.par_iter()
            .map(|&(file, (label, name, gains), seed)| ((file, label, seed), run_one(file, name, gains, seed)))
            .collect()
    })
}

fn run(scenario: &'static str, label: &'static str, seed: u64) -> &'static Metrics {
    &runs()[&(scenario, label, seed)]
}

/// The Table I experiments: the paper's RCM motion (0.05 m at 5 Hz along z).
const PAPER_MOTION: [&str; 3] = ["000_line.toml", "000_sine.toml", "000_helix.toml"];
/// The same paths under realistic breathing (10 mm, 4 s).
const BREATHING: [&str; 3] = [
    "000_line_breathing.toml",
    "000_sine_breathing.toml",
    "000_helix_breathing.toml",
];

/// Trajectory RMSE of `neural-admittance` at most this × `decoupled`'s under breathing (a ≥ 1.4×
/// gain; measured 0.16–0.62×, docs/controllers.md).
const TIP_RATIO_BREATHING: f64 = 0.7;
/// … and on the paper's 5 Hz motion, per path (measured over the 5 seeds: line 0.67–0.91×, sine
/// 0.96–0.99×, helix 0.83–0.84×): the 5 Hz part of the disturbance is beyond what the network can
/// learn, only its slow part goes, so on the sine the gain is within noise and only "not worse"
/// is claimed.
const TIP_RATIO_PAPER: [f64; 3] = [0.95, 1.0, 0.9];
/// RCM RMSE of `neural-admittance` at most this × `decoupled`'s: the paper's network moves the tip
/// reference only, so it must not cost RCM accuracy beyond this (measured 1.00–1.11×); 000's
/// 1.06–1.13× RCM *gain* does not show (docs/controllers.md).
const RCM_RATIO: f64 = 1.15;
/// Precondition: the disturbance costs `decoupled` at least this much trajectory RMSE (m).
const EXERCISED_TIP_RMSE_M: f64 = 0.002;

fn mm(x: f64) -> String {
    format!("{:.2} mm", x * 1e3)
}

#[test]
fn neural_admittance_and_decoupled_are_stable_on_every_000_experiment() {
    // Simulator II's divergence rule: tip error max > 25 mm, wall force max > 30 N, any end stop,
    // torque saturation in > 1 % of the cycles, a non-finite state; and beyond it, below. The
    // paper's controllers and the compensator-off ablation; the tip-stiffness ablation is an
    // oracle, not a gain set (on the line its wall force peaks at ≈ 30 N, the rule's limit).
    for scenario in SCENARIOS {
        for (label, _, _) in &VARIANTS[..3] {
            for seed in SEEDS {
                let m = run(scenario, label, seed);
                let what = format!("{scenario} {label} seed {seed}");
                let why = trocar_sim::sweep::divergence(m);
                assert!(why.is_empty(), "{what}: divergent {why:?}");
                // Gains the LWR4+ takes: torque saturation, the joint-velocity limit and chatter
                // (sign-alternating steps ≥ 1 Nm) in at most a trace (0.1 %) of the cycles.
                let trace = (m.cycles as f64 * 1e-3).ceil() as u64;
                for event in ["torque_saturation", "joint_velocity_limit"] {
                    assert!(
                        m.event_cycles(event) <= trace,
                        "{what}: {event} in {} cycles",
                        m.event_cycles(event)
                    );
                }
                assert!(
                    m.torque.chatter_cycles <= trace,
                    "{what}: chatter in {} cycles",
                    m.torque.chatter_cycles
                );
            }
        }
    }
}

#[test]
fn neural_admittance_beats_decoupled_on_trajectory_rmse_on_every_000_experiment() {
    let ratios = PAPER_MOTION
        .iter()
        .zip(TIP_RATIO_PAPER)
        .chain(BREATHING.iter().map(|s| (s, TIP_RATIO_BREATHING)));
    for (&scenario, ratio) in ratios {
        for seed in SEEDS {
            let base = run(scenario, "decoupled", seed).tip_error_m.rmse;
            let neural = run(scenario, "neural-admittance", seed).tip_error_m.rmse;
            let off = run(scenario, "neural-admittance (compensator off)", seed)
                .tip_error_m
                .rmse;
            let what = format!("{scenario} seed {seed}");
            // Preconditions: the shaft disturbance costs the baseline accuracy, and with the
            // compensator off the neural controller is the baseline (the gain is the network's).
            assert!(
                base >= EXERCISED_TIP_RMSE_M,
                "{what}: decoupled only {}: not exercised",
                mm(base)
            );
            assert!(
                (off - base).abs() <= 0.01 * base,
                "{what}: compensator off {} vs decoupled {}",
                mm(off),
                mm(base)
            );
            assert!(
                neural <= ratio * base,
                "{what}: trajectory RMSE neural {} vs decoupled {} (must be ≤ {ratio} ×)",
                mm(neural),
                mm(base)
            );
        }
    }
}

#[test]
fn the_papers_tip_network_does_not_cost_rcm_accuracy_on_any_000_experiment() {
    for scenario in SCENARIOS {
        for seed in SEEDS {
            let base = run(scenario, "decoupled", seed).rcm_error_m.rmse;
            let neural = run(scenario, "neural-admittance", seed).rcm_error_m.rmse;
            let what = format!("{scenario} seed {seed}");
            // Precondition: the moving RCM disturbs the shaft (≥ 2 mm RCM RMSE).
            assert!(
                base >= 0.002,
                "{what}: decoupled RCM RMSE only {}: not exercised",
                mm(base)
            );
            assert!(
                neural <= RCM_RATIO * base,
                "{what}: RCM RMSE neural {} vs decoupled {} (must be ≤ {RCM_RATIO} ×)",
                mm(neural),
                mm(base)
            );
        }
    }
}

#[test]
fn the_papers_kinematic_rcm_motion_moves_the_trocar_itself_and_diverges_for_both_controllers() {
    // `trocar_motion = "kinematic"`: the trocar is on the breathing path at every observation,
    // whatever the shaft does; `compliant` lets the shaft (and its own inertia) move it off its
    // rest point. Precondition: the rest point moves (5 Hz, 0.05 m).
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/000_line_kinematic_rcm.toml");
    let kinematic = Scenario::from_file(&path).unwrap();
    let compliant = Scenario::from_file(&path.with_file_name("000_line.toml")).unwrap();
    let mut off_path = [0.0_f64; 2];
    let mut swept = 0.0_f64;
    for (k, scenario) in [&kinematic, &compliant].into_iter().enumerate() {
        let mut world = trocar_sim::World::new(scenario).unwrap();
        let mut c = registry::build("decoupled", None, scenario.nominal.clone()).unwrap();
        let mut arm_model = trocar_controllers::arm::ArmModel::new(scenario.nominal.clone()).unwrap();
        let rest0 = world.wall.position;
        for _ in 0..500 {
            let (state, inputs) = world.observe();
            // `wall.rest` is where the breathing put the rest point in the last sub-step.
            off_path[k] = off_path[k].max((world.wall.position - world.wall.rest).norm());
            swept = swept.max((world.wall.rest - rest0).norm());
            let arm = arm_model.compute(&state.q, &state.qd);
            let tau = c.step(&state, &arm, &inputs);
            world.advance(&tau);
        }
    }
    assert!(swept > 0.04, "the rest point moved only {swept} m");
    assert!(off_path[0] < 1e-12, "kinematic trocar {} m off its path", off_path[0]);
    assert!(
        off_path[1] > 1e-3,
        "compliant trocar only {} m off its rest point",
        off_path[1]
    );
    // On the LWR4+ neither controller can follow that motion (docs/controllers.md): it is why the
    // Table I scenarios move the rest point of the compliant trocar instead.
    for controller in ["decoupled", "neural-admittance"] {
        let m = run_one("000_line_kinematic_rcm.toml", controller, "", 0);
        let why = trocar_sim::sweep::divergence(&m);
        assert!(
            why.contains(&"wall_force"),
            "{controller}: kinematic 5 Hz RCM not divergent: {why:?}"
        );
    }
}

/// The tip-stiffness ablation's tip RMSE at most this × `decoupled`'s (a more accurate tip than the
/// paper's network gives on the 5 Hz paths; measured 0.47–0.53 over the 5 seeds).
const STIFF_TIP_RATIO: f64 = 0.6;
/// … while its RCM RMSE stays at least this × `decoupled`'s (measured 1.03–1.24 over the 5 seeds), where
/// 000 Table I claims at most 1/1.06 = 0.94 × for a network that only moves the tip reference.
const STIFF_TIP_RCM_FLOOR: f64 = 0.98;

/// Why 000's RCM gain cannot show on this plant (docs/controllers.md, "Neural admittance and
/// decoupled"): a tip twice as accurate, from a stiffer tip spring rather than a network, buys no
/// RCM accuracy (it costs some: holding the tip on its path pulls the shaft against the trocar).
/// So no compensator that acts on the tip reference alone — 000's network — can lower the RCM
/// RMSE by 000's 6–13 %.
#[test]
fn a_more_accurate_tip_buys_no_rcm_accuracy_on_any_000_experiment() {
    for scenario in SCENARIOS {
        for seed in SEEDS {
            let base = run(scenario, "decoupled", seed);
            let stiff = run(scenario, "decoupled (tip stiffness ×2)", seed);
            let what = format!("{scenario} seed {seed}");
            eprintln!(
                "{what}: stiff tip / decoupled: tip {:.3}, RCM {:.3}",
                stiff.tip_error_m.rmse / base.tip_error_m.rmse,
                stiff.rcm_error_m.rmse / base.rcm_error_m.rmse
            );
            // Precondition: the ablation does make the tip much more accurate.
            assert!(
                stiff.tip_error_m.rmse <= STIFF_TIP_RATIO * base.tip_error_m.rmse,
                "{what}: stiff tip {} vs {}: the ablation no longer improves the tip",
                mm(stiff.tip_error_m.rmse),
                mm(base.tip_error_m.rmse)
            );
            assert!(
                stiff.rcm_error_m.rmse >= STIFF_TIP_RCM_FLOOR * base.rcm_error_m.rmse,
                "{what}: a stiffer tip lowered the RCM RMSE ({} vs {}): a tip-only compensator could show 000's RCM gain",
                mm(stiff.rcm_error_m.rmse),
                mm(base.rcm_error_m.rmse)
            );
        }
    }
}
