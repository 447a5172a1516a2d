//! Paper 002's claims on the simulator (SECS vs CCC). Paper 000's claims (neural admittance vs
//! decoupled) are in `claims_000.rs`, paper 001's (IHRCC vs DCAC) in `claims_001.rs`, all on the
//! default hardware-faithful plant over 5 seeds.
//!
//! 002 (SECS vs CCC) is asserted on the default plant only, over 5 seeds, each claim with its
//! margin and a precondition that the experiment exercises it (the `secs_*` / `ccc_*` tests at
//! the end; docs/controllers.md, "SECS and CCC"). On the rigid plant both 6-D pose controllers
//! saturate the torque: D_x's 3.5 Nm·s/rad on the tool roll is beyond the explicit limit
//! 2I/dt ≈ 0.4 Nm·s/rad of joint 7 without rotor inertia.

mod common;

use common::run_one;
use rayon::prelude::*;
use std::path::PathBuf;
use trocar_controllers::registry;
use trocar_sim::metrics::Metrics;
use trocar_sim::runner::run_with_controller;
use trocar_sim::{RunOptions, Scenario};

#[derive(Clone, Copy, PartialEq)]
enum Plant {
    /// Simulator I: rigid joints, torque acting in the cycle it was computed for.
    Rigid,
    /// The default: elastic joints, rotor inertia, the KRC torque loop, next-cycle command.
    #[allow(dead_code)] // the 001 claims on it moved to claims_001.rs
    Hardware,
}

#[allow(dead_code)] // no claim runs Simulator I since the 000 and 001 claims moved to claims_00x.rs
fn run_on(plant: Plant, scenario: &str, controller: &str) -> Metrics {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios")
        .join(scenario);
    let mut scenario = Scenario::from_file(&path).unwrap();
    if plant == Plant::Rigid {
        let mut spec = scenario.spec.clone();
        spec.drive.model = trocar_sim::plant::DriveModel::Rigid;
        spec.robot.friction_scale = 0.1;
        spec.krc.command_delay_cycles = 0;
        spec.krc.torque_bias_nm = 0.0;
        scenario = Scenario::from_spec(spec, scenario.source.clone(), &scenario.base_dir).unwrap();
    }
    let mut c = registry::build(controller, None, scenario.nominal.clone()).unwrap();
    run_with_controller(&scenario, c.as_mut(), &RunOptions::default())
        .unwrap()
        .metrics
}

// ---- 002: SECS vs CCC, on the default plant (elastic joints, next-cycle command), 5 seeds ----

/// The seeds every 002 claim is asserted over.
const SEEDS_002: [u64; 5] = [0, 1, 2, 3, 4];
const SCENARIOS_002: [&str; 4] = [
    "002_fixed_pose_hand.toml",
    "002_half_ellipse.toml",
    "002_sine.toml",
    "002_triangle.toml",
];

/// One 002 run: (scenario, controller, seed) → metrics.
type Runs002 = std::collections::HashMap<(&'static str, &'static str, u64), Metrics>;

/// Every 002 scenario × {ccc, secs} × [`SEEDS_002`] on the default plant, run once per test
/// binary (in parallel) and shared by the 002 tests.
fn runs_002() -> &'static Runs002 {
    static RUNS: std::sync::OnceLock<Runs002> = std::sync::OnceLock::new();
    RUNS.get_or_init(|| {
        let cases: Vec<(&'static str, &'static str, u64)> = SCENARIOS_002
            .iter()
            .flat_map(|s| ["ccc", "secs"].into_iter().map(move |c| (*s, c)))
            .flat_map(|(s, c)| SEEDS_002.into_iter().map(move |seed| (s, c, seed)))
            .collect();
        cases
            .par_iter()
            .map(|&(file, controller, seed)| ((file, controller, seed), run_one(file, controller, "", seed)))
            .collect()
    })
}

fn run_002(scenario: &'static str, controller: &'static str, seed: u64) -> &'static Metrics {
    &runs_002()[&(scenario, controller, seed)]
}

/// SECS's RMSE (m) at most `ratio` × CCC's.
fn assert_secs_within(what: &str, error: &str, secs: f64, ccc: f64, ratio: f64) {
    assert!(
        secs <= ratio * ccc,
        "{what}: {error} RMSE secs {:.3} mm vs ccc {:.3} mm (must be ≤ {ratio} ×)",
        secs * 1e3,
        ccc * 1e3
    );
}

/// How far ψ went beyond the safe band on either side (rad; 0 if it stayed inside).
fn excursion(m: &Metrics) -> f64 {
    let s = &m.swivel_rad;
    (s.max - s.band_max).max(s.band_min - s.min).max(0.0)
}

