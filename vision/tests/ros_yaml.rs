//! The camera_info YAML we write is what ROS's Python camera tools read: PyYAML's `safe_load`
//! (YAML 1.1) in a separate process must see every matrix entry as a float equal to ours, not as
//! a string (`1e3` and `0e0` are strings in YAML 1.1) or an int; and what PyYAML writes back
//! loads into the same camera.

use std::path::Path;
use std::process::Command;
use trocar_vision::Intrinsics;

const CHECK: &str = r#"
import sys, yaml
d = yaml.safe_load(open(sys.argv[1]))
for key in ("camera_matrix", "distortion_coefficients", "rectification_matrix", "projection_matrix"):
    for x in d[key]["data"]:
        if type(x) is not float:
            sys.exit(f"{key}: {x!r} is a {type(x).__name__}, not a float")
print(" ".join(repr(x) for x in d["camera_matrix"]["data"] + d["distortion_coefficients"]["data"]))
yaml.safe_dump(d, open(sys.argv[2], "w"))
"#;

#[test]
fn pyyaml_reads_every_camera_info_number_as_the_same_float() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let python = root.join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} missing: run scripts/test-all.sh (it creates the venv with PyYAML)",
        python.display()
    );
    // Values whose `{:e}` form PyYAML would take as strings: integers, zero, tiny and large ones.
    let mut cam = Intrinsics::pinhole(1280, 720, 1000.0);
    cam.fx = 1_012.961_933_984_04;
    cam.cx = 641.524_709_617_535_8;
    cam.dist = [-0.125, 1e-7, -3.5e-5, 0.0, 12.0, 0.0, 0.0, 0.0];
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("camera.yaml");
    std::fs::write(&file, cam.to_ros_yaml("cam")).unwrap();
    let dumped = dir.path().join("camera_pyyaml.yaml");
    let out = Command::new(&python)
        .arg("-c")
        .arg(CHECK)
        .arg(&file)
        .arg(&dumped)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "PyYAML refused our camera_info: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let read: Vec<f64> = String::from_utf8(out.stdout)
        .unwrap()
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    let ours = [
        cam.fx,
        0.0,
        cam.cx,
        0.0,
        cam.fy,
        cam.cy,
        0.0,
        0.0,
        1.0,
        cam.dist[0],
        cam.dist[1],
        cam.dist[2],
        cam.dist[3],
        cam.dist[4],
    ];
    assert_eq!(read, ours, "PyYAML's numbers differ from ours");
    // And back: what PyYAML writes (its own float format) loads into the same camera.
    let back = Intrinsics::parse(&std::fs::read_to_string(&dumped).unwrap(), "camera_pyyaml.yaml").unwrap();
    assert_eq!(back, cam, "the camera after a PyYAML round trip");
}
