//! The command lines of docs/vision.md `## Commands`, run as written (placeholders filled in),
//! so the doc and the program cannot drift apart; and each error cause printed once.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_trocar-vision");

/// The lines of the first fenced block after `## Commands` that start with `trocar-vision`,
/// without the trailing `# comment`.
fn documented_commands() -> Vec<String> {
    let doc = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/vision.md");
    let text = std::fs::read_to_string(&doc).unwrap();
    let section = text
        .split("\n## Commands")
        .nth(1)
        .expect("docs/vision.md has `## Commands`");
    let block = section.split("```").nth(1).expect("a fenced block under `## Commands`");
    block
        .lines()
        .map(|l| l.split(" #").next().unwrap().trim().to_string())
        .filter(|l| l.starts_with("trocar-vision "))
        .collect()
}

/// The arguments of a documented line with every `[optional group]` either kept (brackets
/// removed) or dropped.
fn expand(line: &str, keep_optional: bool) -> Vec<String> {
    let mut out = Vec::new();
    let mut depth = 0;
    for tok in line.split_whitespace().skip(1) {
        let opens = tok.starts_with('[');
        let closes = tok.ends_with(']');
        if opens {
            depth += 1;
        }
        let t = tok.trim_start_matches('[').trim_end_matches(']');
        if (depth == 0 || keep_optional) && !t.is_empty() {
            out.push(t.to_string());
        }
        if closes {
            depth -= 1;
        }
    }
    assert_eq!(depth, 0, "unbalanced [] in `{line}`");
    out
}

/// Fills the placeholders: DIR, IMAGE..., x,y,z (the trocar), vision.toml / stats.json are
/// relative to `cwd`.
fn fill(args: &[String], set: &str, images: &[String], trocar: &str) -> Vec<String> {
    let mut out = Vec::new();
    for a in args {
        match a.as_str() {
            "IMAGE..." => out.extend(images.iter().cloned()),
            "x,y,z" => out.push(trocar.to_string()),
            _ => out.push(a.replace("DIR", set)),
        }
    }
    out
}

fn run(cwd: &Path, args: &[String]) -> Output {
    let out = Command::new(BIN).current_dir(cwd).args(args).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "`trocar-vision {}` failed:\n{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn frames(dir: &Path) -> Vec<String> {
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("ground_truth.json")).unwrap()).unwrap();
    gt["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| dir.join(f["file"].as_str().unwrap()).display().to_string())
        .collect()
}

fn check_trocar(report: &serde_json::Value, trocar: [f64; 3]) {
    for r in report.as_array().unwrap() {
        assert_eq!(r["ok"], true, "{r}");
        let t: Vec<Vec<f64>> = serde_json::from_value(r["t_cam_board"].clone()).unwrap();
        let p: Vec<f64> = serde_json::from_value(r["trocar_cam_m"].clone()).unwrap();
        for i in 0..3 {
            let want = t[i][3] + (0..3).map(|j| t[i][j] * trocar[j]).sum::<f64>();
            assert!((p[i] - want).abs() < 1e-9, "trocar_cam_m[{i}] {} vs T·x {want}", p[i]);
        }
    }
}

#[test]
fn the_documented_command_lines_run_as_written() {
    let cmds = documented_commands();
    let find = |sub: &str| {
        cmds.iter()
            .find(|c| c.starts_with(&format!("trocar-vision {sub} ")))
            .unwrap_or_else(|| panic!("no `trocar-vision {sub}` line in docs/vision.md: {cmds:?}"))
            .clone()
    };
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    // A trocar offset that is not the default, so the output shows it was used.
    let trocar = [0.05, -0.02, 0.01];
    let trocar_arg = "0.05,-0.02,0.01";
    for keep in [false, true] {
        let set = if keep { "full" } else { "minimal" };
        run(cwd, &fill(&expand(&find("render"), keep), set, &[], trocar_arg));
        let images = frames(&cwd.join(set));
        // Without options: the default grid of render (0.4 m × tilts 0,30 × axes 0,90 = 3
        // views); with them, the breathing sequence the doc asks for.
        let expected = if keep { 120 } else { 3 };
        assert_eq!(images.len(), expected, "render {set}");
        let detect = fill(&expand(&find("detect"), keep), set, &images, trocar_arg);
        let out = run(cwd, &detect);
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(report.as_array().unwrap().len(), expected);
        if keep {
            check_trocar(&report, trocar);
            // The space-separated form gives the same result.
            let spaced: Vec<String> = detect
                .iter()
                .flat_map(|a| {
                    if a == trocar_arg {
                        a.split(',').map(String::from).collect()
                    } else {
                        vec![a.clone()]
                    }
                })
                .collect();
            let out2 = run(cwd, &spaced);
            assert_eq!(out.stdout, out2.stdout, "`--trocar x y z` differs from `x,y,z`");
        }
    }
    // `run --config vision.toml [--stats stats.json]`: a short synthetic run.
    std::fs::write(
        cwd.join("cam.yaml"),
        trocar_vision::dataset::camera_720p().to_ros_yaml("cam"),
    )
    .unwrap();
    std::fs::write(
        cwd.join("transport.toml"),
        format!(
            "[iceoryx2]\nservice_prefix = \"trocar-vision-docs-{}\"\n",
            std::process::id()
        ),
    )
    .unwrap();
    std::fs::write(
        cwd.join("vision.toml"),
        format!(
            "intrinsics = \"cam.yaml\"\ntransport = \"transport.toml\"\n[source]\nkind = \"synthetic\"\nframes = 5\n\
             realtime = false\nsupersample = 2\n[board]\n{}\n[overlay]\nwindow = \"off\"\n",
            trocar_vision::board::BoardSpec::default_grid().to_toml()
        ),
    )
    .unwrap();
    for keep in [false, true] {
        let out = run(cwd, &expand(&find("run"), keep));
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("ready vision tracking frame="),
            "the ready line"
        );
    }
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cwd.join("stats.json")).unwrap()).unwrap();
    assert_eq!(stats["frames"], 5);
}

