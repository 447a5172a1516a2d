//! Calibration targets: the marker boards of `vision` (GridBoard, ChArUco) plus the plain
//! chessboard, which has no markers and therefore lives here rather than in `vision`.
//!
//! Board file: the TOML `vision` reads (`kind = "grid" | "charuco"`, see
//! [`trocar_vision::BoardSpec`]), or
//!
//! ```toml
//! kind = "chessboard"
//! inner_corners_x = 9      # inner corners per row (squares − 1)
//! inner_corners_y = 6
//! square_length_m = 0.025
//! ```
//!
//! Chessboard frame: origin at the top-left inner corner, +x along a row, +y down (the same
//! handedness as the 4.6 ArUco boards).

use std::path::Path;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use trocar_vision::BoardSpec;

/// A plain chessboard (OpenCV `findChessboardCorners` pattern).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Chessboard {
    pub inner_corners_x: u32,
    pub inner_corners_y: u32,
    pub square_length_m: f64,
    /// White paper around the squares when printed, m.
    #[serde(default = "default_margin")]
    pub margin_m: f64,
}

fn default_margin() -> f64 {
    0.01
}

impl Chessboard {
    pub fn validate(&self) -> Result<(), String> {
        if self.inner_corners_x < 2 || self.inner_corners_y < 2 {
            return Err("chessboard: inner_corners_x/inner_corners_y must be >= 2".into());
        }
        // findChessboardCorners cannot tell a square board's orientation; a symmetric one
        // would also make the corner order (and the board frame) ambiguous between views.
        if self.inner_corners_x == self.inner_corners_y {
            return Err(
                "chessboard: inner_corners_x and inner_corners_y must differ (else the orientation is ambiguous)"
                    .into(),
            );
        }
        if !(self.square_length_m.is_finite() && self.square_length_m > 0.0) {
            return Err("chessboard: square_length_m must be > 0".into());
        }
        if !(self.margin_m.is_finite() && self.margin_m >= 0.0) {
            return Err("chessboard: margin_m must be >= 0".into());
        }
        Ok(())
    }

    /// Inner corners in the board frame, row-major (the order OpenCV returns them in).
    pub fn corners(&self) -> Vec<Point3<f64>> {
        let s = self.square_length_m;
        (0..self.inner_corners_y)
            .flat_map(|y| (0..self.inner_corners_x).map(move |x| Point3::new(x as f64 * s, y as f64 * s, 0.0)))
            .collect()
    }
}

/// What a board file describes.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    Aruco(BoardSpec),
    Chessboard(Chessboard),
}

#[derive(Debug, thiserror::Error)]
pub enum TargetError {
    #[error("board file {path}: {reason}")]
    File { path: String, reason: String },
    #[error(transparent)]
    Board(#[from] trocar_vision::board::BoardError),
}

impl Target {
    pub fn load(path: &Path) -> Result<Self, TargetError> {
        let p = path.display().to_string();
        let file = |reason: String| TargetError::File {
            path: p.clone(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| file(e.to_string()))?;
        let table: toml::Table = toml::from_str(&text).map_err(|e| file(e.to_string()))?;
        let inner = match table.get("board") {
            Some(toml::Value::Table(t)) => t.clone(),
            _ => table,
        };
        if inner.get("kind").and_then(|k| k.as_str()) == Some("chessboard") {
            let mut t = inner;
            t.remove("kind");
            let c: Chessboard = t.try_into().map_err(|e: toml::de::Error| file(e.to_string()))?;
            c.validate().map_err(file)?;
            return Ok(Target::Chessboard(c));
        }
        Ok(Target::Aruco(BoardSpec::load(path)?))
    }

    /// The board file text (what `board` writes next to the image).
    pub fn to_toml(&self) -> String {
        match self {
            Target::Aruco(spec) => spec.to_toml(),
            Target::Chessboard(c) => format!("kind = \"chessboard\"\n{}", toml::to_string(c).unwrap_or_default()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chessboard_and_aruco_board_files_load() {
        let dir = tempfile::tempdir().unwrap();
        let c = Target::Chessboard(Chessboard {
            inner_corners_x: 9,
            inner_corners_y: 6,
            square_length_m: 0.025,
            margin_m: 0.01,
        });
        let p = dir.path().join("chess.toml");
        std::fs::write(&p, c.to_toml()).unwrap();
        assert_eq!(Target::load(&p).unwrap(), c);
        let g = Target::Aruco(BoardSpec::default_grid());
        let p = dir.path().join("grid.toml");
        std::fs::write(&p, g.to_toml()).unwrap();
        assert_eq!(Target::load(&p).unwrap(), g);
        std::fs::write(
            &p,
            "kind = \"chessboard\"\ninner_corners_x = 6\ninner_corners_y = 6\nsquare_length_m = 0.02\n",
        )
        .unwrap();
        assert!(Target::load(&p).unwrap_err().to_string().contains("ambiguous"));
    }
}
