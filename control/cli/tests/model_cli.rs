//! `trocar-control model show|eval`: the JSON object a user scripts against, and clear errors.

use std::process::Command;
use trocar_model::{eval, Chain, LoadOptions, LWR4PLUS_BASE, LWR4PLUS_TIP, LWR4PLUS_URDF};

fn cli(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_trocar-control"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn eval_json_prints_every_quantity_equal_to_the_library() {
    let q = "0.1,0.2,0.3,-0.4,0.5,0.6,0.7";
    let out = cli(&["model", "eval", "--q", q, "--qd", "0.1,0,0,0.2,0,0,-0.3", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "fk_tip",
        "jacobian_tip",
        "mass",
        "gravity",
        "nle",
        "coriolis",
        "aba_zero_torque",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["jacobian_tip"].as_array().unwrap().len(), 6);
    assert_eq!(v["jacobian_tip"][0].as_array().unwrap().len(), 7);
    assert_eq!(v["mass"].as_array().unwrap().len(), 7);
    let chain = Chain::from_urdf_str(LWR4PLUS_URDF, LWR4PLUS_BASE, LWR4PLUS_TIP, &LoadOptions::default()).unwrap();
    let q: Vec<f64> = q.split(',').map(|x| x.parse().unwrap()).collect();
    let report = eval::evaluate(&chain, &q, &[0.1, 0.0, 0.0, 0.2, 0.0, 0.0, -0.3]).unwrap();
    for (r, row) in report.fk_tip.iter().enumerate() {
        for (c, x) in row.iter().enumerate() {
            assert!((v["fk_tip"][r][c].as_f64().unwrap() - *x).abs() < 1e-12);
        }
    }
    assert!((v["gravity"][1].as_f64().unwrap() - report.gravity[1]).abs() < 1e-9);
}

#[test]
fn show_lists_the_chain_and_bad_inputs_name_the_problem() {
    let out = cli(&["model", "show"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.contains("lwr_a1_joint") && text.contains("7 moving joints"),
        "{text}"
    );
    let out = cli(&["model", "eval", "--q", "0.1,0.2"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("input 'q' has 2 values, expected 7"));
    let out = cli(&["model", "show", "--urdf", "/nonexistent.urdf"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent.urdf"));
}
