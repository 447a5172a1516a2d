//! Intrinsics against synthetic ground truth: ChArUco views rendered by `vision`'s exact
//! renderer through a known distorted camera, calibrated through the `trocar-calib intrinsics`
//! command, read back the way `vision` reads camera files.

use std::path::PathBuf;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use trocar_calib::cli::{run, CameraFormat, Command};
use trocar_calib::intrinsics::DistortionModel;
use trocar_vision::render::Effects;
use trocar_vision::{Board, BoardSpec, Intrinsics, Renderer};

fn charuco() -> BoardSpec {
    BoardSpec::Charuco {
        dictionary: "DICT_5X5_100".into(),
        squares_x: 9,
        squares_y: 7,
        square_length_m: 0.03,
        marker_length_m: 0.022,
        margin_m: 0.01,
        allow_even_rows: false,
    }
}

/// 20 views spread over the image: the board centre at 3 × 3 image positions and the centre,
/// tilted 20–40° about changing in-plane axes and rolled, 0.5–0.7 m away.
fn views(board: &Board) -> Vec<Isometry3<f64>> {
    let c = board.centre_m();
    let mut out = Vec::new();
    let mut k = 0.0;
    for &(ox, oy) in &[
        (-0.2, -0.1),
        (0.0, -0.11),
        (0.2, -0.1),
        (-0.22, 0.0),
        (0.0, 0.0),
        (0.22, 0.0),
        (-0.2, 0.1),
        (0.0, 0.11),
        (0.2, 0.1),
        (0.0, 0.0),
    ] {
        for &(tilt, d) in &[(25.0f64, 0.6), (40.0, 0.55)] {
            k += 1.0;
            let axis = Unit::new_normalize(Vector3::new((k * 1.3f64).cos(), (k * 1.3f64).sin(), 0.0));
            let rot = UnitQuaternion::from_axis_angle(&axis, tilt.to_radians())
                * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), (k * 17.0f64).to_radians().sin() * 0.4);
            out.push(
                Isometry3::from_parts(Translation3::new(ox * d / 0.6, oy * d / 0.6, d), rot)
                    * Translation3::new(-c.x, -c.y, 0.0),
            );
        }
    }
    out
}

/// Renders view `i` (0.7 px blur, σ 2 grey-level noise, seeded by `i`) and writes it as a PNG.
fn write_view(renderer: &Renderer, pose: &Isometry3<f64>, i: usize, path: PathBuf) -> PathBuf {
    let effects = Effects {
        blur_sigma_px: 0.7,
        noise_sigma: 2.0,
        seed: i as u64 + 1,
        ..Effects::default()
    };
    let img = renderer.render(pose, &effects).unwrap();
    assert!(opencv::imgcodecs::imwrite_def(path.to_str().unwrap(), &img).unwrap());
    path
}

fn render_set(dir: &std::path::Path, truth: &Intrinsics) -> (PathBuf, Vec<PathBuf>) {
    let spec = charuco();
    let board = Board::new(&spec).unwrap();
    let board_file = dir.join("board.toml");
    std::fs::write(&board_file, spec.to_toml()).unwrap();
    // Supersampling 4 keeps edges sub-pixel true (1/16 grey steps) at a modest render time.
    let renderer = Renderer::new(truth.clone(), board.texture(None).unwrap(), 4);
    let images = views(&board)
        .iter()
        .enumerate()
        .map(|(i, pose)| write_view(&renderer, pose, i, dir.join(format!("view_{i:02}.png"))))
        .collect();
    (board_file, images)
}

#[test]
fn charuco_intrinsics_recover_focal_length_principal_point_and_distortion() {
    let dir = tempfile::tempdir().unwrap();
    let truth = trocar_vision::dataset::camera_720p();
    let (board, images) = render_set(dir.path(), &truth);
    let mut found = Vec::new();
    for format in [CameraFormat::Ros, CameraFormat::Opencv] {
        let out = dir.path().join(format!("camera_{format:?}.yaml"));
        run(Command::Intrinsics {
            board: board.clone(),
            out: out.clone(),
            format,
            report: None,
            model: DistortionModel::K5,
            min_views: 8,
            camera_name: "synthetic".into(),
            images: images.clone(),
        })
        .unwrap();
        // Both formats are read by `vision` itself.
        found.push(Intrinsics::load(&out).unwrap());
        assert!(dir.path().join(format!("camera_{format:?}.yaml.report.toml")).exists());
    }
    let got = &found[0];
    eprintln!("truth {truth:?}\nfound {got:?}");
    assert_eq!((got.width, got.height), (1280, 720));
    for (name, g, t) in [
        ("fx", got.fx, truth.fx),
        ("fy", got.fy, truth.fy),
        ("cx", got.cx, truth.cx),
        ("cy", got.cy, truth.cy),
    ] {
        let rel = (g - t).abs() / t;
        assert!(rel < 0.005, "{name}: {g:.3} vs {t:.3} ({:.3} %)", rel * 100.0);
    }
    assert!(
        (got.dist[0] - truth.dist[0]).abs() < 0.005,
        "k1 {} vs {}",
        got.dist[0],
        truth.dist[0]
    );
    assert!(
        (got.dist[1] - truth.dist[1]).abs() < 0.01,
        "k2 {} vs {}",
        got.dist[1],
        truth.dist[1]
    );
    assert!(
        (got.dist[2] - truth.dist[2]).abs() < 0.001 && (got.dist[3] - truth.dist[3]).abs() < 0.001,
        "p1 p2 {:?}",
        got.dist
    );
    // The FileStorage file says the same as the camera_info file.
    assert!((found[1].fx - got.fx).abs() < 1e-6 && (found[1].dist[1] - got.dist[1]).abs() < 1e-9);
}

