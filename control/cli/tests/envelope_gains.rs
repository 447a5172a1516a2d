//! Every gain set the project ships — each controller's defaults (the papers' gains) and every
//! tuned variant of `reproduce` (`EXPERIMENTS`), on the scenario `reproduce` runs it on — stays
//! stable in the hardware envelope (`envelope = "hardware"`: two cycles of command delay, the
//! low-end joint stiffness, +20 % payload error, twice the drive friction; docs/simulator.md §2).
//!
//! Stable = not divergent by the rule (`trocar_sim::sweep::divergence`: a tip error max
//! above 25 mm, a wall force max above 30 N, any joint end stop, or torque saturation in more
//! than 1 % of the cycles).
//! Gain sets whose fix is a controller's are listed in `KNOWN_FAILURES`; the test checks that
//! the failing set is *exactly* that list, so it fails when one is fixed (shorten the list) or a
//! new one appears.

use rayon::prelude::*;
use std::path::PathBuf;
use trocar_control::reproduce::EXPERIMENTS;
use trocar_sim::runner::run_with_controller;
use trocar_sim::scenario::Envelope;
use trocar_sim::sweep::divergence;
use trocar_sim::{RunOptions, Scenario};

/// (experiment id, variant label) that diverge in the envelope, with what the fix needs.
/// Measured with the papers' gains (Controllers II, docs/controllers.md): on the 000 line the
/// wall force peaks at 30.3–32.8 N (limit 30 N) at the path's abrupt stop (t ≈ 1.1 s) once the
/// command is two cycles late and the joints are soft — the teleoperator's stop has no
/// deceleration ramp, a scenario fix. The wrist-RBF variant (not the paper's network) also
/// diverged on the sine until its offset was bounded (`rbf_wrist_max_offset_m`, session 14). The helix entries of Simulator II's list are fixed (the 000 helix plays
/// at a speed the arm can reach). On `goals_vision` (the trocar estimate as the pipeline delivers
/// it) the pose controllers at 002's orientation stiffness diverge already without the envelope —
/// the shaft drags the trocar it aims at (docs/controllers.md, "The vision loop"; pinned in
/// goals.rs); `secs (vision loop)` is the gain set that holds there.
const KNOWN_FAILURES: &[(&str, &str)] = &[
    ("000_line", "decoupled"),
    ("000_line", "neural-admittance"),
    ("000_line", "neural-admittance (compensator off)"),
    ("000_line", "neural-admittance (unscaled inputs)"),
    ("000_line", "neural-admittance (wrist RBF)"),
    ("goals_vision", "ccc"),
    ("goals_vision", "secs"),
    ("goals_vision", "secs (fast adaptation)"),
];

fn in_envelope(file: &str) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios")
        .join(file);
    let s = Scenario::from_file(&path).unwrap();
    let mut spec = s.spec.clone();
    spec.envelope = Envelope::Hardware;
    Scenario::from_spec(spec, s.source.clone(), &s.base_dir).unwrap()
}

#[test]
fn every_shipped_gain_set_stays_stable_in_the_hardware_envelope() {
    let cases: Vec<(&str, &str, &str, &str, &str)> = EXPERIMENTS
        .iter()
        .flat_map(|e| {
            e.controllers
                .iter()
                .map(move |v| (e.id, e.scenario, v.label, v.name, v.gains))
        })
        .collect();
    // Precondition: the defaults of all six paper controllers are among them.
    for name in ["decoupled", "neural-admittance", "dcac", "ihrcc", "ccc", "secs"] {
        assert!(
            cases.iter().any(|c| c.3 == name && c.4.is_empty()),
            "{name}'s defaults are not run"
        );
    }
    let results: Vec<(String, String, Vec<&'static str>, String)> = cases
        .par_iter()
        .map(|(id, file, label, name, gains)| {
            let scenario = in_envelope(file);
            let table: Option<toml::Table> = (!gains.is_empty()).then(|| gains.parse().unwrap());
            let mut c = trocar_controllers::registry::build(name, table.as_ref(), scenario.nominal.clone()).unwrap();
            let m = run_with_controller(&scenario, c.as_mut(), &RunOptions::default())
                .unwrap()
                .metrics;
            let sat = m
                .safety_events
                .iter()
                .find(|e| e.name == "torque_saturation")
                .map_or(0, |e| e.cycles);
            let line = format!(
                "{id} / {label}: tip max {:.1} mm, wall force max {:.1} N, saturation {:.2} % of cycles",
                m.tip_error_m.max * 1e3,
                m.wall_force_n.max,
                100.0 * sat as f64 / m.cycles.max(1) as f64
            );
            (id.to_string(), label.to_string(), divergence(&m), line)
        })
        .collect();
    let mut failing = Vec::new();
    for (id, label, why, line) in &results {
        eprintln!(
            "{line}{}",
            if why.is_empty() {
                String::new()
            } else {
                format!("  DIVERGENT: {why:?}")
            }
        );
        if !why.is_empty() {
            failing.push((id.clone(), label.clone()));
        }
    }
    let mut known: Vec<(String, String)> = KNOWN_FAILURES
        .iter()
        .map(|(i, l)| (i.to_string(), l.to_string()))
        .collect();
    known.sort();
    failing.sort();
    assert_eq!(
        failing, known,
        "the gain sets that diverge in the hardware envelope differ from KNOWN_FAILURES"
    );
}
