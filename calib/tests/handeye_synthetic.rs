//! Eye-to-hand calibration against a known T_base_cam: flange poses with real rotation
//! diversity carry a GridBoard at a known offset; its marker corners are projected through the
//! 720p camera with 0.3 px Gaussian noise, the board pose comes from `vision`'s own solvePnP
//! path, and every OpenCV method must recover T_base_cam within 1 mm / 0.1°.

use nalgebra::{Isometry3, Point2, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trocar_calib::handeye::{solve_hand_eye, HandEyeConfig, HandEyeError, Method};
use trocar_vision::pose::{estimate_pose, PoseConfig};
use trocar_vision::{Board, BoardSpec, Detection};

/// Camera 1.3 m in front of the robot, 0.9 m up, looking back at the workspace centre.
fn t_base_cam() -> Isometry3<f64> {
    let eye = nalgebra::Point3::new(1.3, 0.25, 0.9);
    let target = nalgebra::Point3::new(0.5, 0.0, 0.3);
    // Camera frame: z forward, y down (OpenCV), so "up" is −y.
    let view = Isometry3::look_at_rh(&eye, &target, &Vector3::z());
    // look_at_rh gives a −z-forward, +y-up camera; flip y and z for OpenCV's convention.
    let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    Isometry3::from_parts(Translation3::identity(), flip) * view
}
fn t_flange_board() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.03, -0.02, 0.045),
        UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7),
    )
}

use trocar_vision::render::standard_normal as gauss;

/// `n` paired (T_base_flange, measured T_cam_board): board poses chosen in front of the camera
/// (0.5–0.8 m, tilted up to 35° about random axes, rolled ±60°) so every view sees the board;
/// the flange pose follows from the truth. Board poses are measured from noisy corners.
/// Flange poses, measured board poses, true board poses.
type Dataset = (Vec<Isometry3<f64>>, Vec<Isometry3<f64>>, Vec<Isometry3<f64>>);

fn dataset(n: usize, seed: u64, px_noise: f64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let board = Board::new(&BoardSpec::default_grid()).unwrap();
    let cam = trocar_vision::dataset::camera_720p();
    let c = board.centre_m();
    let (mut flange, mut measured, mut truth) = (Vec::new(), Vec::new(), Vec::new());
    while flange.len() < n {
        let az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let axis = Unit::new_normalize(Vector3::new(az.cos(), az.sin(), 0.0));
        let rot = UnitQuaternion::from_axis_angle(&axis, rng.random_range(0.0f64..35.0).to_radians())
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.random_range(-60.0f64..60.0).to_radians());
        let d = rng.random_range(0.5..0.8);
        let t_cam_board = Isometry3::from_parts(
            Translation3::new(rng.random_range(-0.1..0.1), rng.random_range(-0.06..0.06), d),
            rot,
        ) * Translation3::new(-c.x, -c.y, 0.0);
        let mut det = Detection::default();
        for m in board.markers() {
            let px: Vec<Point2<f32>> = m
                .corners
                .iter()
                .filter_map(|p| cam.project(&(t_cam_board * p).coords))
                .map(|q| {
                    Point2::new(
                        (q.x + px_noise * gauss(&mut rng)) as f32,
                        (q.y + px_noise * gauss(&mut rng)) as f32,
                    )
                })
                .collect();
            if px.len() == 4 && px.iter().all(|q| q.x > 0.0 && q.y > 0.0 && q.x < 1279.0 && q.y < 719.0) {
                det.ids.push(m.id);
                det.corners.push([px[0], px[1], px[2], px[3]]);
            }
        }
        if det.ids.len() < 20 {
            continue;
        }
        let pose = estimate_pose(&det, &board, &cam, &PoseConfig::default()).unwrap();
        flange.push(t_base_cam() * t_cam_board * t_flange_board().inverse());
        measured.push(pose.t_cam_board);
        truth.push(t_cam_board);
    }
    (flange, measured, truth)
}

