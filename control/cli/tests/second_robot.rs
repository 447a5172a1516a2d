//! A robot described once (issue 18 item 6): a second 7-DoF arm is a scenario change. The
//! shipped LWR4+ URDF with every link and joint renamed (`lwr_*` → `arm7_*`, `tool_tip` →
//! `instrument_tip`) and a scenario naming its frames in `[robot]`: the simulator and the daemon
//! (separate processes) run on it, the simulator bit for bit as on the original (same physics,
//! other names), and a scenario that keeps the LWR4+ names for it is refused naming the key.

mod daemon_common;
use daemon_common::*;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// Writes the renamed URDF and a copy of 001_teleop naming its frames; returns the scenario.
fn second_robot(dir: &Path, frame_names: &[(&str, &str)]) -> PathBuf {
    let urdf = trocar_model::LWR4PLUS_URDF
        .replace("lwr_", "arm7_")
        .replace("tool_tip", "instrument_tip");
    assert!(!urdf.contains("lwr_"), "a name was left over");
    std::fs::write(dir.join("arm7.urdf"), urdf).unwrap();
    let mut s: toml::Table = toml::from_str(&std::fs::read_to_string(scenario()).unwrap()).unwrap();
    let robot = s["robot"].as_table_mut().unwrap();
    robot.insert("urdf".into(), "arm7.urdf".into());
    for (key, name) in frame_names {
        robot.insert((*key).into(), (*name).into());
    }
    let path = dir.join("arm7.toml");
    std::fs::write(&path, toml::to_string(&s).unwrap()).unwrap();
    path
}

const ARM7: [(&str, &str); 6] = [
    ("base", "arm7_base"),
    ("tip", "instrument_tip"),
    ("flange", "arm7_flange"),
    ("shoulder", "arm7_link_2"),
    ("elbow", "arm7_link_4"),
    ("wrist", "arm7_link_6"),
];

fn sim(scenario: &Path, out: &Path) -> serde_json::Value {
    let status = Command::new(BIN)
        .arg("sim")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .args(["--duration", "2", "--quiet"])
        .status()
        .unwrap();
    assert!(status.success(), "sim on {}", scenario.display());
    read_json(&out.join("metrics.json"))
}

#[test]
fn the_simulator_and_the_daemon_run_a_second_urdf_with_other_frame_names() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("second-robot");
    let arm7 = second_robot(&dir, &ARM7);

    // The simulator: the same numbers as on the LWR4+ it was renamed from.
    let a = sim(&scenario(), &dir.join("sim-lwr"));
    let b = sim(&arm7, &dir.join("sim-arm7"));
    assert!(a["cycles"].as_u64().unwrap() >= 2000);
    for key in ["tip_error_m", "rcm_error_m", "wall_force_n", "swivel_rad", "torque"] {
        assert_eq!(a[key], b[key], "{key} differs between the LWR4+ and its renamed copy");
    }

    // The daemon, in-process simulator backend, on the second arm: reaches teleop and holds
    // the tool through the trocar.
    let config = format!(
        "[robot]\nbackend = \"sim\"\nscenario = \"{}\"\n[trocar]\nsource = \"sim\"\n[start]\nmode = \"teleop\"\n\
         [run]\ndir = \"{}\"\nduration_s = 2.0\ntransport = false\n",
        arm7.display(),
        dir.join("run").display()
    );
    std::fs::write(dir.join("daemon.toml"), config).unwrap();
    let mut daemon = start_sim_daemon(&dir);
    wait_exit(&mut daemon, Duration::from_secs(30), "daemon");
    let m = read_json(&dir.join("run/metrics.json"));
    assert_eq!(m["final_mode"], "teleop", "events {}", m["events"]);
    assert!(m["teleop"]["duration_s"].as_f64().unwrap() > 1.0, "{}", m["teleop"]);
    let rcm = m["teleop"]["rcm_error_m"]["max"].as_f64().unwrap();
    assert!(rcm < 0.01, "RCM error up to {rcm} m on the second arm");
}

#[test]
fn a_second_urdf_with_the_lwr4plus_frame_names_is_refused_naming_the_key() {
    let dir = temp_dir("second-robot-bad");
    // Base and tip renamed, the arm frames left at their LWR4+ defaults.
    let arm7 = second_robot(&dir, &ARM7[..2]);
    let out = Command::new(BIN)
        .arg("sim")
        .arg(&arm7)
        .arg("--out")
        .arg(dir.join("out"))
        .args(["--duration", "0.1", "--quiet"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("robot.flange") && err.contains("lwr_flange"),
        "the error names neither the key nor the link: {err}"
    );
}
