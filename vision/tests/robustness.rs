//! Robustness under occlusion, glare, lighting, motion blur and defocus
//! ([`trocar_vision::robustness`]): the safety property on a few views, and the full sweep
//! (ignored; the test profile is optimised: `cargo test -p trocar-vision --test robustness -- --ignored --nocapture`)
//! that prints the Markdown table of docs/vision.md, lists every outlier on stderr and draws
//! docs/img/vision-robustness.png.

use nalgebra::Point3;
use plotters::prelude::*;
use plotters::style::FontStyle;
use trocar_vision::board::{Board, BoardSpec};
use trocar_vision::dataset::{camera_720p, default_trocar_in_board};
use trocar_vision::detect::{Detector, DetectorConfig};
use trocar_vision::intrinsics::Intrinsics;
use trocar_vision::pose::PoseConfig;
use trocar_vision::render::Renderer;
use trocar_vision::robustness::{condition, evaluate, sweep_views, Effect, Outcome, Summary, MARKDOWN_HEADER};

/// The sweep's camera, board, renderer (supersampling S), trocar and detector.
fn scene(supersample: usize) -> (Intrinsics, Board, Renderer, Point3<f64>, Detector) {
    let intr = camera_720p();
    let board = Board::new(&BoardSpec::default_grid()).unwrap();
    let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), supersample);
    let det = Detector::new(board.clone(), DetectorConfig::default()).unwrap();
    (intr, board.clone(), renderer, default_trocar_in_board(&board), det)
}

/// Three instrument shafts across the board (up to ~30 % of the markers hidden) in a handful
/// of views: each view is either posed from the visible markers (trocar within
/// `robustness::OUTLIER_MM`) or not found — never a wrong pose reported as found.
#[test]
fn a_partly_hidden_board_gives_a_correct_pose_or_none_never_a_wrong_one() {
    let (intr, board, renderer, trocar, mut det) = scene(2);
    let (mut found, mut total) = (0, 0);
    for (i, view) in trocar_vision::dataset::sweep_views(&[0.35, 0.55], &[0.0, 40.0], &[30.0, 200.0])
        .iter()
        .enumerate()
    {
        let truth = view.pose(&board);
        let exact = renderer.render_exact(&truth).unwrap();
        for seed in 0..3 {
            let (e, share) = condition(&board, &intr, &truth, Effect::Instruments, 0.3, i as u64 * 10 + seed).unwrap();
            let out = evaluate(
                &mut det,
                &intr,
                &PoseConfig::default(),
                &renderer.degrade(exact.clone(), &e).unwrap(),
                &truth,
                &trocar,
            );
            eprintln!("view {i} seed {seed} hidden {:.0} %: {out:?}", share * 100.0);
            assert!(
                !out.is_outlier(),
                "view {i} {view:?} seed {seed}: wrong pose reported: {out:?}"
            );
            total += 1;
            found += usize::from(matches!(out, Outcome::Found { .. }));
        }
    }
    // With 70 % of the markers wholly visible the board must be found nearly always.
    assert!(found * 10 >= total * 9, "found {found} of {total}");
}

/// Scenes of the sweep where, without the checks, a pose > 5 mm off was reported as found: a
/// hand over 60 % of the board at 0.6 m (partly covered markers with a corner on the glove's
/// edge: the per-marker consistency check drops them), 8 px of motion blur at 0.6 m, 55° tilt
/// (six markers in one corner, consistently biased: the trocar's σ limit rejects the pose).
#[test]
fn markers_that_disagree_with_the_board_pose_are_dropped_or_the_pose_rejected() {
    let (intr, board, renderer, trocar, mut det) = scene(4);
    let views = sweep_views();
    let unchecked = PoseConfig {
        max_marker_reprojection_error_px: f64::INFINITY,
        max_point_std_m: f64::INFINITY,
        ..PoseConfig::default()
    };
    let mut wrong_without = 0;
    for (vi, effect, level, seed) in [
        (14, Effect::Hand, 0.6, 0),
        (17, Effect::Hand, 0.6, 4),
        (18, Effect::MotionBlur, 8.0, 0),
        (18, Effect::MotionBlur, 8.0, 1),
    ] {
        let truth = views[vi].pose(&board);
        let (e, _) = condition(&board, &intr, &truth, effect, level, vi as u64 * 1000 + seed).unwrap();
        let img = renderer.render(&truth, &e).unwrap();
        let with = evaluate(&mut det, &intr, &PoseConfig::default(), &img, &truth, &trocar);
        let without = evaluate(&mut det, &intr, &unchecked, &img, &truth, &trocar);
        eprintln!(
            "view {vi} {} {level} seed {seed}: checked {with:?}, unchecked {without:?}",
            effect.name()
        );
        assert!(!with.is_outlier(), "view {vi}: {with:?}");
        wrong_without += usize::from(without.is_outlier());
    }
    // The scenes still exercise the check: without it they give wrong poses.
    assert!(wrong_without >= 2, "only {wrong_without} wrong poses without the check");
}

