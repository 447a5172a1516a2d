#![allow(clippy::needless_range_loop)]
//! The `trocar-vision` binary: `detect --json` on rendered images, bad inputs, and the
//! cross-check against opencv-contrib-python on the same images.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use trocar_vision::board::BoardSpec;
use trocar_vision::dataset::{self, Sequence, View};
use trocar_vision::render::Effects;

const BIN: &str = env!("CARGO_BIN_EXE_trocar-vision");

fn render_set(dir: &Path, views: &[View]) -> dataset::GroundTruth {
    let fx = |i: usize| Effects {
        noise_sigma: 2.0,
        blur_sigma_px: 0.6,
        seed: i as u64,
        ..Effects::default()
    };
    dataset::write_dataset(
        dir,
        &dataset::camera_720p(),
        &BoardSpec::default_grid(),
        None,
        Sequence::Views(views),
        4,
        &fx,
    )
    .unwrap()
}

fn detect_json(dir: &Path, images: &[PathBuf]) -> (i32, serde_json::Value, String) {
    let out = Command::new(BIN)
        .args(["detect", "--json", "--board"])
        .arg(dir.join("board.toml"))
        .arg("--intrinsics")
        .arg(dir.join("intrinsics.yaml"))
        .args(images)
        .output()
        .unwrap();
    let v = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (
        out.status.code().unwrap_or(-1),
        v,
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn detect_json_prints_ids_pose_reprojection_and_trocar_matching_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let gt = render_set(dir.path(), &[View::new(0.4, 30.0, 45.0)]);
    let (code, v, err) = detect_json(dir.path(), &[dir.path().join("frame_00000.png")]);
    assert_eq!(code, 0, "{err}");
    let r = &v[0];
    assert_eq!(r["ids"].as_array().unwrap().len(), 35);
    assert!(r["reprojection_error_px"].as_f64().unwrap() < 0.5);
    let t: Vec<Vec<f64>> = serde_json::from_value(r["t_cam_board"].clone()).unwrap();
    for i in 0..3 {
        assert!(
            (t[i][3] - gt.frames[0].t_cam_board[i][3]).abs() < 1e-3,
            "translation row {i}"
        );
    }
    let p: Vec<f64> = serde_json::from_value(r["trocar_cam_m"].clone()).unwrap();
    let e = (0..3)
        .map(|i| (p[i] - gt.frames[0].trocar_cam_m[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(e < 1e-3, "trocar error {e} m");
}

#[test]
fn bad_inputs_give_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    render_set(dir.path(), &[View::new(0.4, 0.0, 0.0)]);
    // Empty file, unreadable file, missing board (blank image).
    let empty = dir.path().join("empty.png");
    std::fs::write(&empty, b"").unwrap();
    let junk = dir.path().join("junk.png");
    std::fs::write(&junk, b"garbage").unwrap();
    let blank = dir.path().join("blank.png");
    let img = opencv::core::Mat::new_rows_cols_with_default(720, 1280, opencv::core::CV_8UC1, 200.into()).unwrap();
    opencv::imgcodecs::imwrite_def(&blank, &img).unwrap();
    let (code, v, _) = detect_json(
        dir.path(),
        &[
            empty.clone(),
            junk.clone(),
            blank.clone(),
            dir.path().join("frame_00000.png"),
        ],
    );
    assert_eq!(code, 3, "some images failed");
    let errs: Vec<String> = (0..3)
        .map(|i| v[i]["error"].as_str().unwrap_or("").to_string())
        .collect();
    assert!(
        errs[0].contains("empty.png") && errs[0].contains("unreadable or empty"),
        "{}",
        errs[0]
    );
    assert!(errs[1].contains("junk.png"), "{}", errs[1]);
    assert!(errs[2].contains("board not found"), "{}", errs[2]);
    assert_eq!(v[3]["ok"], true);
    // Wrong intrinsics file: exit 1 with the file and field named.
    let bad = dir.path().join("bad.yaml");
    std::fs::write(
        &bad,
        "image_width: 1280\nimage_height: 720\ncamera_matrix:\n  data: [1, 2, 3]\n",
    )
    .unwrap();
    let out = Command::new(BIN)
        .args(["detect", "--board"])
        .arg(dir.path().join("board.toml"))
        .arg("--intrinsics")
        .arg(&bad)
        .arg(&blank)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr.contains("bad.yaml") && stderr.contains("camera_matrix"),
        "{stderr}"
    );
}

#[test]
fn crosscheck_against_opencv_contrib_python_same_ids_and_poses() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let python = root.join(".venv/bin/python");
    assert!(
        python.is_file(),
        "{} missing: create the project venv and `.venv/bin/pip install 'opencv-contrib-python-headless==4.10.0.84'`",
        python.display()
    );
    let dir = tempfile::tempdir().unwrap();
    let views = [
        View::new(0.3, 0.0, 0.0),
        View::new(0.4, 40.0, 30.0),
        View::new(0.6, 55.0, 120.0),
        View::new(0.8, 20.0, 200.0),
    ];
    let gt = render_set(dir.path(), &views);
    let images: Vec<PathBuf> = gt.frames.iter().map(|f| dir.path().join(&f.file)).collect();
    let (code, v, err) = detect_json(dir.path(), &images);
    assert_eq!(code, 0, "{err}");
    let json = dir.path().join("rust.json");
    std::fs::write(&json, serde_json::to_string(&v).unwrap()).unwrap();
    let out = Command::new(&python)
        .arg(root.join("scripts/vision/crosscheck.py"))
        .arg("--dataset")
        .arg(dir.path())
        .arg("--rust-json")
        .arg(&json)
        // `detect` publishes the edge-refined pose (0.004–0.05 mm from the truth here) while the
        // Python side is OpenCV's corner pipeline (0.08–1.12 mm at 0.3–0.8 m): their difference
        // is Python's own error, so the 1 mm default would fail on OpenCV's error at 0.8 m.
        .args(["--max-translation-mm", "1.5"])
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    eprintln!("{stdout}");
    assert_ne!(
        out.status.code(),
        Some(2),
        "cross-check setup problem (install opencv-contrib-python-headless into .venv): {stderr}"
    );
    assert_eq!(
        out.status.code(),
        Some(0),
        "Rust and OpenCV-Python disagree:\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("\"same_ids\": true"));
}

