//! Every gain set the project ships — each controller's defaults (the papers' gains) and every
//! tuned variant of `reproduce` (`EXPERIMENTS`), on the scenario `reproduce` runs it on — is
//! stable: on the default plant without exception (every row of docs/results.md), and in the
//! hardware envelope (`envelope = "hardware"`: two cycles of command delay, the low-end joint
//! stiffness, +20 % payload error, twice the drive friction; docs/simulator.md §2) but for
//! `KNOWN_FAILURES`.
//!
//! Stable = not divergent by the rule (`trocar_sim::sweep::divergence`: a tip error max
//! above 25 mm, a wall force max above 30 N, any joint end stop, or torque saturation in more
//! than 1 % of the cycles).
//! Gain sets whose fix is a controller's are listed in `KNOWN_FAILURES`; the test checks that
//! the failing set is *exactly* that list, so it fails when one is fixed (shorten the list) or a
//! new one appears. An experiment's own `known_failures` (reported apart in docs/results.md)
//! must still diverge on the default plant: the report's "known failure" must be one.

use rayon::prelude::*;
use std::path::PathBuf;
use trocar_control::reproduce::EXPERIMENTS;
use trocar_sim::metrics::Metrics;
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
/// at a speed the arm can reach). An experiment's `known_failures` (the pose controllers at 002's
/// orientation stiffness on `goals_vision`, which diverge already without the envelope; pinned in
/// goals.rs) are not shipped gain sets there and are not run.
const KNOWN_FAILURES: &[(&str, &str)] = &[
    ("000_line", "decoupled"),
    ("000_line", "neural-admittance"),
    ("000_line", "neural-admittance (compensator off)"),
    ("000_line", "neural-admittance (unscaled inputs)"),
    ("000_line", "neural-admittance (wrist RBF)"),
];

fn scenario(file: &str, envelope: Envelope) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios")
        .join(file);
    let s = Scenario::from_file(&path).unwrap();
    let mut spec = s.spec.clone();
    spec.envelope = envelope;
    Scenario::from_spec(spec, s.source.clone(), &s.base_dir).unwrap()
}

/// One gain set on one scenario file.
fn run(file: &str, name: &str, gains: &str, envelope: Envelope) -> Metrics {
    let scenario = scenario(file, envelope);
    let table: Option<toml::Table> = (!gains.is_empty()).then(|| gains.parse().unwrap());
    let mut c = trocar_controllers::registry::build(name, table.as_ref(), scenario.nominal.clone()).unwrap();
    run_with_controller(&scenario, c.as_mut(), &RunOptions::default())
        .unwrap()
        .metrics
}

#[test]
fn every_row_of_the_results_is_stable_and_every_known_failure_diverges_on_the_default_plant() {
    // (experiment, label, registry name, gains, reported as a known failure)
    let cases: Vec<(&str, &str, &str, &str, &str, bool)> = EXPERIMENTS
        .iter()
        .flat_map(|e| {
            let rows = e
                .controllers
                .iter()
                .map(move |v| (e.id, e.scenario, v.label, v.name, v.gains, false));
            let failures = e
                .known_failures
                .iter()
                .map(move |v| (e.id, e.scenario, v.label, v.name, v.gains, true));
            rows.chain(failures)
        })
        .collect();
    assert!(
        cases.iter().any(|c| c.5),
        "no known failure is reported: drop this half of the test"
    );
    let wrong: Vec<String> = cases
        .par_iter()
        .filter_map(|&(id, file, label, name, gains, known_failure)| {
            let why = divergence(&run(file, name, gains, Envelope::None));
            match (known_failure, why.is_empty()) {
                (false, false) => Some(format!("{id} / {label}: a results row diverges: {why:?}")),
                (true, true) => Some(format!(
                    "{id} / {label}: a known failure no longer diverges: move it to the results"
                )),
                _ => None,
            }
        })
        .collect();
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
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
            let m = run(file, name, gains, Envelope::Hardware);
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
