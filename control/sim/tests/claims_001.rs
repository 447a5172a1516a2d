//! Paper 001's claims on the simulator's default plant (elastic joints, rotor inertia through the
//! KRC torque loop, next-cycle FRI command, Jubien drive friction), over 5 seeds, each claim with
//! its margin and a precondition that the experiment exercises it (docs/controllers.md, "IHRCC
//! and DCAC"). Controllers: `dcac` (τ_T1 + τ_N11), `ihrcc` (001 eq. 24) with 001 Table I's gains
//! and the derived fuzzy bound, `ihrcc` with `compensator = false` (the ablation), and `ihrcc`
//! with the RCM compensator 100× faster (`fuzzy.rate` rows 4–6 3.0 instead of 0.03), the rate at
//! which 001 Fig. 11's "d and ‖F_e‖ in a smaller range" shows.

mod common;

use common::run_one;
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::OnceLock;
use trocar_controllers::gains::IHRCC_FAST_RCM;
use trocar_sim::metrics::Metrics;

/// The seeds every claim is asserted over.
const SEEDS: [u64; 5] = [0, 1, 2, 3, 4];
const NURSE_PUSH: &str = "001_nurse_push.toml";
/// 001 Fig. 11's three teleoperation tasks (half ellipse, sine, triangle), no hand on the arm.
const TELEOPS: [&str; 3] = ["001_teleop.toml", "001_teleop_sine.toml", "001_teleop_triangle.toml"];
const SCENARIOS: [&str; 4] = [NURSE_PUSH, TELEOPS[0], TELEOPS[1], TELEOPS[2]];

/// A controller of the comparison: (label, registry name, `[controller.gains]` TOML).
const VARIANTS: [(&str, &str, &str); 4] = [
    ("dcac", "dcac", ""),
    ("ihrcc", "ihrcc", ""),
    ("ihrcc-no-compensator", "ihrcc", "compensator = false"),
    // `reproduce`'s `ihrcc (fast RCM adaptation)`.
    ("ihrcc-fast-rcm", "ihrcc", IHRCC_FAST_RCM),
];

type Runs = HashMap<(&'static str, &'static str, u64), Metrics>;

/// Every scenario × variant × seed, run once per test binary (in parallel).
fn runs() -> &'static Runs {
    static RUNS: OnceLock<Runs> = OnceLock::new();
    RUNS.get_or_init(|| {
        let cases: Vec<(&'static str, (&'static str, &'static str, &'static str), u64)> = SCENARIOS
            .iter()
            .flat_map(|s| VARIANTS.iter().map(move |v| (*s, *v)))
            .flat_map(|(s, v)| SEEDS.into_iter().map(move |seed| (s, v, seed)))
            .collect();
        cases
            .par_iter()
            .map(|&(file, (label, name, gains), seed)| ((file, label, seed), run_one(file, name, gains, seed)))
            .collect()
    })
}

fn run(scenario: &'static str, label: &'static str, seed: u64) -> &'static Metrics {
    &runs()[&(scenario, label, seed)]
}

/// `ours` at most `ratio` × `theirs`.
fn assert_within(what: &str, metric: &str, ours: f64, theirs: f64, ratio: f64) {
    assert!(
        ours <= ratio * theirs,
        "{what}: {metric} ihrcc {ours:.5} vs dcac {theirs:.5} (must be ≤ {ratio} ×, is {:.3} ×)",
        ours / theirs
    );
}