#[test]
fn run_writes_stats_json_with_tracking_and_sub_half_millimetre_trocar_error() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = common::synthetic_run_config(
        dir.path(),
        "stats",
        "frames = 30\nrealtime = false\nsupersample = 2",
        "",
    );
    let stats_path = dir.path().join("stats.json");
    let out = Command::new(BIN)
        .args(["run", "--config"])
        .arg(&cfg)
        .arg("--stats")
        .arg(&stats_path)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("vision: 30 frames in"), "one-line summary: {stderr}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&stats_path).unwrap()).unwrap();
    for k in [
        "frames",
        "tracking",
        "lost",
        "errors",
        "duration_s",
        "fps",
        "processing_ms",
        "trocar_error_mm",
    ] {
        assert!(v.get(k).is_some(), "stats.json lacks `{k}`: {v}");
    }
    for k in ["p50", "p99", "max"] {
        assert!(v["processing_ms"][k].is_number(), "processing_ms.{k}: {v}");
    }
    for k in ["p50", "p95", "max", "n"] {
        assert!(v["trocar_error_mm"][k].is_number(), "trocar_error_mm.{k}: {v}");
    }
    assert_eq!(v["frames"], 30);
    assert!(v["tracking"].as_u64().unwrap() > 0, "{v}");
    // Every tracked pose was refined or fell back; 1 s is too short to learn a breath.
    let e = &v["estimation"];
    let (refined, fell_back) = (e["refined"].as_u64().unwrap(), e["refine_fallbacks"].as_u64().unwrap());
    assert!(
        refined + fell_back >= v["tracking"].as_u64().unwrap() && refined > 0,
        "{v}"
    );
    let scales = e["noise_scale"].as_array().unwrap();
    assert!(
        scales.len() == 3 && scales.iter().all(|s| s.as_f64().unwrap() >= 1.0),
        "{v}"
    );
    assert_eq!(v["breathing_model_frames"], 0, "{v}");
    let p50 = v["trocar_error_mm"]["p50"].as_f64().unwrap();
    eprintln!("stats: {v}");
    assert!(p50 < 0.5, "trocar error p50 {p50} mm");
}

/// The command line as docs/vision.md writes it (`--trocar x,y,z`, a negative first value
/// included) moves the reported trocar by exactly the offset; a malformed one and a missing
/// intrinsics file give one clear error, each cause printed once.
#[test]
fn the_documented_trocar_form_works_and_errors_print_each_cause_once() {
    let dir = tempfile::tempdir().unwrap();
    render_set(dir.path(), &[View::new(0.4, 0.0, 0.0)]);
    let image = dir.path().join("frame_00000.png");
    let detect = |trocar: &str, intrinsics: &Path| {
        Command::new(BIN)
            .args(["detect", "--board"])
            .arg(dir.path().join("board.toml"))
            .arg("--intrinsics")
            .arg(intrinsics)
            .args(["--trocar", trocar, "--json"])
            .arg(&image)
            .output()
            .unwrap()
    };
    let intrinsics = dir.path().join("intrinsics.yaml");
    let trocar_of = |out: &std::process::Output| -> Vec<f64> {
        assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        serde_json::from_value(v[0]["trocar_cam_m"].clone()).unwrap()
    };
    let origin = trocar_of(&detect("0,0,0", &intrinsics));
    let moved = trocar_of(&detect("-0.01,0.02,-0.04", &intrinsics));
    let shift = (0..3).map(|i| (moved[i] - origin[i]).powi(2)).sum::<f64>().sqrt();
    let expected = (0.01f64.powi(2) + 0.02f64.powi(2) + 0.04f64.powi(2)).sqrt();
    assert!(
        (shift - expected).abs() < 1e-9,
        "the offset moved the trocar {shift} m, not {expected} m"
    );

    let bad = detect("0.1,0.2", &intrinsics);
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--trocar") && stderr.contains("x,y,z"), "{stderr}");

    let missing = detect("0,0,0", &dir.path().join("no-such.yaml"));
    let stderr = String::from_utf8_lossy(&missing.stderr);
    assert_eq!(missing.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("no-such.yaml"), "{stderr}");
    // ENOENT's text, as the OS error in the message.
    let os_text = "No such file or directory";
    assert_eq!(
        stderr.matches(os_text).count(),
        1,
        "the OS error must appear once: {stderr}"
    );
}