#[test]
fn too_few_views_and_blank_images_are_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let truth = trocar_vision::dataset::camera_720p();
    let spec = charuco();
    let board = Board::new(&spec).unwrap();
    let board_file = dir.path().join("board.toml");
    std::fs::write(&board_file, spec.to_toml()).unwrap();
    let renderer = Renderer::new(truth, board.texture(None).unwrap(), 2);
    let mut images = Vec::new();
    for (i, pose) in views(&board).iter().take(3).enumerate() {
        let path = dir.path().join(format!("v{i}.png"));
        opencv::imgcodecs::imwrite_def(
            path.to_str().unwrap(),
            &renderer.render(pose, &Effects::default()).unwrap(),
        )
        .unwrap();
        images.push(path);
    }
    let blank = dir.path().join("blank.png");
    let grey = opencv::core::Mat::new_rows_cols_with_default(720, 1280, opencv::core::CV_8UC1, 128.into()).unwrap();
    opencv::imgcodecs::imwrite_def(blank.to_str().unwrap(), &grey).unwrap();
    images.push(blank);
    images.push(dir.path().join("missing.png"));
    let err = run(Command::Intrinsics {
        board: board_file,
        out: dir.path().join("camera.yaml"),
        format: CameraFormat::Ros,
        report: None,
        model: DistortionModel::K5,
        min_views: 8,
        camera_name: "c".into(),
        images,
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("3 usable views, at least 8 needed (2 rejected)"), "{err}");
    assert!(
        !dir.path().join("camera.yaml").exists(),
        "no camera file from a refused calibration"
    );
}

#[test]
fn chessboard_intrinsics_recover_the_camera_too() {
    use trocar_vision::render::{BoardTexture, Rect};
    let dir = tempfile::tempdir().unwrap();
    let truth = trocar_vision::dataset::camera_720p();
    // 10 × 8 squares of 25 mm (9 × 7 inner corners), frame origin at the first inner corner.
    let s = 0.025;
    let mut rects = vec![Rect {
        x0: -2.0 * s,
        y0: -2.0 * s,
        x1: 10.0 * s,
        y1: 8.0 * s,
        value: 255,
    }];
    for j in 0..8 {
        for i in 0..10 {
            if (i + j) % 2 == 0 {
                let (x0, y0) = ((i as f64 - 1.0) * s, (j as f64 - 1.0) * s);
                rects.push(Rect {
                    x0,
                    y0,
                    x1: x0 + s,
                    y1: y0 + s,
                    value: 0,
                });
            }
        }
    }
    let renderer = Renderer::new(truth.clone(), BoardTexture::from_rects(110, &rects), 4);
    let board_file = dir.path().join("chess.toml");
    std::fs::write(
        &board_file,
        "kind = \"chessboard\"\ninner_corners_x = 9\ninner_corners_y = 7\nsquare_length_m = 0.025\n",
    )
    .unwrap();
    // The chessboard must be wholly visible: the ChArUco views, minus the ones that crop it.
    let centre = Translation3::new(-4.0 * s, -3.0 * s, 0.0);
    let charuco_board = Board::new(&charuco()).unwrap();
    let c = charuco_board.centre_m();
    let images: Vec<PathBuf> = views(&charuco_board)
        .iter()
        .map(|p| p * Translation3::new(c.x, c.y, 0.0) * centre)
        .enumerate()
        .map(|(i, pose)| write_view(&renderer, &pose, i, dir.path().join(format!("chess_{i:02}.png"))))
        .collect();
    let out = dir.path().join("camera.yaml");
    run(Command::Intrinsics {
        board: board_file,
        out: out.clone(),
        format: CameraFormat::Ros,
        report: None,
        model: DistortionModel::K5,
        min_views: 8,
        camera_name: "chess".into(),
        images,
    })
    .unwrap();
    let got = Intrinsics::load(&out).unwrap();
    eprintln!("chessboard found {got:?}");
    for (name, g, t) in [
        ("fx", got.fx, truth.fx),
        ("fy", got.fy, truth.fy),
        ("cx", got.cx, truth.cx),
        ("cy", got.cy, truth.cy),
    ] {
        assert!((g - t).abs() / t < 0.005, "{name}: {g:.3} vs {t:.3}");
    }
    assert!((got.dist[0] - truth.dist[0]).abs() < 0.005, "k1 {}", got.dist[0]);
    assert!((got.dist[1] - truth.dist[1]).abs() < 0.01, "k2 {}", got.dist[1]);
}
