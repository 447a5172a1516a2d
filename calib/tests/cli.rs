//! The command line end to end on files: result files are written and parse, and bad input is
//! refused with the file, line and column named.

use std::path::Path;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trocar_calib::cli::{run, Command};
use trocar_calib::poses::{to_csv, FlangePose};

fn pivot_cmd(poses: &Path, out: &Path) -> Command {
    Command::Pivot {
        poses: poses.into(),
        out: out.into(),
        min_rotation_deg: 5.0,
        max_residual_mm: 2.0,
    }
}

fn trocar_cmd(lines: &Path, out: &Path) -> Command {
    Command::Trocar {
        lines: lines.into(),
        out: out.into(),
        min_spread_deg: 5.0,
        max_residual_mm: 2.0,
        min_lines: 10,
    }
}

#[test]
fn pivot_command_writes_the_tip_offset() {
    let dir = tempfile::tempdir().unwrap();
    let tip = Vector3::new(0.0, 0.01, 0.25);
    let pivot = Vector3::new(0.4, 0.1, 0.05);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let poses: Vec<FlangePose> = (0..30)
        .map(|i| {
            let az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let axis = Unit::new_normalize(Vector3::new(az.cos(), az.sin(), 0.0));
            let r = UnitQuaternion::from_axis_angle(&axis, rng.random_range(0.1f64..0.5));
            FlangePose {
                label: format!("p{i}"),
                line: 0,
                t_base_flange: Isometry3::from_parts(Translation3::from(pivot - r * tip), r),
            }
        })
        .collect();
    let csv = dir.path().join("poses.csv");
    std::fs::write(&csv, to_csv(&poses)).unwrap();
    let out = dir.path().join("pivot.toml");
    run(pivot_cmd(&csv, &out)).unwrap();
    let result: toml::Table = toml::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let got: Vec<f64> = result["tip_in_flange_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_float().unwrap())
        .collect();
    assert!((Vector3::new(got[0], got[1], got[2]) - tip).norm() < 1e-6, "{got:?}");
    assert!(result["residual_rms_mm"].as_float().unwrap() < 1e-3);
}

#[test]
fn bad_input_names_the_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.toml");
    let missing = dir.path().join("nope.csv");
    let e = format!("{:#}", run(pivot_cmd(&missing, &out)).unwrap_err());
    assert!(e.contains("nope.csv") && e.contains("cannot read"), "{e}");
    let bad = dir.path().join("poses.csv");
    std::fs::write(
        &bad,
        "label,x_m,y_m,z_m,qw,qx,qy,qz\na,0,0,0,1,0,0,0\nb,0,0.1,zero,1,0,0,0\n",
    )
    .unwrap();
    let e = format!("{:#}", run(pivot_cmd(&bad, &out)).unwrap_err());
    assert!(e.contains("poses.csv line 3, column `z_m`: `zero`"), "{e}");
    let lines = dir.path().join("lines.csv");
    std::fs::write(&lines, "px_m,py_m,pz_m,dx,dy\n0,0,0,0,1\n").unwrap();
    let e = format!("{:#}", run(trocar_cmd(&lines, &out)).unwrap_err());
    assert!(e.contains("lines.csv line 1") && e.contains("`dz`"), "{e}");
    // Parallel shafts: a refusal naming the reason, and no result file.
    let mut text = String::from("px_m,py_m,pz_m,dx,dy,dz\n");
    for i in 0..20 {
        text += &format!("{},0.1,0.3,0,0,-1\n", 0.001 * f64::from(i));
    }
    std::fs::write(&lines, text).unwrap();
    let e = format!("{:#}", run(trocar_cmd(&lines, &out)).unwrap_err());
    assert!(
        e.contains("ill-conditioned") && e.contains("pivot the tool further"),
        "{e}"
    );
    assert!(!out.exists());
}

/// `board` for a 5 × 7 ChArUco at 100 dpi, written to `out`.
fn charuco_board_cmd(out: &Path) -> Command {
    Command::Board {
        kind: trocar_calib::cli::BoardKind::Charuco,
        dictionary: "DICT_4X4_50".into(),
        squares_x: 5,
        squares_y: 7,
        square_mm: 30.0,
        marker_mm: None,
        markers_x: 5,
        markers_y: 7,
        separation_mm: 6.0,
        first_id: 0,
        margin_mm: 10.0,
        allow_even_rows: false,
        dpi: 100.0,
        out: out.to_path_buf(),
    }
}

#[test]
fn board_command_writes_a_png_and_a_board_file_that_loads() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("charuco.png");
    run(charuco_board_cmd(&out)).unwrap();
    let img = opencv::imgcodecs::imread(out.to_str().unwrap(), opencv::imgcodecs::IMREAD_GRAYSCALE).unwrap();
    use opencv::prelude::MatTraitConst;
    // 170 mm at 100 dpi = 669 px.
    assert_eq!(img.cols(), 669);
    let spec = trocar_vision::BoardSpec::load(&dir.path().join("charuco.toml")).unwrap();
    assert!(matches!(spec, trocar_vision::BoardSpec::Charuco { squares_y: 7, .. }));
}

#[test]
fn board_command_refuses_an_image_name_without_a_lossless_extension() {
    let dir = tempfile::tempdir().unwrap();
    for (name, says) in [("board", "no extension"), ("board.jpg", "`.jpg` is not a lossless")] {
        let out = dir.path().join(name);
        let err = run(charuco_board_cmd(&out)).unwrap_err().to_string();
        assert!(err.contains(says) && err.contains(".png"), "{name}: {err}");
        // Nothing written: neither the image nor the board file.
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            0,
            "{name}: files were written"
        );
    }
}
