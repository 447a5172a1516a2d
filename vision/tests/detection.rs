#![allow(clippy::needless_range_loop)]
//! Detection and pose on exact renders: ids, the 4.6 board-frame convention, pose accuracy.

use nalgebra::Point3;
use trocar_vision::board::{Board, BoardSpec};
use trocar_vision::dataset::{camera_720p, default_trocar_in_board, percentile, View};
use trocar_vision::detect::{Detector, DetectorConfig};
use trocar_vision::pose::{estimate_pose, pose_error, PoseConfig};
use trocar_vision::render::{Effects, Renderer};

fn charuco() -> BoardSpec {
    BoardSpec::Charuco {
        dictionary: "DICT_4X4_50".into(),
        squares_x: 5,
        squares_y: 7,
        square_length_m: 0.035,
        marker_length_m: 0.026,
        margin_m: 0.01,
        allow_even_rows: false,
    }
}

fn noisy() -> Effects {
    Effects {
        blur_sigma_px: 0.6,
        noise_sigma: 2.0,
        ..Effects::default()
    }
}

#[test]
fn all_ids_are_found_on_rendered_grid_and_charuco_boards() {
    let intr = camera_720p();
    for spec in [BoardSpec::default_grid(), charuco()] {
        let board = Board::new(&spec).unwrap();
        let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), 4);
        let mut det = Detector::new(board.clone(), DetectorConfig::default()).unwrap();
        let mut want: Vec<i32> = board.markers().iter().map(|m| m.id).collect();
        want.sort_unstable();
        for view in [
            View::new(0.4, 0.0, 0.0),
            View::new(0.5, 45.0, 30.0),
            View::new(0.7, 60.0, 90.0),
        ] {
            let img = renderer.render(&view.pose(&board), &noisy()).unwrap();
            let d = det.detect(&img, Some(&intr)).unwrap();
            assert_eq!(d.sorted_ids(), want, "{spec:?} at {view:?}");
            if matches!(spec, BoardSpec::Charuco { .. }) {
                assert_eq!(
                    d.charuco_ids.len(),
                    board.chessboard_corners().len(),
                    "charuco corners at {view:?}"
                );
            }
        }
    }
}

#[test]
fn board_frame_matches_opencv_4_6_detected_corners_land_where_the_renderer_put_them() {
    // The renderer places board point (x, y, 0) of the 4.6 frame (top-left origin, +y down) at
    // project(T_cam_board · p). If the detector's corner k of marker id is within 0.15 px of the
    // projection of the board's object point k, renderer, board geometry and OpenCV's frame and
    // corner order agree; a 4.5-style flipped-y frame would be off by the board height.
    let intr = camera_720p();
    let board = Board::new(&BoardSpec::default_grid()).unwrap();
    let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), 8);
    let mut det = Detector::new(board.clone(), DetectorConfig::default()).unwrap();
    let pose = View::new(0.4, 25.0, 60.0).pose(&board);
    let d = det
        .detect(&renderer.render(&pose, &Effects::default()).unwrap(), Some(&intr))
        .unwrap();
    // cornerSubPix on a convex (L) corner is biased ~0.2 px towards the marker's inside, the
    // same at all four corners, so the marker *centre* (mean of its corners) is unbiased: it
    // measures renderer ↔ OpenCV agreement to a few hundredths of a pixel.
    let (mut corner_errs, mut centre_errs) = (Vec::new(), Vec::new());
    for (id, c) in d.ids.iter().zip(&d.corners) {
        let m = board.marker(*id).unwrap();
        let (mut cx, mut cy, mut px, mut py) = (0.0, 0.0, 0.0, 0.0);
        for k in 0..4 {
            let p = intr.project(&(pose * m.corners[k]).coords).unwrap();
            corner_errs.push(((p.x - c[k].x as f64).powi(2) + (p.y - c[k].y as f64).powi(2)).sqrt());
            (cx, cy, px, py) = (
                cx + c[k].x as f64 / 4.0,
                cy + c[k].y as f64 / 4.0,
                px + p.x / 4.0,
                py + p.y / 4.0,
            );
        }
        centre_errs.push((cx - px).hypot(cy - py));
    }
    let (med, max) = (percentile(&corner_errs, 50.0), percentile(&corner_errs, 100.0));
    let centre = percentile(&centre_errs, 50.0);
    eprintln!("corner error median {med:.3} px, max {max:.3} px; marker-centre error median {centre:.3} px");
    assert_eq!(d.ids.len(), 35);
    assert!(med < 0.35 && max < 0.6, "corner error median {med} max {max}");
    assert!(centre < 0.1, "marker centre error median {centre} px");
    // Origin: the top-left corner of marker 0 is the board origin, +x towards marker 1.
    let m0 = board.marker(0).unwrap();
    assert_eq!(m0.corners[0], Point3::new(0.0, 0.0, 0.0));
    assert!(board.marker(1).unwrap().corners[0].x > 0.0 && board.marker(5).unwrap().corners[0].y > 0.0);
}

#[test]
fn pose_accuracy_at_0_4_m_meets_half_millimetre_trocar_goal() {
    let intr = camera_720p();
    let board = Board::new(&BoardSpec::default_grid()).unwrap();
    let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), 4);
    let mut det = Detector::new(board.clone(), DetectorConfig::default()).unwrap();
    let trocar = default_trocar_in_board(&board);
    let (mut pos, mut ang) = (vec![], vec![]);
    for (i, (tilt, axis)) in [
        (0.0, 0.0),
        (20.0, 0.0),
        (35.0, 45.0),
        (50.0, 90.0),
        (30.0, 135.0),
        (60.0, 10.0),
    ]
    .into_iter()
    .enumerate()
    {
        let mut view = View::new(0.4, tilt, axis);
        view.roll_rad = 0.05 * i as f64;
        let truth = view.pose(&board);
        let img = renderer
            .render(
                &truth,
                &Effects {
                    seed: i as u64,
                    ..noisy()
                },
            )
            .unwrap();
        let d = det.detect(&img, Some(&intr)).unwrap();
        let p = estimate_pose(&d, &board, &intr, &PoseConfig::default()).unwrap();
        let (a, _) = pose_error(&truth, &p.t_cam_board);
        pos.push(((truth * trocar) - (p.t_cam_board * trocar)).norm() * 1e3);
        ang.push(a.to_degrees());
    }
    eprintln!("trocar error mm {pos:.3?}; angle deg {ang:.3?}");
    assert!(
        percentile(&pos, 50.0) < 0.5,
        "median trocar error {} mm",
        percentile(&pos, 50.0)
    );
    assert!(
        percentile(&pos, 100.0) < 1.5,
        "max trocar error {} mm",
        percentile(&pos, 100.0)
    );
    assert!(
        percentile(&ang, 100.0) < 0.3,
        "max angle error {} deg",
        percentile(&ang, 100.0)
    );
}
