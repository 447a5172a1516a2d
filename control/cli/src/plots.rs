//! PNG plots of a run (plotters, bitmap backend). Text is drawn with DejaVu Sans embedded in the
//! binary (the `dejavu` crate through plotters' `ab_glyph` backend): CI machines have no system
//! fonts. Every panel has a title with its series and units and labelled axes; `plots.txt`
//! beside the images still lists the axis ranges (docs/simulator.md §Outputs).
//!
//! - `errors.png`: three stacked panels over time: tip error ‖E_X‖ (mm, red), RCM error d (mm,
//!   blue), wall force ‖F_e‖ (N, black) with the hand force (N, orange).
//! - `path.png`: top view x–y (left) and side view x–z (right): desired X_d (blue), actual tip
//!   (red), true trocar (green).
//! - `swivel.png`: ψ (rad, black) over time with the safe band shaded (green).

use plotters::coord::Shift;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;
use trocar_sim::metrics::Row;
use trocar_sim::{write_run, RunOutput, Scenario};

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type PlotResult<T> = Result<T, Box<dyn std::error::Error>>;

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

/// Registers the embedded font once per process (plotters keeps a global font table).
fn ensure_font() {
    static FONT: std::sync::Once = std::sync::Once::new();
    FONT.call_once(|| {
        if plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular()).is_err() {
            eprintln!("warning: the embedded plot font did not load; plots have no text");
        }
    });
}

/// What a panel says about itself.
#[derive(Clone, Copy)]
struct Labels<'a> {
    title: &'a str,
    x: &'a str,
    y: &'a str,
}

fn panel(
    area: &Area,
    x: (f64, f64),
    y: (f64, f64),
    series: &[(&[(f64, f64)], RGBColor)],
    band: Option<(f64, f64)>,
    labels: Labels,
) -> PlotResult<()> {
    ensure_font();
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .caption(labels.title, ("sans-serif", 20))
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(labels.x)
        .y_desc(labels.y)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .draw()?;
    if let Some((lo, hi)) = band {
        chart.draw_series(std::iter::once(Rectangle::new(
            [(x.0, lo.max(y.0)), (x.1, hi.min(y.1))],
            RGBColor(200, 240, 200).filled(),
        )))?;
    }
    if y.0 < 0.0 && y.1 > 0.0 {
        chart.draw_series(LineSeries::new([(x.0, 0.0), (x.1, 0.0)], RGBColor(190, 190, 190)))?;
    }
    for (points, color) in series {
        // Width 1: thicker polylines get miter spikes on noisy series that overshoot the panel.
        chart.draw_series(LineSeries::new(points.iter().copied(), color.stroke_width(1)))?;
    }
    Ok(())
}

/// A simulator run folder with its pictures: [`write_run`]'s files, then [`write_plots`]'.
pub fn write_run_with_plots(run: &RunOutput, scenario: &Scenario, dir: &Path) -> anyhow::Result<()> {
    write_run(run, scenario, dir)?;
    write_plots(&run.rows, (run.swivel_band.min, run.swivel_band.max), dir)
        .map_err(|e| anyhow::anyhow!("cannot draw the plots in {}: {e}", dir.display()))
}

/// A progress bar on stderr for simulator runs (`RunOptions::progress`); drawn only when stderr
/// is a terminal.
pub struct ProgressBar(indicatif::ProgressBar);

impl ProgressBar {
    /// `Some` bar when stderr is a terminal, else `None` (no progress output in logs and CI).
    pub fn on_terminal() -> Option<std::sync::Arc<dyn trocar_sim::runner::Progress>> {
        use std::io::IsTerminal;
        std::io::stderr()
            .is_terminal()
            .then(|| std::sync::Arc::new(ProgressBar(indicatif::ProgressBar::hidden())) as _)
    }
}