fn error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm() * 1e3,
        (a.rotation.inverse() * b.rotation).angle().to_degrees(),
    )
}

#[test]
fn every_method_recovers_a_known_base_to_camera_transform_within_1_mm_and_0_1_deg() {
    let (flange, board, _) = dataset(25, 5, 0.3);
    for method in [
        Method::Shah,
        Method::Li,
        Method::Tsai,
        Method::Park,
        Method::Horaud,
        Method::Andreff,
        Method::Daniilidis,
    ] {
        let he = solve_hand_eye(&flange, &board, method, &HandEyeConfig::default()).unwrap();
        let (mm, deg) = error(&he.t_base_cam, &t_base_cam());
        let (ymm, ydeg) = error(&he.t_flange_board, &t_flange_board());
        eprintln!(
            "{method:?}: T_base_cam {mm:.3} mm {deg:.4}°, T_flange_board {ymm:.3} mm {ydeg:.4}°, residual {:.3} mm {:.4}°",
            he.rms_trans_mm(),
            he.rms_rot_deg()
        );
        assert!(
            mm < 1.0 && deg < 0.1,
            "{method:?}: T_base_cam off by {mm:.3} mm, {deg:.4}°"
        );
        assert!(
            ymm < 1.0 && ydeg < 0.1,
            "{method:?}: T_flange_board off by {ymm:.3} mm, {ydeg:.4}°"
        );
        // Residuals reflect the pose noise: small but not zero.
        assert!(he.rms_trans_mm() > 0.0 && he.rms_trans_mm() < 2.0 && he.rms_rot_deg() < 0.2);
        assert!(he.warnings.is_empty(), "{:?}", he.warnings);
    }
    // SHAH needs no translation polish to meet the bound (the polish is not hiding a bad solver).
    let raw = HandEyeConfig {
        refine_translation: false,
        ..HandEyeConfig::default()
    };
    let he = solve_hand_eye(&flange, &board, Method::Shah, &raw).unwrap();
    let (mm, deg) = error(&he.t_base_cam, &t_base_cam());
    eprintln!("Shah unpolished: {mm:.3} mm {deg:.4}°");
    assert!(mm < 1.0 && deg < 0.1, "unpolished SHAH off by {mm:.3} mm, {deg:.4}°");
}

#[test]
fn rotations_about_one_axis_and_too_few_poses_are_refused() {
    // The flange turns only about base z (a single joint moving): AX = XB is underdetermined.
    let flange: Vec<Isometry3<f64>> = (0..12)
        .map(|i| {
            Isometry3::from_parts(
                Translation3::new(0.5 + 0.01 * f64::from(i), 0.0, 0.3),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1 * f64::from(i)),
            )
        })
        .collect();
    let board: Vec<Isometry3<f64>> = flange
        .iter()
        .map(|f| t_base_cam().inverse() * f * t_flange_board())
        .collect();
    let e = solve_hand_eye(&flange, &board, Method::Shah, &HandEyeConfig::default()).unwrap_err();
    assert!(matches!(e, HandEyeError::NoRotationDiversity { .. }), "{e}");
    assert!(e.to_string().contains("at least two different axes"), "{e}");
    let e = solve_hand_eye(&flange[..3], &board[..3], Method::Tsai, &HandEyeConfig::default()).unwrap_err();
    assert_eq!(e, HandEyeError::TooFewPoses { found: 3, required: 5 });
}

#[test]
fn little_rotation_diversity_is_warned_about() {
    // Small tilts (≤ 8°) about two axes: solvable, but the user is told it is fragile.
    let flange: Vec<Isometry3<f64>> = (0..12)
        .map(|i| {
            let a = f64::from(i) * 0.9;
            Isometry3::from_parts(
                Translation3::new(0.5, 0.02 * a.sin(), 0.3),
                UnitQuaternion::from_euler_angles(0.12 * a.cos(), 0.12 * a.sin(), 0.0),
            )
        })
        .collect();
    let board: Vec<Isometry3<f64>> = flange
        .iter()
        .map(|f| t_base_cam().inverse() * f * t_flange_board())
        .collect();
    let he = solve_hand_eye(&flange, &board, Method::Shah, &HandEyeConfig::default()).unwrap();
    assert!(
        he.warnings.iter().any(|w| w.contains("rotation diversity")),
        "{:?}",
        he.warnings
    );
}