#[test]
fn trocar_then_images_and_wrong_counts() {
    // `--trocar x,y,z IMAGE`: the image is not taken for a coordinate.
    let dir = tempfile::tempdir().unwrap();
    let gt = trocar_vision::dataset::write_dataset(
        dir.path(),
        &trocar_vision::dataset::camera_720p(),
        &trocar_vision::board::BoardSpec::default_grid(),
        None,
        trocar_vision::dataset::Sequence::Views(&[trocar_vision::dataset::View::new(0.4, 20.0, 10.0)]),
        2,
        &|_| trocar_vision::render::Effects::default(),
    )
    .unwrap();
    let img = dir.path().join(&gt.frames[0].file);
    for form in [vec!["0.05,-0.02,0.01"], vec!["0.05", "-0.02", "0.01"]] {
        let out = Command::new(BIN)
            .arg("detect")
            .arg("--board")
            .arg(dir.path().join("board.toml"))
            .arg("--intrinsics")
            .arg(dir.path().join("intrinsics.yaml"))
            .arg("--json")
            .arg("--trocar")
            .args(&form)
            .arg(&img)
            .output()
            .unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "{form:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v.as_array().unwrap().len(), 1);
        check_trocar(&v, [0.05, -0.02, 0.01]);
    }
}

/// `detect --board b.toml --intrinsics i.yaml --trocar <value> [tail…]`: exit code and stderr.
fn detect_with_trocar(value: &str, tail: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(BIN)
        .args([
            "detect",
            "--board",
            "b.toml",
            "--intrinsics",
            "i.yaml",
            "--trocar",
            value,
        ])
        .args(tail)
        .output()
        .unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into())
}

#[test]
fn trocar_needs_three_finite_values_and_says_so() {
    for (value, tail, want) in [
        (
            "0.1,0.2",
            &["x.png"][..],
            "--trocar: `x.png` is not a number; needs 3 values",
        ),
        (
            "0.1,0.2",
            &["--json", "x.png"][..],
            "--trocar: needs 3 values x,y,z (m, board frame), got 2",
        ),
        ("0.1,NaN,0", &["--json", "x.png"][..], "--trocar: values must be finite"),
    ] {
        let (code, err) = detect_with_trocar(value, tail);
        assert_eq!(code, Some(1), "{err}");
        assert!(err.contains(want), "{value} {tail:?}: {err}");
    }
}

#[test]
fn a_missing_file_prints_its_cause_once() {
    let dir = tempfile::tempdir().unwrap();
    let board = dir.path().join("board.toml");
    std::fs::write(&board, trocar_vision::board::BoardSpec::default_grid().to_toml()).unwrap();
    let missing: PathBuf = dir.path().join("nonexistent.yaml");
    let out = Command::new(BIN)
        .arg("detect")
        .arg("--board")
        .arg(&board)
        .arg("--intrinsics")
        .arg(&missing)
        .arg("x.png")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("nonexistent.yaml"), "{err}");
    let cause = std::io::Error::from(std::io::ErrorKind::NotFound).to_string();
    let os = "No such file or directory";
    assert!(err.contains(os) || err.contains(&cause), "{err}");
    assert_eq!(err.matches(os).count(), 1, "cause printed more than once: {err}");
    // The same for a missing board file.
    let out = Command::new(BIN)
        .args(["detect", "--board", "/nonexistent/board.toml", "--intrinsics"])
        .arg(&missing)
        .arg("x.png")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/board.toml"), "{err}");
    assert_eq!(err.matches(os).count(), 1, "cause printed more than once: {err}");
}
