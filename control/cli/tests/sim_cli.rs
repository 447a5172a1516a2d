//! `trocar-control sim scenarios/demo.toml --out DIR --duration 2` writes every output, and the
//! metrics parse; two CLI runs give the same metrics bytes.

use std::path::Path;
use std::process::Command;

fn run(out: &Path) {
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/demo.toml");
    let status = Command::new(env!("CARGO_BIN_EXE_trocar-control"))
        .arg("sim")
        .arg(&demo)
        .arg("--out")
        .arg(out)
        .args(["--duration", "2", "--quiet"])
        .status()
        .unwrap();
    assert!(status.success());
}

#[test]
fn sim_subcommand_writes_metrics_series_plots_and_snapshot() {
    let base = std::env::temp_dir().join(format!("trocar-sim-cli-{}", std::process::id()));
    let (a, b) = (base.join("a"), base.join("b"));
    run(&a);
    for f in [
        "metrics.json",
        "timeseries.csv",
        "errors.png",
        "path.png",
        "swivel.png",
        "plots.txt",
        "scenario.toml",
    ] {
        let meta = std::fs::metadata(a.join(f)).unwrap_or_else(|_| panic!("{f} missing"));
        assert!(meta.len() > 0, "{f} empty");
    }
    let text = std::fs::read_to_string(a.join("metrics.json")).unwrap();
    let m: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(m["scenario"], "demo");
    assert_eq!(m["cycles"], 2000);
    assert!(m["tip_error_m"]["rmse"].as_f64().unwrap().is_finite());
    assert!(m["rcm_error_m"]["max"].as_f64().unwrap() >= 0.0);
    assert_eq!(m["safety_events"].as_array().unwrap().len(), 10);
    let csv = std::fs::read_to_string(a.join("timeseries.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 400, "2 s at 200 Hz plus the header");
    let png = std::fs::read(a.join("errors.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    run(&b);
    assert_eq!(
        std::fs::read(a.join("metrics.json")).unwrap(),
        std::fs::read(b.join("metrics.json")).unwrap()
    );
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn sim_subcommand_reports_a_bad_scenario_by_field() {
    let dir = std::env::temp_dir().join(format!("trocar-sim-cli-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        "name = \"bad\"\nduration_s = 1.0\n[breathing]\nprofile = \"sine\"\namplitude_m = -1.0\n",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_trocar-control"))
        .arg("sim")
        .arg(&bad)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("breathing.amplitude_m: must be ≥ 0"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
