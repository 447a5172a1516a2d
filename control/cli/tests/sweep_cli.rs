//! `trocar-control sweep`: deterministic for a seed (two local runs give the same `sweep.json`
//! bytes), a plan run job by job and merged gives the local run's bytes, and — on a local
//! single-node Ray cluster (`scripts/sweep_ray.py`, Ray from the project's .venv) — so does the
//! distributed run. `reproduce --sweep-runs` adds a sweep of every gain set to its report.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_trocar-control"))
}

fn ok(cmd: &mut Command) {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

const SWEEP: [&str; 7] = ["--controllers", "ihrcc,secs", "--runs", "4", "--seed", "3", "--quiet"];

fn dir(name: &str) -> PathBuf {
    // In target/tmp, emptied per test: the last run's output stays, /tmp does not fill up.
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("sweep-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn local(out: &Path) -> String {
    ok(bin().arg("sweep").args(SWEEP).arg("--out").arg(out));
    std::fs::read_to_string(out.join("sweep.json")).unwrap()
}

fn plan(out: &Path) {
    ok(bin()
        .arg("sweep")
        .args(SWEEP)
        .args(["--plan", "--situations-per-job", "1", "--out"])
        .arg(out));
}

#[test]
fn a_sweep_is_deterministic_and_a_merged_plan_gives_the_same_sweep_json() {
    let (a, b, p) = (dir("a"), dir("b"), dir("plan"));
    let first = local(&a);
    assert_eq!(first, local(&b), "two runs with the same seed differ");
    let report: serde_json::Value = serde_json::from_str(&first).unwrap();
    assert_eq!(report["results"].as_array().unwrap().len(), 8);
    assert_eq!(report["controllers"][0]["controller"], "ihrcc");
    assert!(std::fs::metadata(a.join("sweep.png")).unwrap().len() > 10_000);
    // The situations differ from run to run (a sweep, not four copies).
    let tips: Vec<f64> = report["results"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["controller"] == "ihrcc")
        .map(|r| r["tip_error_max_m"].as_f64().unwrap())
        .collect();
    assert!(tips.windows(2).any(|w| w[0] != w[1]), "{tips:?}");
    plan(&p);
    for index in 0..4 {
        ok(bin()
            .arg("sweep")
            .arg("--job")
            .arg(p.join("plan.json"))
            .args(["--index", &index.to_string(), "--quiet", "--out"])
            .arg(p.join("results")));
    }
    ok(bin().arg("sweep").arg("--merge").arg(&p));
    assert_eq!(std::fs::read_to_string(p.join("sweep.json")).unwrap(), first);
    // A merge with a job missing is refused, not folded short.
    std::fs::remove_file(p.join("results/job-00002.json")).unwrap();
    assert!(!bin()
        .arg("sweep")
        .arg("--merge")
        .arg(&p)
        .output()
        .unwrap()
        .status
        .success());
}

#[test]
fn the_plan_run_on_a_local_ray_cluster_gives_the_local_sweep_json() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let python = root.join(".venv/bin/python");
    // Precondition (scripts/test-all.sh installs Ray into .venv): fail loudly, do not skip.
    let has_ray = Command::new(&python)
        .args(["-c", "import ray"])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        has_ray,
        "Ray is not installed in {} (scripts/test-all.sh installs it)",
        python.display()
    );
    let (a, p) = (dir("ray-local"), dir("ray-plan"));
    let expected = local(&a);
    plan(&p);
    let out = Command::new(&python)
        .arg(root.join("scripts/sweep_ray.py"))
        .arg(&p)
        .arg("--binary")
        .arg(env!("CARGO_BIN_EXE_trocar-control"))
        .args(["--num-cpus", "2"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "sweep_ray.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(std::fs::read_to_string(p.join("sweep.json")).unwrap(), expected);
}

#[test]
fn reproduce_adds_a_sweep_section_of_every_gain_set_and_stability_columns() {
    let out = dir("reproduce");
    let report = out.join("results.md");
    ok(bin()
        .args([
            "reproduce",
            "--only",
            "002_fixed",
            "--sweep-runs",
            "2",
            "--sweep-seed",
            "5",
            "--out",
        ])
        .arg(&out));
    let text = std::fs::read_to_string(&report).unwrap();
    assert!(
        text.contains(&format!(
            "`trocar-control reproduce --out {} --only 002_fixed --sweep-runs 2 --sweep-seed 5`",
            out.display()
        )),
        "the header does not name the command:\n{text}"
    );
    // The experiment's table carries the stability columns.
    assert!(
        text.contains("| sat % | v-lim % | end stop | chatter % | stability |"),
        "{text}"
    );
    let section = &text[text.find("## Robustness sweep").expect("no sweep section")..];
    let sets = trocar_control::reproduce::gain_sets();
    assert!(sets.len() >= 8, "{} gain sets", sets.len());
    for g in &sets {
        assert!(
            section.contains(&format!("| `{}` | 2 |", g.label)),
            "no row for {}:\n{section}",
            g.label
        );
    }
    assert!(section.contains("![sweep distributions](sweep/sweep.png)"), "{section}");
    assert!(std::fs::metadata(out.join("sweep/sweep.png")).unwrap().len() > 10_000);
    let sweep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep/sweep.json")).unwrap()).unwrap();
    assert_eq!(sweep["seed"], 5);
    assert_eq!(sweep["results"].as_array().unwrap().len(), 2 * sets.len());
    // A default-gain row is what `sweep` gives for that controller and seed, as the section says.
    let alone = dir("reproduce-alone");
    ok(bin()
        .args([
            "sweep",
            "--controllers",
            "ihrcc",
            "--runs",
            "2",
            "--seed",
            "5",
            "--quiet",
            "--out",
        ])
        .arg(&alone));
    let alone: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(alone.join("sweep.json")).unwrap()).unwrap();
    let ihrcc: Vec<&serde_json::Value> = sweep["results"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["controller"] == "ihrcc")
        .collect();
    assert_eq!(ihrcc, alone["results"].as_array().unwrap().iter().collect::<Vec<_>>());
}
