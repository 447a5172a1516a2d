//! Robustness sweep on rendered images, one frame at a time (no filter): occlusion by
//! instrument- and hand-shaped occluders (0–60 % of the marker area), specular highlights,
//! lighting gradients, motion blur along the breathing direction, defocus. Per effect level:
//! detection rate (a pose reported), trocar error p50/p95 of the reported poses, outlier rate
//! (reported with trocar error > 1 mm) — ours (corner PnP + dense refinement with its edge
//! check) next to OpenCV's own pipeline on the same images.
//! `cargo bench -p trocar-vision --bench robustness [-- --views N --plot FILE.png]`

use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use trocar_vision::board::{Board, BoardSpec};
use trocar_vision::dataset::{camera_720p, default_trocar_in_board, percentile, View};
use trocar_vision::detect::{Detector, DetectorConfig};
use trocar_vision::pose::{estimate_pose, PoseConfig};
use trocar_vision::refine::{refine_pose, BoardEdges, RefineConfig};
use trocar_vision::render::{Effects, Highlight, Renderer};
use trocar_vision::sweep::{covered_fraction, hand, instrument, OpencvPipeline};

const OUTLIER_MM: f64 = 1.0;

struct Row {
    effect: &'static str,
    level: String,
    x: f64,
    n: usize,
    ours: (usize, Vec<f64>, usize),
    ocv: (usize, Vec<f64>, usize),
    covered: f64,
}

fn arg<T: std::str::FromStr>(name: &str) -> Option<T> {
    let a: Vec<String> = std::env::args().collect();
    a.iter()
        .position(|x| x == name)
        .and_then(|i| a.get(i + 1))
        .and_then(|v| v.parse().ok())
}

