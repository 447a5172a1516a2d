//! Printable board images at a stated physical size.
//!
//! The image is rasterised from the board's exact texture (`vision`'s [`Board::texture`], built
//! from OpenCV's own object points and marker bits — the same geometry the detector and the
//! renderer use), sampled at pixel centres at `dpi`. So a print at 100 % scale has exactly the
//! square and marker sizes of the board file; a caption under the board states them so that
//! whoever prints it can check with a ruler (printers love "fit to page").

use nalgebra::Point3;
use opencv::core::{Mat, Point, Scalar, CV_8UC1};
use opencv::prelude::*;
use trocar_vision::{Board, BoardSpec};

use crate::target::{Chessboard, Target};

/// A rendered printable board.
pub struct BoardImage {
    pub image: Mat,
    /// Printed size of the whole image incl. margin and caption, mm.
    pub width_mm: f64,
    pub height_mm: f64,
    /// The caption printed under the board.
    pub caption: String,
}

/// A board's printable pattern: grey value at a board-frame point (m; paper is white), the
/// pattern's size and top-left corner in the board frame, the margin and a caption.
struct Pattern {
    value: Box<dyn Fn(f64, f64) -> u8>,
    extent: (f64, f64),
    origin: (f64, f64),
    margin: f64,
    caption: String,
}

fn pattern(target: &Target) -> Result<Pattern, String> {
    match target {
        Target::Aruco(spec) => {
            let board = Board::new(spec).map_err(|e| e.to_string())?;
            let tex = board.texture(Some(255)).map_err(|e| e.to_string())?;
            let extent = board.extent_m();
            let caption = match spec {
                BoardSpec::Charuco {
                    dictionary,
                    squares_x,
                    squares_y,
                    square_length_m,
                    marker_length_m,
                    ..
                } => format!(
                    "ChArUco {squares_x}x{squares_y} {dictionary}, square {:.1} mm, marker {:.1} mm",
                    square_length_m * 1e3,
                    marker_length_m * 1e3
                ),
                BoardSpec::Grid {
                    dictionary,
                    markers_x,
                    markers_y,
                    marker_length_m,
                    separation_m,
                    first_id,
                    ..
                } => format!(
                    "GridBoard {markers_x}x{markers_y} {dictionary} ids from {first_id}, marker {:.1} mm, gap {:.1} mm",
                    marker_length_m * 1e3,
                    separation_m * 1e3
                ),
            };
            Ok(Pattern {
                value: Box::new(move |x, y| tex.value(x, y)),
                extent,
                origin: (0.0, 0.0),
                margin: spec.margin_m(),
                caption,
            })
        }
        Target::Chessboard(c) => {
            let Chessboard {
                inner_corners_x: nx,
                inner_corners_y: ny,
                square_length_m: s,
                margin_m,
            } = *c;
            // Squares start one square before the first inner corner (board frame origin).
            let (w, h) = ((nx + 1) as f64 * s, (ny + 1) as f64 * s);
            let f = move |x: f64, y: f64| {
                let (i, j) = (((x + s) / s).floor(), ((y + s) / s).floor());
                let inside = x >= -s && y >= -s && x < w - s && y < h - s;
                if inside && (i as i64 + j as i64) % 2 == 0 {
                    0
                } else {
                    255
                }
            };
            let caption = format!("chessboard {nx}x{ny} inner corners, square {:.1} mm", s * 1e3);
            // The board frame starts at the first inner corner, one square in from the pattern.
            Ok(Pattern {
                value: Box::new(f),
                extent: (w, h),
                origin: (-s, -s),
                margin: margin_m,
                caption,
            })
        }
    }
}

