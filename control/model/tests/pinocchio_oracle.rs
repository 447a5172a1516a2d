//! The robot model equals Pinocchio (the reference library) on 200 random states of the
//! shipped LWR4+ and of a second, differently built arm (rpy origins, unaligned axes, rotated
//! inertial frames, a fixed joint mid-chain, a side branch, a prismatic and a continuous joint).
//!
//! Pinocchio runs in the project venv (`.venv`, made by the README's test command) through
//! `scripts/oracle/pinocchio_oracle.py`; set `TROCAR_PYTHON` to use another interpreter.

use nalgebra::{SMatrix, SVector, Vector3};
use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;
use trocar_model::{Chain, Data, ExternalWrench, LoadOptions, Model};

const SAMPLES: usize = 200;
/// Agreement required, relative to the size of each quantity.
const RELATIVE_TOLERANCE: f64 = 1e-9;

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .ancestors()
        .nth(2)
        .unwrap()
        .to_path_buf()
}

fn python() -> PathBuf {
    if let Ok(p) = std::env::var("TROCAR_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = workspace().join(".venv/bin/python");
    assert!(
        venv.exists(),
        "Pinocchio oracle needs the project venv at {} (the README's test command creates it: scripts/test-all.sh)",
        venv.display()
    );
    venv
}

fn oracle(urdf: &str, tip: &str, elbow_link: &str, seed: u64) -> Value {
    let out = std::env::temp_dir().join(format!("trocar-oracle-{}-{seed}-{}.json", std::process::id(), tip));
    let status = Command::new(python())
        .arg(workspace().join("scripts/oracle/pinocchio_oracle.py"))
        .args(["--urdf", urdf, "--tip", tip, "--elbow-link", elbow_link])
        .args(["--samples", &SAMPLES.to_string(), "--seed", &seed.to_string(), "--out"])
        .arg(&out)
        .status()
        .expect("run the Pinocchio oracle script");
    assert!(status.success(), "Pinocchio oracle failed for {urdf}");
    let text = std::fs::read_to_string(&out).unwrap();
    let _ = std::fs::remove_file(&out);
    serde_json::from_str(&text).unwrap()
}

fn vector<const N: usize>(v: &Value) -> SVector<f64, N> {
    let a = v.as_array().unwrap();
    assert_eq!(a.len(), N);
    SVector::from_fn(|i, _| a[i].as_f64().unwrap())
}

fn matrix<const R: usize, const C: usize>(v: &Value) -> SMatrix<f64, R, C> {
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), R);
    SMatrix::from_fn(|r, c| rows[r][c].as_f64().unwrap())
}

fn vec3(v: &Value) -> Vector3<f64> {
    vector::<3>(v)
}

/// Max-norm difference relative to the reference's size.
fn assert_close<const R: usize, const C: usize>(
    what: &str,
    sample: usize,
    ours: &SMatrix<f64, R, C>,
    reference: &SMatrix<f64, R, C>,
) {
    let scale = reference.abs().max().max(1.0);
    let err = (ours - reference).abs().max();
    assert!(err <= RELATIVE_TOLERANCE * scale, "sample {sample}: {what} differs from Pinocchio by {err:.3e} (scale {scale:.3e})\nours {ours}\npinocchio {reference}");
}