/// Every effect at every level over 21 views (0.3 / 0.45 / 0.6 m × tilt 0, 30°, 55° about 3
/// axes) × `TROCAR_ROBUSTNESS_SEEDS` (5) random scenes, 1280 × 720.
#[test]
#[ignore = "the full sweep, minutes: run with --ignored --nocapture"]
fn robustness_sweep_table() {
    let seeds: u64 = std::env::var("TROCAR_ROBUSTNESS_SEEDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let (intr, board, renderer, trocar, mut det) = scene(4);
    let cfg = PoseConfig::default();
    let views = sweep_views();
    let mut rows: Vec<(Effect, f64, Summary)> = Vec::new();
    let mut clean = Summary::default();
    for effect in Effect::ALL {
        for &level in effect.levels() {
            rows.push((effect, level, Summary::default()));
        }
    }
    for (vi, view) in views.iter().enumerate() {
        let truth = view.pose(&board);
        let exact = renderer.render_exact(&truth).unwrap();
        for seed in 0..seeds {
            let s = vi as u64 * 1000 + seed;
            let (e, _) = condition(&board, &intr, &truth, Effect::Defocus, 0.0, s).unwrap();
            let img = renderer.degrade(exact.clone(), &e).unwrap();
            clean.add(&evaluate(&mut det, &intr, &cfg, &img, &truth, &trocar), 0.0);
            for (effect, level, summary) in rows.iter_mut() {
                let Some((e, share)) = condition(&board, &intr, &truth, *effect, *level, s) else {
                    eprintln!("no scene for {} {level} at view {vi} seed {seed}", effect.name());
                    continue;
                };
                let img = renderer.degrade(exact.clone(), &e).unwrap();
                let out = evaluate(&mut det, &intr, &cfg, &img, &truth, &trocar);
                if out.is_outlier() {
                    eprintln!(
                        "OUTLIER {} {level}: view {vi} {view:?} seed {seed}: {out:?}",
                        effect.name()
                    );
                }
                if let (Outcome::NotFound(why), true) = (&out, std::env::var("TROCAR_ROBUSTNESS_WHY").is_ok()) {
                    eprintln!("not found {} {level}: view {vi} seed {seed}: {why}", effect.name());
                }
                summary.add(&out, share);
            }
        }
    }
    println!("{MARKDOWN_HEADER}");
    println!("{}", clean.markdown_row("none", "-"));
    for (effect, level, s) in &rows {
        let level = match effect {
            Effect::Instruments | Effect::Hand => format!("{:.0} %", level * 100.0),
            _ => format!("{level} {}", effect.unit()),
        };
        println!("{}", s.markdown_row(effect.name(), &level));
    }
    let out = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/img/vision-robustness.png");
    plot(&out, &rows, &clean).unwrap();
    eprintln!("plot: {}", out.display());
}

/// One panel per effect: detection and outlier rate (%) against the level (level 0 = clean).
fn plot(
    path: &std::path::Path,
    rows: &[(Effect, f64, Summary)],
    clean: &Summary,
) -> Result<(), Box<dyn std::error::Error>> {
    // Text from the embedded DejaVu Sans: CI machines have no system fonts.
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    let root = BitMapBackend::new(path, (1500, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(
        "trocar-vision robustness (1280x720, 0.3-0.6 m, tilt 0-55 deg): detection and outliers (> 5 mm) per level",
        ("sans-serif", 22),
    )?;
    for (panel, effect) in root.split_evenly((2, 3)).iter().zip(Effect::ALL) {
        let pts: Vec<(f64, &Summary)> = std::iter::once((0.0, clean))
            .chain(rows.iter().filter(|r| r.0 == effect).map(|r| (r.1, &r.2)))
            .collect();
        let scale = if matches!(effect, Effect::Instruments | Effect::Hand) {
            100.0
        } else {
            1.0
        };
        let xmax = pts.iter().map(|p| p.0 * scale).fold(0.0, f64::max) * 1.05;
        let mut chart = ChartBuilder::on(panel)
            .caption(effect.name(), ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..xmax, 0.0..102.0)?;
        chart
            .configure_mesh()
            .x_desc(effect.unit())
            .y_desc("% of views")
            .label_style(("sans-serif", 14))
            .draw()?;
        let det: Vec<(f64, f64)> = pts
            .iter()
            .map(|(l, s)| (l * scale, s.detection_rate() * 100.0))
            .collect();
        let outl: Vec<(f64, f64)> = pts.iter().map(|(l, s)| (l * scale, s.outlier_rate() * 100.0)).collect();
        chart
            .draw_series(LineSeries::new(det.clone(), BLUE.stroke_width(2)))?
            .label("detected")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
        chart.draw_series(det.iter().map(|p| Circle::new(*p, 4, BLUE.filled())))?;
        chart
            .draw_series(LineSeries::new(outl.clone(), RED.stroke_width(2)))?
            .label("outliers (> 5 mm)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        chart.draw_series(outl.iter().map(|p| Cross::new(*p, 5, RED.stroke_width(2))))?;
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()?;
    }
    root.present()?;
    Ok(())
}