/// Rasterises `target` at `dpi` with a caption strip under the board.
pub fn render_board(target: &Target, dpi: f64) -> Result<BoardImage, String> {
    if !(dpi.is_finite() && (72.0..=2400.0).contains(&dpi)) {
        return Err(format!("--dpi {dpi}: must be in 72..=2400"));
    }
    let Pattern {
        value,
        extent: (w, h),
        origin: (ox, oy),
        margin,
        caption,
    } = pattern(target)?;
    let px_per_m = dpi / 0.0254;
    let caption_m = 0.012;
    let (cols, rows) = (
        ((w + 2.0 * margin) * px_per_m).round() as i32,
        ((h + 2.0 * margin + caption_m) * px_per_m).round() as i32,
    );
    let mut img = Mat::new_rows_cols_with_default(rows, cols, CV_8UC1, Scalar::all(255.0)).map_err(|e| e.message)?;
    {
        let data = img.data_typed_mut::<u8>().map_err(|e| e.message)?;
        let board_rows = ((h + 2.0 * margin) * px_per_m).round() as usize;
        for j in 0..board_rows.min(rows as usize) {
            let y = (j as f64 + 0.5) / px_per_m - margin + oy;
            for i in 0..cols as usize {
                let x = (i as f64 + 0.5) / px_per_m - margin + ox;
                data[j * cols as usize + i] = value(x, y);
            }
        }
    }
    let width_mm = cols as f64 / px_per_m * 1e3;
    let height_mm = rows as f64 / px_per_m * 1e3;
    let caption = format!(
        "{caption}; pattern {:.1} x {:.1} mm; print at 100 % ({dpi:.0} dpi, page {width_mm:.1} x {height_mm:.1} mm)",
        w * 1e3,
        h * 1e3
    );
    let font = opencv::imgproc::FONT_HERSHEY_SIMPLEX;
    let mut base = 0;
    let unit = opencv::imgproc::get_text_size(&caption, font, 1.0, 1, &mut base).map_err(|e| e.message)?;
    // Fit the caption to 95 % of the width and 40 % of the caption strip.
    let scale = (0.95 * cols as f64 / unit.width as f64).min(0.4 * caption_m * px_per_m / unit.height as f64);
    let thickness = ((scale * 1.5).round() as i32).max(1);
    let org = Point::new(
        (0.025 * cols as f64) as i32,
        ((h + 2.0 * margin + 0.6 * caption_m) * px_per_m) as i32,
    );
    opencv::imgproc::put_text(
        &mut img,
        &caption,
        org,
        font,
        scale,
        Scalar::all(0.0),
        thickness,
        opencv::imgproc::LINE_AA,
        false,
    )
    .map_err(|e| e.message)?;
    Ok(BoardImage {
        image: img,
        width_mm,
        height_mm,
        caption,
    })
}

/// The printed pixel of a board point (for tests): column, row.
pub fn board_point_px(target: &Target, p: &Point3<f64>, dpi: f64) -> Result<(f64, f64), String> {
    let pat = pattern(target)?;
    let k = dpi / 0.0254;
    Ok((
        (p.x - pat.origin.0 + pat.margin) * k - 0.5,
        (p.y - pat.origin.1 + pat.margin) * k - 0.5,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn printed_charuco_board_is_found_at_its_stated_size() {
        let spec = BoardSpec::charuco_5x7();
        let target = Target::Aruco(spec.clone());
        let b = render_board(&target, 150.0).unwrap();
        // 150 + 2·10 mm wide at 150 dpi.
        assert!((b.width_mm - 170.0).abs() < 0.2, "{}", b.width_mm);
        assert!(b.caption.contains("square 30.0 mm"), "{}", b.caption);
        assert!(b.caption.contains("pattern 150.0 x 210.0 mm"), "{}", b.caption);
        // The detector finds every marker and every ChArUco corner where the geometry says, to
        // the pixel quantisation of a binary print image (1 px = 0.17 mm at 150 dpi; a wrong
        // scale or origin would be off by many pixels at the far corners).
        let mut det = trocar_vision::Detector::new(Board::new(&spec).unwrap(), Default::default()).unwrap();
        let d = det.detect(&b.image, None).unwrap();
        assert_eq!(d.ids.len(), 17);
        assert_eq!(d.charuco_ids.len(), 24);
        let board = Board::new(&spec).unwrap();
        for (id, p) in d.charuco_ids.iter().zip(&d.charuco_corners) {
            let (u, v) = board_point_px(&target, &board.chessboard_corners()[*id as usize], 150.0).unwrap();
            assert!(
                (p.x as f64 - u).abs() < 1.0 && (p.y as f64 - v).abs() < 1.0,
                "corner {id}: {p} vs ({u}, {v})"
            );
        }
    }

    #[test]
    fn printed_chessboard_is_found() {
        let target = Target::Chessboard(Chessboard {
            inner_corners_x: 7,
            inner_corners_y: 5,
            square_length_m: 0.02,
            margin_m: 0.01,
        });
        let b = render_board(&target, 100.0).unwrap();
        let mut corners = opencv::core::Vector::<opencv::core::Point2f>::new();
        let found = opencv::calib3d::find_chessboard_corners_def(&b.image, opencv::core::Size::new(7, 5), &mut corners)
            .unwrap();
        assert!(found);
        let first = corners.get(0).unwrap();
        let (u, v) = board_point_px(&target, &Point3::origin(), 100.0).unwrap();
        // OpenCV may start at either end of a non-square board; check one of the two.
        let last = corners.get(34).unwrap();
        let near = |p: opencv::core::Point2f| (p.x as f64 - u).abs() < 1.0 && (p.y as f64 - v).abs() < 1.0;
        assert!(near(first) || near(last), "{first:?} / {last:?} vs ({u}, {v})");
        assert!(render_board(&target, 10.0).is_err());
    }
}