#[test]
fn handeye_command_on_rendered_images_recovers_the_camera_pose() {
    use trocar_calib::cli::{run, Command};
    use trocar_calib::poses::{to_csv, FlangePose};
    let dir = tempfile::tempdir().unwrap();
    let cam = trocar_vision::dataset::camera_720p();
    let spec = BoardSpec::default_grid();
    let board = Board::new(&spec).unwrap();
    let (flange, _, truth) = dataset(14, 9, 0.0);
    let renderer = trocar_vision::Renderer::new(cam.clone(), board.texture(None).unwrap(), 3);
    let mut images = Vec::new();
    let mut poses = Vec::new();
    for (i, (f, t)) in flange.iter().zip(&truth).enumerate() {
        let effects = trocar_vision::Effects {
            blur_sigma_px: 0.6,
            noise_sigma: 2.0,
            seed: i as u64,
            ..Default::default()
        };
        let name = format!("frame_{i:02}.png");
        let path = dir.path().join(&name);
        assert!(
            opencv::imgcodecs::imwrite_def(path.to_str().unwrap(), &renderer.render(t, &effects).unwrap()).unwrap()
        );
        images.push(path);
        poses.push(FlangePose {
            label: name,
            line: 0,
            t_base_flange: *f,
        });
    }
    // Rows in reverse order: matching is by the label, not the row order.
    poses.reverse();
    std::fs::write(dir.path().join("poses.csv"), to_csv(&poses)).unwrap();
    std::fs::write(dir.path().join("camera.yaml"), cam.to_ros_yaml("cam")).unwrap();
    std::fs::write(dir.path().join("board.toml"), spec.to_toml()).unwrap();
    let out = dir.path().join("handeye.toml");
    run(Command::Handeye {
        intrinsics: dir.path().join("camera.yaml"),
        board: dir.path().join("board.toml"),
        poses: dir.path().join("poses.csv"),
        method: Method::Shah,
        out: out.clone(),
        images,
    })
    .unwrap();
    let r: toml::Table = toml::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let x = &r["t_base_cam"];
    let f = |k: &str| -> Vec<f64> { x[k].as_array().unwrap().iter().map(|v| v.as_float().unwrap()).collect() };
    let (t, q) = (f("translation_m"), f("quaternion_wxyz"));
    let got = Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3])),
    );
    let (mm, deg) = error(&got, &t_base_cam());
    eprintln!("rendered hand-eye: T_base_cam off by {mm:.3} mm, {deg:.4}°");
    assert!(mm < 1.0 && deg < 0.1, "T_base_cam off by {mm:.3} mm, {deg:.4}°");
    assert_eq!(r["views"].as_array().unwrap().len(), 14);
    // The URDF snippet parses with urdf-rs and its fixed joint is the same T_base_cam.
    let urdf = urdf_rs::read_file(out.with_extension("urdf")).unwrap();
    let joint = &urdf.joints[0];
    assert_eq!(joint.parent.link, trocar_model::LWR4PLUS_BASE);
    assert_eq!(joint.child.link, trocar_calib::cli::CAMERA_FRAME);
    let (xyz, rpy) = (joint.origin.xyz.0, joint.origin.rpy.0);
    let from_urdf = Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    );
    let (mm, deg) = error(&from_urdf, &got);
    assert!(
        mm < 1e-9 && deg < 1e-9,
        "the URDF joint differs from the TOML by {mm} mm, {deg}°"
    );
}
