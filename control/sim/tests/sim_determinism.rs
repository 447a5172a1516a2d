//! Same scenario and seed → the same bytes in metrics.json (and the time series); another seed
//! → different bytes (the noise really is seeded).

use std::path::Path;
use trocar_sim::metrics::timeseries_csv;
use trocar_sim::{run_scenario, RunOptions, Scenario};

fn demo() -> Scenario {
    Scenario::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/demo.toml")).unwrap()
}

#[test]
fn two_runs_with_the_same_seed_give_identical_bytes() {
    let s = demo();
    let options = RunOptions {
        duration_s: Some(4.0),
        ..RunOptions::default()
    };
    let a = run_scenario(&s, &options).unwrap();
    let b = run_scenario(&s, &options).unwrap();
    assert_eq!(a.metrics.to_json().as_bytes(), b.metrics.to_json().as_bytes());
    assert_eq!(timeseries_csv(&a.rows), timeseries_csv(&b.rows));
    assert_eq!(a.metrics.cycles, 4000);

    let c = run_scenario(
        &s,
        &RunOptions {
            seed: Some(s.spec.seed + 1),
            ..options
        },
    )
    .unwrap();
    assert_ne!(a.metrics.to_json(), c.metrics.to_json(), "the seed changes nothing");
}