#[test]
fn ccc_and_secs_are_stable_on_every_002_experiment() {
    // Simulator II's divergence rule (tip error max > 25 mm, wall force max > 30 N, any end stop,
    // torque saturation in > 1 % of the cycles, a non-finite state), and beyond it: torque
    // saturation, the joint-velocity limit and chatter (sign-alternating steps ≥ 1 Nm) in at most
    // a trace of the cycles (0.1 %), and the tip error bounded by 10 mm.
    for scenario in SCENARIOS_002 {
        for controller in ["ccc", "secs"] {
            for seed in SEEDS_002 {
                let m = run_002(scenario, controller, seed);
                let what = format!("{scenario} {controller} seed {seed}");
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
fn secs_keeps_the_swivel_in_band_where_ccc_leaves_it_under_the_hand_at_a_fixed_pose() {
    // 002 Fig. 7: a 29 N push on the elbow, each way, at a fixed tip pose; band ±0.15 rad.
    for seed in SEEDS_002 {
        let ccc = run_002("002_fixed_pose_hand.toml", "ccc", seed);
        let secs = run_002("002_fixed_pose_hand.toml", "secs", seed);
        // Precondition: the push drives CCC's free null space out of the band for seconds
        // (measured 6.9–9.6 s).
        assert!(
            ccc.swivel_rad.time_outside_band_s >= 5.0,
            "seed {seed}: the hand keeps CCC in the band (outside {:.2} s, ψ ∈ [{:.3}, {:.3}]): the claim is not exercised",
            ccc.swivel_rad.time_outside_band_s,
            ccc.swivel_rad.min,
            ccc.swivel_rad.max
        );
        // Claim: SECS keeps ψ in [ψ_minf, ψ_maxf] (at most a trace of 0.05 s outside; measured 0,
        // ψ max 0.121–0.137 rad for a 0.15 rad edge).
        assert!(
            secs.swivel_rad.time_outside_band_s <= 0.05,
            "seed {seed}: SECS outside the band for {:.2} s (ψ ∈ [{:.3}, {:.3}])",
            secs.swivel_rad.time_outside_band_s,
            secs.swivel_rad.min,
            secs.swivel_rad.max
        );
        // 002: "the online Cartesian error and RCM constraint error converge": SECS's tip RMSE at
        // least 15 % below CCC's (measured 25–41 %) and its RCM RMSE at least 25 % below
        // (measured 38–41 %).
        let what = format!("seed {seed}");
        assert_secs_within(&what, "tip", secs.tip_error_m.rmse, ccc.tip_error_m.rmse, 0.85);
        assert_secs_within(&what, "RCM", secs.rcm_error_m.rmse, ccc.rcm_error_m.rmse, 0.75);
    }
}

#[test]
fn secs_constrains_the_swivel_and_tracks_better_than_ccc_on_the_002_teleoperation_tasks() {
    // 002 Fig. 8: half ellipse, sine, triangle (15 × 8 cm, 10 s per pass) with a 13 N hand on the
    // elbow one way, then the other; band ±0.15 rad, the swivel force from ±0.09 rad.
    for scenario in ["002_half_ellipse.toml", "002_sine.toml", "002_triangle.toml"] {
        let (mut ccc_out, mut secs_out) = (0.0, 0.0);
        for seed in SEEDS_002 {
            let ccc = run_002(scenario, "ccc", seed);
            let secs = run_002(scenario, "secs", seed);
            let what = format!("{scenario} seed {seed}");
            // Preconditions: the hand takes CCC out of the band (measured 2.6–19 s outside) and
            // drives SECS into the zone where its swivel force acts (ψ beyond ψ_maxf − ρ), so
            // F_ψ of Fig. 8 (b) is exercised.
            assert!(
                ccc.swivel_rad.time_outside_band_s >= 2.0,
                "{what}: CCC outside the band only {:.2} s: the claim is not exercised",
                ccc.swivel_rad.time_outside_band_s
            );
            let active = secs.swivel_rad.band_max - trocar_controllers::gains::SwivelGains::default().rho;
            assert!(
                secs.swivel_rad.max > active,
                "{what}: SECS ψ max {:.3} never reaches the swivel force's zone (> {active:.3})",
                secs.swivel_rad.max
            );
            // Claim: SECS constrains ψ to the band up to 0.02 rad (a third of ρ; measured ≤ 0.013
            // rad, the sine's; the paper's own F_ψ only acts once ψ is past the edge).
            assert!(
                excursion(secs) <= 0.02,
                "{what}: SECS ψ ∈ [{:.3}, {:.3}] leaves the band by {:.3} rad",
                secs.swivel_rad.min,
                secs.swivel_rad.max,
                excursion(secs)
            );
            // 002 (abstract): "the accuracy of tool tip is improved": SECS's tip RMSE at least 5 %
            // below CCC's (measured 8–20 %), and its RCM RMSE no worse (measured 5–18 % below).
            assert_secs_within(&what, "tip", secs.tip_error_m.rmse, ccc.tip_error_m.rmse, 0.95);
            assert_secs_within(&what, "RCM", secs.rcm_error_m.rmse, ccc.rcm_error_m.rmse, 1.0);
            ccc_out += ccc.swivel_rad.time_outside_band_s;
            secs_out += secs.swivel_rad.time_outside_band_s;
        }
        // Over the 5 seeds SECS spends at most a quarter of CCC's time outside the band
        // (measured: 0, 0.14 and 0.02 of it).
        assert!(
            secs_out <= 0.25 * ccc_out,
            "{scenario}: time outside the band over 5 seeds, secs {secs_out:.2} s vs ccc {ccc_out:.2} s"
        );
    }
}

/// `cargo test --release -p trocar-sim --test controller_claims print_the_002_table -- --ignored
/// --nocapture`: the 5-seed means of docs/controllers.md's 002 "Paper vs ours" table.
#[test]
#[ignore = "prints docs/controllers.md's 002 table"]
fn print_the_002_table() {
    for scenario in SCENARIOS_002 {
        for controller in ["ccc", "secs"] {
            let runs = SEEDS_002.map(|seed| run_002(scenario, controller, seed));
            eprintln!("{}", common::mean_row(&format!("{scenario} {controller}"), runs));
        }
    }
}
