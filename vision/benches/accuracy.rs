//! Accuracy sweep on exact renders, 1280 × 720: distances 0.2–0.8 m × tilts 0–60°, on the
//! default board and a second GridBoard. On the *same* images (written as PNG, read back) it
//! scores three pipelines against the truth: Rust corner PnP (IPPE + LM, `estimate_pose`), Rust
//! with the edge refinement (`estimate_refined_pose`, the service's default) and OpenCV-Python's
//! own pipeline (`scripts/vision/crosscheck.py --poses-out`: ArucoDetector + SUBPIX +
//! refineDetectedMarkers + IPPE + LM). Error = ‖T̂·p − T·p‖ for the board centre and the trocar.
//!
//! `cargo bench -p trocar-vision --bench accuracy` [`-- --aruco3`] [`--quick`: 3 tilt axes]
//! [`--no-python`]. Numbers go to docs/vision.md, "Accuracy".

use std::path::Path;
use std::process::Command;

use nalgebra::{Isometry3, Matrix4, Point3};
use trocar_vision::board::{Board, BoardSpec};
use trocar_vision::dataset::{
    camera_720p, default_trocar_in_board, isometry_from_rows, percentile, sweep_views, write_dataset, Sequence,
};
use trocar_vision::detect::{Detector, DetectorConfig};
use trocar_vision::pose::{estimate_pose, estimate_refined_pose, PoseConfig};
use trocar_vision::refine::{Refinement, Refiner};
use trocar_vision::robustness::base_effects;

const DISTANCES: [f64; 7] = [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8];

/// A second board: other dictionary, marker size, gap and layout.
fn other_grid() -> BoardSpec {
    BoardSpec::Grid {
        dictionary: "DICT_4X4_50".into(),
        markers_x: 4,
        markers_y: 5,
        marker_length_m: 0.04,
        separation_m: 0.008,
        first_id: 0,
        margin_m: 0.01,
    }
}

/// OpenCV-Python's poses by image file name (None when it found none); empty when the venv or
/// the package is missing.
fn opencv_poses(dir: &Path) -> std::collections::HashMap<String, Option<Isometry3<f64>>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let out = dir.join("opencv_poses.json");
    let status = Command::new(root.join(".venv/bin/python"))
        .arg(root.join("scripts/vision/crosscheck.py"))
        .arg("--dataset")
        .arg(dir)
        .arg("--poses-out")
        .arg(&out)
        .status();
    if !matches!(status, Ok(s) if s.success()) {
        eprintln!("OpenCV-Python pipeline not run ({status:?}): its columns are NaN");
        return Default::default();
    }
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    eprintln!("OpenCV-Python {}", v["opencv_python"]);
    v["poses"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let t = p["t_cam_board"].as_array().map(|rows| {
                let m: Vec<f64> = rows
                    .iter()
                    .flat_map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
                    .collect();
                let m = Matrix4::from_row_slice(&m);
                let rows: [[f64; 4]; 4] = std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]));
                isometry_from_rows(&rows)
            });
            (p["image"].as_str().unwrap().to_string(), t)
        })
        .collect()
}

/// Errors of one pipeline at one distance, mm.
#[derive(Default)]
struct Errors {
    centre: Vec<f64>,
    trocar: Vec<f64>,
}