#[test]
fn dcac_and_ihrcc_are_stable_on_every_001_experiment() {
    // Simulator II's divergence rule (tip error max > 25 mm, wall force max > 30 N, any end stop,
    // torque saturation in > 1 % of the cycles, a non-finite state), and beyond it: saturation,
    // the joint-velocity limit and chatter in at most a trace of the cycles (0.1 %), and the tip
    // error bounded by 10 mm (measured ≤ 5.1 mm).
    for scenario in SCENARIOS {
        for (label, _, _) in VARIANTS {
            for seed in SEEDS {
                let m = run(scenario, label, seed);
                let what = format!("{scenario} {label} seed {seed}");
                let why = trocar_sim::sweep::divergence(m);
                assert!(why.is_empty(), "{what}: divergent {why:?}");
                let trace = (m.cycles as f64 * 1e-3).ceil() as u64;
                for event in ["torque_saturation", "joint_velocity_limit", "joint_end_stop"] {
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
                assert!(
                    m.tip_error_m.max < 0.010,
                    "{what}: tip error max {:.2} mm",
                    m.tip_error_m.max * 1e3
                );
            }
        }
    }
}

#[test]
fn ihrcc_keeps_the_swivel_in_band_and_beats_dcac_on_tip_rcm_and_wall_force_under_the_nurse_push() {
    // 001 Fig. 10: a hand guides the elbow toward ψ = 0.6 rad with 25 N at a fixed tip pose;
    // band ±0.3 rad.
    for seed in SEEDS {
        let dcac = run(NURSE_PUSH, "dcac", seed);
        let ihrcc = run(NURSE_PUSH, "ihrcc", seed);
        let what = format!("seed {seed}");
        // Precondition: the hand takes DCAC's free null space out of the band for seconds
        // (measured 3.6–5.1 s, ψ max 0.31–0.56 rad), and moves IHRCC's arm most of the way to
        // the edge (ψ max > 0.2 rad; measured 0.23–0.29), so the band is defended, not idle.
        assert!(
            dcac.swivel_rad.time_outside_band_s >= 3.0,
            "{what}: DCAC outside the band only {:.2} s (ψ max {:.3}): the claim is not exercised",
            dcac.swivel_rad.time_outside_band_s,
            dcac.swivel_rad.max
        );
        assert!(
            ihrcc.swivel_rad.max > 0.2,
            "{what}: the hand moved IHRCC only to ψ = {:.3}: the claim is not exercised",
            ihrcc.swivel_rad.max
        );
        // Claim (001 Sec. III): "IHRCC can constrain the swivel boundary in a safe area": at most
        // a trace of 0.05 s outside (measured 0, ψ max ≤ 0.292 for a 0.3 rad edge).
        assert!(
            ihrcc.swivel_rad.time_outside_band_s <= 0.05,
            "{what}: IHRCC outside the band for {:.2} s (ψ max {:.3})",
            ihrcc.swivel_rad.time_outside_band_s,
            ihrcc.swivel_rad.max
        );
        // "The online Cartesian error and RCM constraint error converge to a smaller area …
        // ‖F_e‖ is also constrained into a small area": tip RMSE ≤ 0.6 × DCAC's (measured
        // 0.40–0.46), RCM RMSE and wall-force RMS ≤ 0.8 × (measured 0.68–0.74 and 0.67–0.74).
        assert_within(&what, "tip RMSE", ihrcc.tip_error_m.rmse, dcac.tip_error_m.rmse, 0.6);
        assert_within(&what, "RCM RMSE", ihrcc.rcm_error_m.rmse, dcac.rcm_error_m.rmse, 0.8);
        assert_within(&what, "‖F_e‖ RMS", ihrcc.wall_force_n.rmse, dcac.wall_force_n.rmse, 0.8);
    }
}

#[test]
fn under_the_nurse_push_the_swivel_term_holds_the_band_and_the_compensators_halve_the_tip_error() {
    // The ablation: IHRCC with `compensator = false` is DCAC plus the swivel force (τ_N2).
    for seed in SEEDS {
        let ihrcc = run(NURSE_PUSH, "ihrcc", seed);
        let off = run(NURSE_PUSH, "ihrcc-no-compensator", seed);
        let what = format!("seed {seed}");
        // The band is the swivel term's doing: without the compensators it holds too (measured
        // 0 s outside, ψ max ≤ 0.293).
        assert!(
            off.swivel_rad.time_outside_band_s <= 0.05,
            "{what}: without compensators IHRCC is outside for {:.2} s",
            off.swivel_rad.time_outside_band_s
        );
        // The tip gain is the compensators': with them the tip RMSE is ≤ 0.6 × (measured
        // 0.43–0.49), the RCM RMSE ≤ 0.9 × (measured 0.75–0.82) of the run without them.
        assert!(
            ihrcc.tip_error_m.rmse <= 0.6 * off.tip_error_m.rmse,
            "{what}: tip RMSE with compensators {:.3} mm vs without {:.3} mm",
            ihrcc.tip_error_m.rmse * 1e3,
            off.tip_error_m.rmse * 1e3
        );
        assert!(
            ihrcc.rcm_error_m.rmse <= 0.9 * off.rcm_error_m.rmse,
            "{what}: RCM RMSE with compensators {:.3} mm vs without {:.3} mm",
            ihrcc.rcm_error_m.rmse * 1e3,
            off.rcm_error_m.rmse * 1e3
        );
    }
}

#[test]
fn on_the_001_teleoperation_tasks_ihrcc_tracks_better_and_keeps_rcm_and_force_within_2_percent_of_dcac() {
    // 001 Fig. 11 / eq. 15: half ellipse (yaw −90°), sine and triangle (15 × 8 cm), no hand.
    for scenario in TELEOPS {
        for seed in SEEDS {
            let dcac = run(scenario, "dcac", seed);
            let ihrcc = run(scenario, "ihrcc", seed);
            let off = run(scenario, "ihrcc-no-compensator", seed);
            let what = format!("{scenario} seed {seed}");
            // Precondition: the task gives DCAC a tracking error to improve on (measured tip
            // RMSE 2.6–2.9 mm), and ψ stays inside the swivel force's dead zone, so the
            // difference is the compensators' alone: IHRCC without them is DCAC to 1 µm.
            assert!(
                dcac.tip_error_m.rmse >= 2e-3,
                "{what}: DCAC tip RMSE {:.3} mm: nothing to improve on",
                dcac.tip_error_m.rmse * 1e3
            );
            assert!(
                (off.tip_error_m.rmse - dcac.tip_error_m.rmse).abs() < 1e-6,
                "{what}: without compensators IHRCC should be DCAC here: {:.4} vs {:.4} mm",
                off.tip_error_m.rmse * 1e3,
                dcac.tip_error_m.rmse * 1e3
            );
            // Claim (001 Fig. 11): "the accuracy of the surgical tip is improved": tip RMSE
            // ≤ 0.9 × DCAC's (measured 0.74–0.75 half ellipse, 0.84–0.85 sine, 0.83 triangle).
            assert_within(&what, "tip RMSE", ihrcc.tip_error_m.rmse, dcac.tip_error_m.rmse, 0.9);
            // "… while the error of the RCM constraint and the interaction forces are converged
            // into a smaller range": on our plant only slightly (measured 0.965–0.972 half
            // ellipse, 0.983–0.995 sine, 0.990–1.000 triangle; docs/controllers.md, "IHRCC and
            // DCAC"). Asserted: at most 2 % above DCAC's.
            assert_within(&what, "RCM RMSE", ihrcc.rcm_error_m.rmse, dcac.rcm_error_m.rmse, 1.02);
            assert_within(
                &what,
                "‖F_e‖ RMS",
                ihrcc.wall_force_n.rmse,
                dcac.wall_force_n.rmse,
                1.02,
            );
        }
    }
}

/// d and ‖F_e‖ RMS of `ihrcc (fast RCM adaptation)` at most this × DCAC's on the teleoperation
/// tasks: a "smaller range" by half at least (measured over the 5 seeds: RMSE 0.16 half ellipse,
/// 0.35–0.37 sine, 0.27–0.28 triangle; max 0.24–0.44; tip 0.60–0.80).
const FAST_RCM_RATIO: f64 = 0.5;

#[test]
fn with_a_faster_rcm_compensator_ihrcc_halves_rcm_error_and_wall_force_on_the_001_teleoperation_tasks() {
    for scenario in TELEOPS {
        for seed in SEEDS {
            let dcac = run(scenario, "dcac", seed);
            let paper_rate = run(scenario, "ihrcc", seed);
            let fast = run(scenario, "ihrcc-fast-rcm", seed);
            let what = format!("{scenario} seed {seed}");
            eprintln!(
                "{what}: fast / dcac tip {:.3}, RCM RMSE {:.3}, RCM max {:.3}, ‖F_e‖ {:.3}; Table I rate / dcac RCM {:.3}",
                fast.tip_error_m.rmse / dcac.tip_error_m.rmse,
                fast.rcm_error_m.rmse / dcac.rcm_error_m.rmse,
                fast.rcm_error_m.max / dcac.rcm_error_m.max,
                fast.wall_force_n.rmse / dcac.wall_force_n.rmse,
                paper_rate.rcm_error_m.rmse / dcac.rcm_error_m.rmse
            );
            // Precondition: at Table I's rate the RCM compensator does not narrow d (within 5 %
            // of DCAC's): the rate is what this variant changes, and what the claim needs.
            assert!(
                paper_rate.rcm_error_m.rmse >= 0.95 * dcac.rcm_error_m.rmse,
                "{what}: Table I's rate already narrows d ({:.3} vs {:.3} mm): this test's premise is gone",
                paper_rate.rcm_error_m.rmse * 1e3,
                dcac.rcm_error_m.rmse * 1e3
            );
            // Claim (001 Fig. 11): d and ‖F_e‖ in a smaller range, with the tip still better.
            assert_within(
                &what,
                "RCM RMSE",
                fast.rcm_error_m.rmse,
                dcac.rcm_error_m.rmse,
                FAST_RCM_RATIO,
            );
            assert_within(
                &what,
                "RCM max",
                fast.rcm_error_m.max,
                dcac.rcm_error_m.max,
                FAST_RCM_RATIO,
            );
            assert_within(
                &what,
                "‖F_e‖ RMS",
                fast.wall_force_n.rmse,
                dcac.wall_force_n.rmse,
                FAST_RCM_RATIO,
            );
            assert_within(&what, "tip RMSE", fast.tip_error_m.rmse, dcac.tip_error_m.rmse, 0.9);
        }
    }
}

/// `cargo test --release -p trocar-sim --test claims_001 print_the_001_table -- --ignored
/// --nocapture`: the 5-seed means of docs/controllers.md's 001 tables.
#[test]
#[ignore = "prints docs/controllers.md's 001 tables"]
fn print_the_001_table() {
    for scenario in SCENARIOS {
        for (label, _, _) in VARIANTS {
            let runs = SEEDS.map(|seed| run(scenario, label, seed));
            eprintln!("{}", common::mean_row(&format!("{scenario} {label}"), runs));
        }
    }
}
