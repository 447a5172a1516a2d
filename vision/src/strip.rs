//! Frame strip for reports (`[overlay] strip`): the overlay frames whose capture time crosses
//! 0, every_s, 2·every_s … after the first frame (at most `max` of them), each scaled to
//! [`TILE_WIDTH_PX`] wide, written side by side as one PNG at exit (two rows when more than
//! three).

use std::path::{Path, PathBuf};

use opencv::core::{Mat, Rect, Scalar, Size, CV_8UC3};
use opencv::imgproc;
use opencv::prelude::*;

pub const TILE_WIDTH_PX: i32 = 480;

pub struct FrameStrip {
    path: PathBuf,
    every_ns: u64,
    max: usize,
    first_ns: Option<u64>,
    /// The next crossing k·every_ns (relative to the first frame) to take.
    next_k: u64,
    tiles: Vec<Mat>,
}

/// (columns, rows) for `n` tiles.
pub fn tiling(n: usize) -> (usize, usize) {
    if n > 3 {
        (n.div_ceil(2), 2)
    } else {
        (n, 1)
    }
}

impl FrameStrip {
    pub fn new(path: &Path, frames: usize, every_s: f64) -> Self {
        FrameStrip {
            path: path.to_path_buf(),
            every_ns: ((every_s * 1e9) as u64).max(1),
            max: frames,
            first_ns: None,
            next_k: 0,
            tiles: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.tiles.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tiles.is_empty()
    }

    /// Offers a drawn overlay frame; keeps a scaled copy if it is the next crossing.
    pub fn offer(&mut self, img: &Mat, capture_ns: u64) -> opencv::Result<()> {
        if self.tiles.len() >= self.max || img.cols() <= 0 {
            return Ok(());
        }
        let first = *self.first_ns.get_or_insert(capture_ns);
        let elapsed = capture_ns.saturating_sub(first);
        if elapsed < self.next_k * self.every_ns {
            return Ok(());
        }
        // A gap longer than every_s takes one frame and skips the crossings it jumped over.
        self.next_k = elapsed / self.every_ns + 1;
        let h = ((img.rows() as f64 * TILE_WIDTH_PX as f64 / img.cols() as f64).round() as i32).max(1);
        let mut tile = Mat::default();
        imgproc::resize(
            img,
            &mut tile,
            Size::new(TILE_WIDTH_PX, h),
            0.0,
            0.0,
            imgproc::INTER_AREA,
        )?;
        if tile.channels() == 1 {
            let mut c = Mat::default();
            imgproc::cvt_color_def(&tile, &mut c, imgproc::COLOR_GRAY2BGR)?;
            tile = c;
        }
        self.tiles.push(tile);
        Ok(())
    }

    /// The tiles side by side (black where a row is short); None without tiles.
    pub fn compose(&self) -> opencv::Result<Option<Mat>> {
        let Some(h) = self.tiles.iter().map(|t| t.rows()).max() else {
            return Ok(None);
        };
        let (cols, rows) = tiling(self.tiles.len());
        let mut canvas =
            Mat::new_rows_cols_with_default(h * rows as i32, TILE_WIDTH_PX * cols as i32, CV_8UC3, Scalar::all(0.0))?;
        for (i, t) in self.tiles.iter().enumerate() {
            let (c, r) = ((i % cols) as i32, (i / cols) as i32);
            let mut roi = canvas.roi_mut(Rect::new(c * TILE_WIDTH_PX, r * h, t.cols(), t.rows()))?;
            t.copy_to(&mut roi)?;
        }
        Ok(Some(canvas))
    }

    /// Writes the PNG (nothing, with a warning, if no frame was kept).
    pub fn write(&self) -> anyhow::Result<()> {
        let Some(img) = self.compose()? else {
            tracing::warn!("overlay.strip: no frames, {} not written", self.path.display());
            return Ok(());
        };
        if !opencv::imgcodecs::imwrite_def(&self.path, &img)? {
            anyhow::bail!("overlay.strip: cannot write {}", self.path.display());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn takes_each_crossing_once_and_tiles_in_two_rows_above_three() {
        let mut s = FrameStrip::new(Path::new("unused.png"), 5, 1.0);
        let img = Mat::new_rows_cols_with_default(300, 400, opencv::core::CV_8UC1, Scalar::all(90.0)).unwrap();
        // 4 fps for 3.2 s, then a 3 s gap, then more frames: crossings 0, 1, 2, 3 and one after the gap.
        let mut times: Vec<u64> = (0..13).map(|i| 10_000_000_000 + i * 250_000_000).collect();
        times.extend([16_500_000_000, 16_750_000_000, 17_000_000_000, 17_250_000_000]);
        let mut kept = vec![];
        for t in times {
            let before = s.len();
            s.offer(&img, t).unwrap();
            if s.len() > before {
                kept.push(t);
            }
        }
        assert_eq!(
            kept,
            [
                10_000_000_000,
                11_000_000_000,
                12_000_000_000,
                13_000_000_000,
                16_500_000_000
            ]
        );
        let c = s.compose().unwrap().unwrap();
        assert_eq!((c.cols(), c.rows()), (3 * TILE_WIDTH_PX, 2 * 360));
        assert_eq!(tiling(3), (3, 1));
        assert_eq!(tiling(6), (3, 2));
        assert_eq!(tiling(7), (4, 2));
    }
}