impl trocar_sim::runner::Progress for ProgressBar {
    fn start(&self, name: &str, cycles: u64) {
        self.0.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        self.0.set_length(cycles);
        self.0.set_position(0);
        self.0.set_style(
            indicatif::ProgressStyle::with_template("{spinner} {msg} [{bar:40}] {percent}% sim {elapsed} eta {eta}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        self.0.set_message(name.to_string());
    }
    fn advance(&self, done: u64) {
        self.0.set_position(done);
    }
    fn finish(&self) {
        self.0.finish_and_clear();
    }
}

/// Write errors.png, path.png, swivel.png and plots.txt into `dir`.
pub fn write_plots(rows: &[Row], band: (f64, f64), dir: &Path) -> PlotResult<()> {
    let mut legend = String::new();
    let time: Vec<f64> = rows.iter().map(|r| r.truth.time).collect();
    let t_range = range(time.iter().copied());
    let pair = |f: &dyn Fn(&Row) -> f64| -> Vec<(f64, f64)> { rows.iter().map(|r| (r.truth.time, f(r))).collect() };

    // errors.png
    let tip = pair(&|r| r.truth.tip_error * 1e3);
    let rcm = pair(&|r| r.truth.rcm_error * 1e3);
    let wall = pair(&|r| r.truth.wall_force.norm());
    let hand = pair(&|r| r.truth.hand_force.norm());
    {
        let path = dir.join("errors.png");
        let root = BitMapBackend::new(&path, (1200, 900)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((3, 1));
        let y_tip = range(tip.iter().map(|p| p.1).chain([0.0]));
        let y_rcm = range(rcm.iter().map(|p| p.1).chain([0.0]));
        let y_f = range(wall.iter().chain(hand.iter()).map(|p| p.1).chain([0.0]));
        let time = |title, y| Labels {
            title,
            x: "time [s]",
            y,
        };
        panel(
            &panels[0],
            t_range,
            y_tip,
            &[(&tip, RED)],
            None,
            time("tip error |E_X| (red)", "mm"),
        )?;
        panel(
            &panels[1],
            t_range,
            y_rcm,
            &[(&rcm, BLUE)],
            None,
            time("RCM error d (blue)", "mm"),
        )?;
        panel(
            &panels[2],
            t_range,
            y_f,
            &[(&wall, BLACK), (&hand, RGBColor(255, 140, 0))],
            None,
            time("wall force |F_e| (black), hand force (orange)", "N"),
        )?;
        root.present()?;
        let _ = writeln!(
            legend,
            "errors.png: x = time [{:.3}, {:.3}] s in all three panels",
            t_range.0, t_range.1
        );
        let _ = writeln!(
            legend,
            "  top: tip error |E_X| (red) y = [{:.4}, {:.4}] mm",
            y_tip.0, y_tip.1
        );
        let _ = writeln!(
            legend,
            "  middle: RCM error d (blue) y = [{:.4}, {:.4}] mm",
            y_rcm.0, y_rcm.1
        );
        let _ = writeln!(
            legend,
            "  bottom: wall force |F_e| (black), hand force (orange) y = [{:.4}, {:.4}] N",
            y_f.0, y_f.1
        );
    }

    // path.png
    {
        let path = dir.join("path.png");
        let root = BitMapBackend::new(&path, (1400, 700)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((1, 2));
        for (k, (a, b, name)) in [(0usize, 1usize, "top x-y"), (0, 2, "side x-z")]
            .into_iter()
            .enumerate()
        {
            let desired: Vec<(f64, f64)> = rows
                .iter()
                .map(|r| (r.truth.desired_tip[a], r.truth.desired_tip[b]))
                .collect();
            let actual: Vec<(f64, f64)> = rows.iter().map(|r| (r.truth.tip[a], r.truth.tip[b])).collect();
            let trocar: Vec<(f64, f64)> = rows.iter().map(|r| (r.truth.trocar[a], r.truth.trocar[b])).collect();
            let all = || desired.iter().chain(actual.iter()).chain(trocar.iter());
            let (x0, x1) = range(all().map(|p| p.0));
            let (y0, y1) = range(all().map(|p| p.1));
            // Equal scales on both axes.
            let half = 0.5 * (x1 - x0).max(y1 - y0);
            let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
            let xr = (cx - half, cx + half);
            let yr = (cy - half, cy + half);
            panel(
                &panels[k],
                xr,
                yr,
                &[(&desired, BLUE), (&actual, RED), (&trocar, GREEN)],
                None,
                Labels {
                    title: if k == 0 {
                        "top view: desired X_d (blue), tip (red), trocar (green)"
                    } else {
                        "side view: desired X_d (blue), tip (red), trocar (green)"
                    },
                    x: "x [m]",
                    y: if k == 0 { "y [m]" } else { "z [m]" },
                },
            )?;
            let _ = writeln!(
                legend,
                "path.png {}: {name} view, horizontal [{:.4}, {:.4}] m, vertical [{:.4}, {:.4}] m; desired blue, actual red, trocar green",
                if k == 0 { "left" } else { "right" },
                xr.0,
                xr.1,
                yr.0,
                yr.1
            );
        }
        root.present()?;
    }

    // swivel.png
    {
        let path = dir.join("swivel.png");
        let root = BitMapBackend::new(&path, (1200, 500)).into_drawing_area();
        root.fill(&WHITE)?;
        let psi = pair(&|r| r.truth.swivel);
        let y = range(psi.iter().map(|p| p.1).chain([band.0, band.1]));
        panel(
            &root,
            t_range,
            y,
            &[(&psi, BLACK)],
            Some(band),
            Labels {
                title: "swivel angle psi (black), safe band (green)",
                x: "time [s]",
                y: "rad",
            },
        )?;
        root.present()?;
        let _ = writeln!(
            legend,
            "swivel.png: x = time [{:.3}, {:.3}] s, y = psi [{:.4}, {:.4}] rad (black); safe band [{:.4}, {:.4}] rad shaded green",
            t_range.0, t_range.1, y.0, y.1, band.0, band.1
        );
    }
    std::fs::write(dir.join("plots.txt"), legend)?;
    Ok(())
}

/// One panel of [`write_stacked`]: (time, value) points, its title and the value's unit.
pub type TimeSeries<'a> = (&'a [(f64, f64)], &'a str, &'a str);

/// One PNG of stacked time-series panels (one series each, colours in order: red, blue, black,
/// green, orange), each titled; returns each panel's y range.
pub fn write_stacked(path: &Path, panels: &[TimeSeries]) -> PlotResult<Vec<(f64, f64)>> {
    const COLOURS: [RGBColor; 5] = [RED, BLUE, BLACK, RGBColor(0, 150, 0), RGBColor(255, 140, 0)];
    let root = BitMapBackend::new(path, (1200, 300 * panels.len().max(1) as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((panels.len().max(1), 1));
    let t = range(panels.iter().flat_map(|p| p.0.iter().map(|q| q.0)));
    let mut ranges = Vec::with_capacity(panels.len());
    for (k, ((series, title, unit), area)) in panels.iter().zip(&areas).enumerate() {
        let y = range(series.iter().map(|p| p.1).chain([0.0]));
        let labels = Labels {
            title,
            x: "time [s]",
            y: unit,
        };
        panel(area, t, y, &[(series, COLOURS[k % COLOURS.len()])], None, labels)?;
        ranges.push(y);
    }
    root.present()?;
    Ok(ranges)
}