impl Errors {
    fn add(&mut self, truth: &Isometry3<f64>, est: &Isometry3<f64>, centre: &Point3<f64>, trocar: &Point3<f64>) {
        self.centre.push(((truth * centre) - (est * centre)).norm() * 1e3);
        self.trocar.push(((truth * trocar) - (est * trocar)).norm() * 1e3);
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let has = |a: &str| args.iter().any(|x| x == a);
    let (aruco3, quick, python) = (has("--aruco3"), has("--quick"), !has("--no-python"));
    let intr = camera_720p();
    let tilts = [0.0, 15.0, 30.0, 45.0, 60.0];
    let axes: &[f64] = if quick {
        &[0.0, 120.0, 240.0]
    } else {
        &[0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0]
    };
    for (name, spec) in [
        ("5 × 7 DICT_5X5_100, 30 mm (default)", BoardSpec::default_grid()),
        ("4 × 5 DICT_4X4_50, 40 mm", other_grid()),
    ] {
        let board = Board::new(&spec).unwrap();
        let trocar = default_trocar_in_board(&board);
        let centre = board.centre_m();
        let dir = tempfile::tempdir().unwrap();
        let views = sweep_views(&DISTANCES, &tilts, axes);
        let gt = write_dataset(
            dir.path(),
            &intr,
            &spec,
            Some(trocar),
            Sequence::Views(&views),
            4,
            &|i| base_effects(i as u64),
        )
        .unwrap();
        let py = if python {
            opencv_poses(dir.path())
        } else {
            Default::default()
        };
        let mut det = Detector::new(
            board.clone(),
            DetectorConfig {
                aruco3,
                ..DetectorConfig::default()
            },
        )
        .unwrap();
        let mut refiner = Refiner::new(&board).unwrap();
        let cfg = PoseConfig::default();
        println!("\n{name}: board-centre and trocar error, mm (corner = Rust IPPE + LM; refined = + edge refinement; OpenCV = OpenCV-Python's pipeline)\n");
        println!("| distance m | views | posed corner / refined / OpenCV | centre p50 corner | refined | OpenCV | centre p90 corner | refined | OpenCV | trocar p50 corner | refined | OpenCV | trocar p90 corner | refined | OpenCV | fell back |");
        println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        let mut all: [Errors; 3] = Default::default();
        for d in DISTANCES {
            let mut e: [Errors; 3] = Default::default();
            let (mut n, mut fell_back) = (0, 0);
            for f in gt.frames.iter().filter(|f| f.view.is_some_and(|v| v.distance_m == d)) {
                n += 1;
                let truth = isometry_from_rows(&f.t_cam_board);
                let img = opencv::imgcodecs::imread(
                    dir.path().join(&f.file).to_str().unwrap(),
                    opencv::imgcodecs::IMREAD_GRAYSCALE,
                )
                .unwrap();
                if let Some(Some(t)) = py.get(&f.file) {
                    e[2].add(&truth, t, &centre, &trocar);
                }
                let Ok(dn) = det.detect(&img, Some(&intr)) else {
                    continue;
                };
                if let Ok(p) = estimate_pose(&dn, &board, &intr, &cfg) {
                    e[0].add(&truth, &p.t_cam_board, &centre, &trocar);
                }
                if let Ok(p) = estimate_refined_pose(&img, &dn, &board, &intr, &cfg, &mut refiner) {
                    e[1].add(&truth, &p.t_cam_board, &centre, &trocar);
                    fell_back += matches!(p.refinement, Refinement::FellBack(_)) as usize;
                }
            }
            let cell = |v: &[f64], q: f64| format!("{:.3}", percentile(v, q));
            let mut row = format!(
                "| {d:.1} | {n} | {} / {} / {} |",
                e[0].centre.len(),
                e[1].centre.len(),
                e[2].centre.len()
            );
            for (pick, q) in [(0, 50.0), (0, 90.0), (1, 50.0), (1, 90.0)] {
                for x in &e {
                    let v = if pick == 0 { &x.centre } else { &x.trocar };
                    row += &format!(" {} |", cell(v, q));
                }
            }
            println!("{row} {fell_back} |");
            for (a, x) in all.iter_mut().zip(e) {
                a.centre.extend(x.centre);
                a.trocar.extend(x.trocar);
            }
        }
        let [c, r, o] = &all;
        println!(
            "\nall {} views: centre p50 corner {:.3} / refined {:.3} / OpenCV {:.3} mm (refined / OpenCV = {:.2}); trocar p50 {:.3} / {:.3} / {:.3} mm (refined / OpenCV = {:.2}) (aruco3 = {aruco3})",
            gt.frames.len(),
            percentile(&c.centre, 50.0),
            percentile(&r.centre, 50.0),
            percentile(&o.centre, 50.0),
            percentile(&r.centre, 50.0) / percentile(&o.centre, 50.0),
            percentile(&c.trocar, 50.0),
            percentile(&r.trocar, 50.0),
            percentile(&o.trocar, 50.0),
            percentile(&r.trocar, 50.0) / percentile(&o.trocar, 50.0),
        );
    }
}