fn compare_with_pinocchio(urdf: &str, base: &str, tip: &str, elbow_link: &str, seed: u64) {
    let reference = oracle(urdf, tip, elbow_link, seed);
    let chain = Chain::from_urdf_file(urdf, base, tip, &LoadOptions::default()).unwrap();
    let model: Model<7> = chain.to_model().unwrap();
    let names: Vec<String> = reference["joint_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    assert_eq!(model.joint_names, names, "joint order base → tip");
    let mut data = Data::<7>::new();
    let samples = reference["samples"].as_array().unwrap();
    assert_eq!(samples.len(), SAMPLES);
    for (k, s) in samples.iter().enumerate() {
        let q = vector::<7>(&s["q"]);
        let qd = vector::<7>(&s["qd"]);
        let qdd = vector::<7>(&s["qdd"]);
        let tau = vector::<7>(&s["tau"]);

        model.forward_kinematics(&mut data, &q);
        let fk = model.tip_placement(&data);
        let fk_ref = matrix::<4, 4>(&s["fk_tip"]);
        let mut fk_ours = SMatrix::<f64, 4, 4>::identity();
        fk_ours.fixed_view_mut::<3, 3>(0, 0).copy_from(&fk.rot);
        fk_ours.fixed_view_mut::<3, 1>(0, 3).copy_from(&fk.trans);
        assert_close("FK of the tip", k, &fk_ours, &fk_ref);
        for (i, frame) in s["joint_frames"].as_array().unwrap().iter().enumerate() {
            let x = &data.placements[i];
            let r = matrix::<4, 4>(frame);
            let rot: SMatrix<f64, 3, 3> = r.fixed_view::<3, 3>(0, 0).into();
            let trans: SMatrix<f64, 3, 1> = r.fixed_view::<3, 1>(0, 3).into();
            assert_close(&format!("FK of joint {i}"), k, &x.rot, &rot);
            assert_close(&format!("FK of joint {i}"), k, &x.trans, &trans);
        }
        assert_close(
            "tip Jacobian",
            k,
            &model.tip_jacobian(&data),
            &matrix::<6, 7>(&s["jacobian_tip"]),
        );
        let bias = model.frame_jdot_qdot(&mut data, &q, &qd, model.tip_frame());
        assert_close("J̇q̇ of the tip", k, &bias, &vector::<6>(&s["jdot_qdot_tip"]));
        assert_close(
            "mass matrix",
            k,
            &model.crba(&mut data, &q),
            &matrix::<7, 7>(&s["mass"]),
        );
        assert_close(
            "gravity",
            k,
            &model.gravity_torque(&mut data, &q),
            &vector::<7>(&s["gravity"]),
        );
        assert_close(
            "nle = C q̇ + g",
            k,
            &model.nle(&mut data, &q, &qd),
            &vector::<7>(&s["nle"]),
        );
        let c = model.coriolis_matrix(&mut data, &q, &qd);
        assert_close("C q̇", k, &(c * qd), &vector::<7>(&s["coriolis_qd"]));
        assert_close(
            "RNEA",
            k,
            &model.rnea(&mut data, &q, &qd, &qdd),
            &vector::<7>(&s["rnea"]),
        );
        let zero = SVector::<f64, 7>::zeros();
        let aba0 = model.forward_dynamics(&mut data, &q, &qd, &zero, &[]).unwrap();
        assert_close("forward dynamics, τ = 0", k, &aba0, &vector::<7>(&s["aba_zero_torque"]));

        // Forward dynamics with the sample's torque and forces on the elbow link and the tip.
        model.forward_kinematics(&mut data, &q);
        let wrenches: Vec<ExternalWrench> = s["ext_forces"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| {
                let frame = model.frame_id(f["link"].as_str().unwrap()).unwrap();
                let point = model.frame_placement(&data, frame).apply(&vec3(&f["point_local"]));
                let body = model.frame_body(frame).expect("forces act on moving links");
                ExternalWrench::force_at(body, point, vec3(&f["force_world"]))
            })
            .collect();
        let aba = model.forward_dynamics(&mut data, &q, &qd, &tau, &wrenches).unwrap();
        assert_close(
            "forward dynamics with external forces",
            k,
            &aba,
            &vector::<7>(&s["aba"]),
        );
    }
}

#[test]
fn lwr4plus_equals_pinocchio_on_200_random_states() {
    let urdf = workspace().join("control/robots/lwr4plus.urdf");
    compare_with_pinocchio(urdf.to_str().unwrap(), "lwr_base", "tool_tip", "lwr_link_4", 11);
}

#[test]
fn oracle_arm_with_rpy_origins_fixed_midjoint_prismatic_and_continuous_equals_pinocchio() {
    let urdf = workspace().join("control/model/tests/data/urdf/oracle_arm.urdf");
    compare_with_pinocchio(urdf.to_str().unwrap(), "base", "tip", "link3", 12);
}