fn main() {
    let views_per_level: usize = arg("--views").unwrap_or(40);
    // Relative to the workspace root (cargo runs benches in the package folder).
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let plot: String = root
        .join(arg::<String>("--plot").unwrap_or_else(|| "target/vision-robustness.png".into()))
        .display()
        .to_string();
    let intr = camera_720p();
    let board = Board::new(&BoardSpec::default_grid()).unwrap();
    let edges = BoardEdges::new(&board).unwrap();
    let renderer = Renderer::new(intr.clone(), board.texture(None).unwrap(), 2);
    let mut det = Detector::new(board.clone(), DetectorConfig::default()).unwrap();
    let ocv = OpencvPipeline::new().unwrap();
    let trocar = default_trocar_in_board(&board);
    let rcfg = RefineConfig::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(15);
    // Views: 0.3–0.5 m, tilt 0–40° about a random axis, random roll.
    let views: Vec<View> = (0..views_per_level)
        .map(|_| {
            let mut v = View::new(
                rng.random_range(0.3..0.5),
                rng.random_range(0.0..40.0),
                rng.random_range(0.0..360.0),
            );
            v.roll_rad = rng.random_range(-0.3..0.3);
            v
        })
        .collect();
    type Make<'a> = Box<dyn Fn(&View, usize, &mut rand_chacha::ChaCha8Rng) -> Effects + 'a>;
    let (bd, it) = (&board, &intr);

    let base = |seed: usize| Effects {
        noise_sigma: 2.0,
        blur_sigma_px: 0.6,
        seed: seed as u64,
        ..Effects::default()
    };
    let board_px = |v: &View| -> ([f64; 2], f64) {
        let t = v.pose(bd);
        let c = it.project(&(t * bd.centre_m()).coords).unwrap();
        (([c.x, c.y]), 900.0 * 0.2 / v.distance_m)
    };
    let mut effects: Vec<(&'static str, String, f64, Make)> = Vec::new();
    for f in [0.0, 0.15, 0.3, 0.45, 0.6] {
        let fx: Make = Box::new(move |v, i, rng| {
            let mut e = base(i);
            let t = v.pose(bd);
            let (c, size) = board_px(v);
            while covered_fraction(bd, &t, it, &e.occluders) < f {
                let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let tip = [
                    c[0] + rng.random_range(-0.3..0.3) * size,
                    c[1] + rng.random_range(-0.4..0.4) * size,
                ];
                e.occluders.push(instrument(
                    tip,
                    a,
                    rng.random_range(0.06..0.1) * size,
                    2.0 * size,
                    rng.random_range(20..90),
                ));
            }
            e
        });
        effects.push(("instrument occlusion", format!("{:.0} %", f * 100.0), f * 100.0, fx));
    }
    for f in [0.15, 0.3, 0.45, 0.6] {
        let fx: Make = Box::new(move |v, i, rng| {
            let mut e = base(i);
            let t = v.pose(bd);
            let (c, size) = board_px(v);
            let mut scale = 0.3 * size;
            let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let off = [rng.random_range(-0.3..0.3) * size, rng.random_range(-0.3..0.3) * size];
            let value = rng.random_range(150..230);
            loop {
                e.occluders = hand([c[0] + off[0], c[1] + off[1]], a, scale, value);
                if covered_fraction(bd, &t, it, &e.occluders) >= f || scale > 4.0 * size {
                    break;
                }
                scale *= 1.08;
            }
            e
        });
        effects.push(("hand occlusion", format!("{:.0} %", f * 100.0), f * 100.0, fx));
    }
    for peak in [100.0, 250.0, 500.0] {
        let fx: Make = Box::new(move |v, i, rng| {
            let mut e = base(i);
            let (c, size) = board_px(v);
            for _ in 0..3 {
                e.highlights.push(Highlight {
                    centre_px: [
                        c[0] + rng.random_range(-0.4..0.4) * size,
                        c[1] + rng.random_range(-0.5..0.5) * size,
                    ],
                    sigma_px: rng.random_range(0.05..0.12) * size,
                    peak,
                });
            }
            e
        });
        effects.push(("specular highlights", format!("3 × +{peak:.0}"), peak, fx));
    }
    for g in [0.4, 0.8, 1.2] {
        let fx: Make = Box::new(move |_, i, rng| {
            let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            Effects {
                gain: 0.8,
                gradient: [g * a.cos(), g * a.sin()],
                ..base(i)
            }
        });
        effects.push(("lighting gradient", format!("{g:.1} / image"), g, fx));
    }
    for len in [2.0, 5.0, 10.0] {
        let fx: Make = Box::new(move |v, i, _| {
            // The breathing direction: the board normal (board +z), projected at the board centre.
            let t = v.pose(bd);
            let c = bd.centre_m();
            let a = it.project(&(t * c).coords).unwrap();
            let b = it.project(&(t * Point3::new(c.x, c.y, -0.005)).coords).unwrap();
            let d = (b - a).normalize();
            Effects {
                motion_blur_px: [len * d.x, len * d.y],
                ..base(i)
            }
        });
        effects.push(("motion blur (breathing)", format!("{len:.0} px"), len, fx));
    }
    for r in [1.0, 2.0, 3.0] {
        let fx: Make = Box::new(move |_, i, _| Effects {
            defocus_radius_px: r,
            ..base(i)
        });
        effects.push(("defocus", format!("disc r = {r:.0} px"), r, fx));
    }
    let mut rows = Vec::new();
    for (effect, level, x, make) in &effects {
        let mut row = Row {
            effect,
            level: level.clone(),
            x: *x,
            n: views.len(),
            ours: (0, vec![], 0),
            ocv: (0, vec![], 0),
            covered: 0.0,
        };
        for (i, v) in views.iter().enumerate() {
            let truth = v.pose(&board);
            let e = make(v, i, &mut rng);
            row.covered += covered_fraction(&board, &truth, &intr, &e.occluders) / views.len() as f64;
            let img = renderer.render(&truth, &e).unwrap();
            let err = |t: &nalgebra::Isometry3<f64>| (t * trocar - truth * trocar).norm() * 1e3;
            let ours = det
                .detect(&img, Some(&intr))
                .ok()
                .and_then(|d| {
                    let p = estimate_pose(&d, &board, &intr, &PoseConfig::default()).ok()?;
                    refine_pose(&img, &p, &d.ids, &edges, &intr, &rcfg).ok()
                })
                .map(|r| err(&r.pose.t_cam_board));
            if let Some(e) = ours {
                row.ours.0 += 1;
                row.ours.1.push(e);
                row.ours.2 += (e > OUTLIER_MM) as usize;
            }
            if let Ok(Some(t)) = ocv.pose(&img, &board, &intr) {
                let e = err(&t);
                row.ocv.0 += 1;
                row.ocv.1.push(e);
                row.ocv.2 += (e > OUTLIER_MM) as usize;
            }
        }
        rows.push(row);
    }
    println!("views per level: {views_per_level} (0.3–0.5 m, tilt 0–40°), 1280 × 720, noise σ 2, blur σ 0.6 px; outlier = trocar error > {OUTLIER_MM} mm");
    println!("| effect | level | covered % | ours detected % | ours trocar mm p50 | p95 | ours outliers % | OpenCV detected % | OpenCV mm p50 | p95 | OpenCV outliers % |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        let pct = |k: usize| 100.0 * k as f64 / r.n as f64;
        println!(
            "| {} | {} | {:.0} | {:.0} | {:.3} | {:.3} | {:.1} | {:.0} | {:.3} | {:.3} | {:.1} |",
            r.effect,
            r.level,
            100.0 * r.covered,
            pct(r.ours.0),
            percentile(&r.ours.1, 50.0),
            percentile(&r.ours.1, 95.0),
            pct(r.ours.2),
            pct(r.ocv.0),
            percentile(&r.ocv.1, 50.0),
            percentile(&r.ocv.1, 95.0),
            pct(r.ocv.2),
        );
    }
    draw_plot(&rows, &plot).unwrap();
    println!("\nplot: {plot}");
}

/// One panel per effect: detection rate (solid) and outlier rate (thin) against the level,
/// ours (blue) and OpenCV's (orange).
fn draw_plot(rows: &[Row], path: &str) -> opencv::Result<()> {
    use opencv::core::{Point, Scalar};
    use opencv::imgproc::{line, put_text, rectangle, FONT_HERSHEY_SIMPLEX, LINE_AA};
    let mut names: Vec<&str> = rows.iter().map(|r| r.effect).collect();
    names.dedup();
    let (pw, ph) = (420, 300);
    let cols = 3;
    let nrows = names.len().div_ceil(cols);
    let mut img = opencv::core::Mat::new_rows_cols_with_default(
        (ph * nrows as i32) + 40,
        pw * cols as i32,
        opencv::core::CV_8UC3,
        Scalar::all(255.0),
    )?;
    let blue = Scalar::new(180.0, 90.0, 20.0, 0.0);
    let orange = Scalar::new(20.0, 130.0, 250.0, 0.0);
    let grey = Scalar::all(150.0);
    put_text(
        &mut img,
        "detection % (thick) and outliers > 1 mm % (thin): ours blue, OpenCV orange",
        Point::new(10, 25),
        FONT_HERSHEY_SIMPLEX,
        0.6,
        Scalar::all(0.0),
        1,
        LINE_AA,
        false,
    )?;
    for (k, name) in names.iter().enumerate() {
        let (ox, oy) = ((k % cols) as i32 * pw, 40 + (k / cols) as i32 * ph);
        let (x0, y0, x1, y1) = (ox + 50, oy + 40, ox + pw - 20, oy + ph - 50);
        rectangle(
            &mut img,
            opencv::core::Rect::new(x0, y0, x1 - x0, y1 - y0),
            grey,
            1,
            LINE_AA,
            0,
        )?;
        put_text(
            &mut img,
            name,
            Point::new(ox + 50, oy + 28),
            FONT_HERSHEY_SIMPLEX,
            0.55,
            Scalar::all(0.0),
            1,
            LINE_AA,
            false,
        )?;
        for pct in [0, 50, 100] {
            let y = y1 - (y1 - y0) * pct / 100;
            put_text(
                &mut img,
                &format!("{pct}"),
                Point::new(ox + 15, y + 5),
                FONT_HERSHEY_SIMPLEX,
                0.4,
                Scalar::all(0.0),
                1,
                LINE_AA,
                false,
            )?;
        }
        let rs: Vec<&Row> = rows.iter().filter(|r| r.effect == *name).collect();
        let n = rs.len().max(2) - 1;
        let px = |i: usize| x0 + 10 + (x1 - x0 - 20) * i as i32 / n as i32;
        let py = |v: f64| y1 - ((y1 - y0) as f64 * v / 100.0) as i32;
        for (i, r) in rs.iter().enumerate() {
            put_text(
                &mut img,
                &r.level,
                Point::new(px(i) - 20, y1 + 18 + 14 * (i as i32 % 2)),
                FONT_HERSHEY_SIMPLEX,
                0.35,
                Scalar::all(0.0),
                1,
                LINE_AA,
                false,
            )?;
        }
        for (series, colour) in [(0, blue), (1, orange)] {
            let vals = |r: &Row| {
                let s = if series == 0 { &r.ours } else { &r.ocv };
                (100.0 * s.0 as f64 / r.n as f64, 100.0 * s.2 as f64 / r.n as f64)
            };
            for i in 1..rs.len() {
                let (a, b) = (vals(rs[i - 1]), vals(rs[i]));
                line(
                    &mut img,
                    Point::new(px(i - 1), py(a.0)),
                    Point::new(px(i), py(b.0)),
                    colour,
                    3,
                    LINE_AA,
                    0,
                )?;
                line(
                    &mut img,
                    Point::new(px(i - 1), py(a.1)),
                    Point::new(px(i), py(b.1)),
                    colour,
                    1,
                    LINE_AA,
                    0,
                )?;
            }
            for (i, r) in rs.iter().enumerate() {
                let v = vals(r);
                opencv::imgproc::circle(&mut img, Point::new(px(i), py(v.0)), 4, colour, -1, LINE_AA, 0)?;
            }
        }
        let _ = rs.first().map(|r| r.x);
    }
    if !opencv::imgcodecs::imwrite_def(path, &img)? {
        panic!("cannot write the plot {path}");
    }
    Ok(())
}
