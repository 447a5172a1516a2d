//! Marker boards (ArUco GridBoard, ChArUco) and the OpenCV 4.6 board-frame convention.
//!
//! **Board frame (OpenCV 4.6.0, opencv_contrib PR #3174):** origin at the board's *top-left*
//! corner as printed (top-left corner of marker `first_id` for a GridBoard, of the top-left
//! chessboard square for ChArUco), +x to the right, +y *down*, so +z = x × y points *into* the
//! board, away from a camera that faces it. A board facing the camera squarely therefore has
//! R_cam_board = I. OpenCV ≤ 4.5.5 used the bottom-left corner with +y up; offsets written for
//! that convention must be converted (y' = H − y, z' = −z). `board_frame_matches_opencv_4_6`
//! pins this down.
//!
//! **ChArUco in 4.6:** the chessboard pattern for an *even* number of rows differs from 4.5 and
//! from 4.7+'s legacy mode (opencv_contrib #3291); [`BoardSpec::validate`] warns by refusing even
//! `squares_y` unless `allow_even_rows` is set.

use nalgebra::Point3;
use opencv::aruco::{self, BoardTraitConst, CharucoBoardTraitConst, DictionaryTraitConst};
use opencv::core::{Mat, Ptr};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::render::{BoardTexture, Rect, DEFAULT_BACKGROUND};

/// Board description as written in a config or board file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum BoardSpec {
    Grid {
        dictionary: String,
        markers_x: u32,
        markers_y: u32,
        marker_length_m: f64,
        separation_m: f64,
        #[serde(default)]
        first_id: u32,
        /// White paper around the markers (renderer only), m.
        #[serde(default = "default_margin")]
        margin_m: f64,
    },
    Charuco {
        dictionary: String,
        squares_x: u32,
        squares_y: u32,
        square_length_m: f64,
        marker_length_m: f64,
        #[serde(default = "default_margin")]
        margin_m: f64,
        #[serde(default)]
        allow_even_rows: bool,
    },
}

fn default_margin() -> f64 {
    BoardSpec::DEFAULT_MARGIN_M
}

impl BoardSpec {
    /// White paper around the markers when the config does not say (m).
    pub const DEFAULT_MARGIN_M: f64 = 0.01;
}

#[derive(Debug, thiserror::Error)]
pub enum BoardError {
    #[error("board: field `{field}`: {reason}")]
    Field { field: &'static str, reason: String },
    #[error("board file {path}: {reason}")]
    File { path: String, reason: String },
    #[error("board: OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// The names OpenCV 4.6 knows (`cv::aruco::PREDEFINED_DICTIONARY_NAME`), in enum order.
pub const DICTIONARIES: [&str; 21] = [
    "DICT_4X4_50",
    "DICT_4X4_100",
    "DICT_4X4_250",
    "DICT_4X4_1000",
    "DICT_5X5_50",
    "DICT_5X5_100",
    "DICT_5X5_250",
    "DICT_5X5_1000",
    "DICT_6X6_50",
    "DICT_6X6_100",
    "DICT_6X6_250",
    "DICT_6X6_1000",
    "DICT_7X7_50",
    "DICT_7X7_100",
    "DICT_7X7_250",
    "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL",
    "DICT_APRILTAG_16h5",
    "DICT_APRILTAG_25h9",
    "DICT_APRILTAG_36h10",
    "DICT_APRILTAG_36h11",
];

/// Code count of each dictionary in [`DICTIONARIES`].
const DICTIONARY_SIZES: [u32; 21] = [
    50, 100, 250, 1000, 50, 100, 250, 1000, 50, 100, 250, 1000, 50, 100, 250, 1000, 1024, 30, 35, 2320, 587,
];

/// Dictionary index (OpenCV enum value) by name.
pub fn dictionary_index(name: &str) -> Result<usize, BoardError> {
    let upper = name.to_ascii_uppercase();
    DICTIONARIES
        .iter()
        .position(|d| d.to_ascii_uppercase() == upper)
        .ok_or_else(|| BoardError::Field {
            field: "dictionary",
            reason: format!("unknown `{name}`; one of {}", DICTIONARIES.join(", ")),
        })
}

impl BoardSpec {
    /// The 5 × 7 DICT_5X5_100 GridBoard (30 mm markers, 6 mm gap; 174 × 246 mm, fits A4) used
    /// by the tests and the sample configs.
    pub fn default_grid() -> Self {
        BoardSpec::Grid {
            dictionary: "DICT_5X5_100".into(),
            markers_x: 5,
            markers_y: 7,
            marker_length_m: 0.03,
            separation_m: 0.006,
            first_id: 0,
            margin_m: 0.01,
        }
    }

    /// A 5 × 7 DICT_4X4_50 ChArUco board (30 mm squares, 22 mm markers; 17 markers, 24
    /// chessboard corners), the tests' ChArUco board.
    pub fn charuco_5x7() -> Self {
        BoardSpec::Charuco {
            dictionary: "DICT_4X4_50".into(),
            squares_x: 5,
            squares_y: 7,
            square_length_m: 0.03,
            marker_length_m: 0.022,
            margin_m: 0.01,
            allow_even_rows: false,
        }
    }

    pub fn dictionary(&self) -> &str {
        match self {
            BoardSpec::Grid { dictionary, .. } | BoardSpec::Charuco { dictionary, .. } => dictionary,
        }
    }

    pub fn margin_m(&self) -> f64 {
        match self {
            BoardSpec::Grid { margin_m, .. } | BoardSpec::Charuco { margin_m, .. } => *margin_m,
        }
    }

    /// Checks sizes and id ranges; errors name the field.
    pub fn validate(&self) -> Result<(), BoardError> {
        let field = |field, reason: String| Err(BoardError::Field { field, reason });
        let pos = |v: f64, name| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                field(name, format!("must be > 0 (got {v})"))
            }
        };
        let di = dictionary_index(self.dictionary())?;
        if !(self.margin_m().is_finite() && self.margin_m() >= 0.0) {
            return field("margin_m", "must be >= 0".into());
        }
        match *self {
            BoardSpec::Grid {
                markers_x,
                markers_y,
                marker_length_m,
                separation_m,
                first_id,
                ..
            } => {
                if markers_x == 0 || markers_y == 0 {
                    return field("markers_x/markers_y", "must be >= 1".into());
                }
                pos(marker_length_m, "marker_length_m")?;
                if !(separation_m.is_finite() && separation_m >= 0.0) {
                    return field("separation_m", "must be >= 0".into());
                }
                let last = first_id as u64 + markers_x as u64 * markers_y as u64;
                if last > DICTIONARY_SIZES[di] as u64 {
                    return field(
                        "first_id",
                        format!(
                            "ids up to {} exceed {} ({} codes)",
                            last - 1,
                            DICTIONARIES[di],
                            DICTIONARY_SIZES[di]
                        ),
                    );
                }
            }
            BoardSpec::Charuco {
                squares_x,
                squares_y,
                square_length_m,
                marker_length_m,
                allow_even_rows,
                ..
            } => {
                if squares_x < 2 || squares_y < 2 {
                    return field("squares_x/squares_y", "must be >= 2".into());
                }
                pos(square_length_m, "square_length_m")?;
                pos(marker_length_m, "marker_length_m")?;
                if marker_length_m >= square_length_m {
                    return field("marker_length_m", "must be smaller than square_length_m".into());
                }
                if squares_y % 2 == 0 && !allow_even_rows {
                    return field(
                        "squares_y",
                        "even row counts give a different pattern in OpenCV 4.6 than in 4.5/4.7-legacy \
                         (opencv_contrib #3291); use an odd count or set allow_even_rows for a 4.6-generated board"
                            .into(),
                    );
                }
                let markers = (squares_x as u64 * squares_y as u64) / 2;
                if markers > DICTIONARY_SIZES[di] as u64 {
                    return field(
                        "dictionary",
                        format!("{} has fewer than {markers} codes", DICTIONARIES[di]),
                    );
                }
            }
        }
        Ok(())
    }

    /// Reads a board file (TOML with the fields of [`BoardSpec`], or a `[board]` table).
    pub fn load(path: &std::path::Path) -> Result<Self, BoardError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| BoardError::File {
            path: p.clone(),
            reason: e.to_string(),
        })?;
        let value: toml::Table = toml::from_str(&text).map_err(|e| BoardError::File {
            path: p.clone(),
            reason: e.to_string(),
        })?;
        let table = match value.get("board") {
            Some(toml::Value::Table(t)) => t.clone(),
            _ => value,
        };
        let spec: BoardSpec = table.try_into().map_err(|e: toml::de::Error| BoardError::File {
            path: p,
            reason: e.to_string(),
        })?;
        spec.validate()?;
        Ok(spec)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }
}

/// One marker of a board: id and its four corners in the board frame (OpenCV order: clockwise
/// from top-left as seen by a camera facing the board).
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerGeometry {
    pub id: i32,
    pub corners: [Point3<f64>; 4],
}

/// A built board: the OpenCV objects plus its geometry in the 4.6 board frame.
pub struct Board {
    spec: BoardSpec,
    dictionary: Ptr<aruco::Dictionary>,
    board: Ptr<aruco::Board>,
    charuco: Option<Ptr<aruco::CharucoBoard>>,
    markers: Vec<MarkerGeometry>,
    chessboard_corners: Vec<Point3<f64>>,
}

impl Clone for Board {
    fn clone(&self) -> Self {
        // The OpenCV objects are immutable after creation; rebuilding is cheap and avoids
        // sharing a Ptr between threads.
        Board::new(&self.spec).expect("a board that was built once builds again")
    }
}

impl std::fmt::Debug for Board {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Board")
            .field("spec", &self.spec)
            .field("markers", &self.markers.len())
            .finish()
    }
}

fn dictionary_ptr(name: &str) -> Result<Ptr<aruco::Dictionary>, BoardError> {
    Ok(aruco::Dictionary::get(dictionary_index(name)? as i32)?)
}

impl Board {
    pub fn new(spec: &BoardSpec) -> Result<Self, BoardError> {
        spec.validate()?;
        let dictionary = dictionary_ptr(spec.dictionary())?;
        let (board, charuco): (Ptr<aruco::Board>, _) = match *spec {
            BoardSpec::Grid {
                markers_x,
                markers_y,
                marker_length_m,
                separation_m,
                first_id,
                ..
            } => {
                let g = aruco::GridBoard::create(
                    markers_x as i32,
                    markers_y as i32,
                    marker_length_m as f32,
                    separation_m as f32,
                    &dictionary,
                    first_id as i32,
                )?;
                (g.into(), None)
            }
            BoardSpec::Charuco {
                squares_x,
                squares_y,
                square_length_m,
                marker_length_m,
                ..
            } => {
                // `Ptr` is not `Clone`: make one for the `Board` view and one for ChArUco calls.
                let make = || {
                    aruco::CharucoBoard::create(
                        squares_x as i32,
                        squares_y as i32,
                        square_length_m as f32,
                        marker_length_m as f32,
                        &dictionary,
                    )
                };
                (make()?.into(), Some(make()?))
            }
        };
        let ids = board.ids();
        let obj = board.obj_points();
        let markers = ids
            .iter()
            .zip(obj.iter())
            .map(|(id, c)| MarkerGeometry {
                id,
                corners: [0, 1, 2, 3].map(|k| {
                    let p = c.get(k).unwrap_or_default();
                    Point3::new(p.x as f64, p.y as f64, p.z as f64)
                }),
            })
            .collect();
        let chessboard_corners = charuco
            .as_ref()
            .map(|c| {
                c.chessboard_corners()
                    .iter()
                    .map(|p| Point3::new(p.x as f64, p.y as f64, p.z as f64))
                    .collect()
            })
            .unwrap_or_default();
        Ok(Board {
            spec: spec.clone(),
            dictionary,
            board,
            charuco,
            markers,
            chessboard_corners,
        })
    }

    pub fn spec(&self) -> &BoardSpec {
        &self.spec
    }
    pub fn dictionary(&self) -> &Ptr<aruco::Dictionary> {
        &self.dictionary
    }
    pub fn cv_board(&self) -> &Ptr<aruco::Board> {
        &self.board
    }
    pub fn cv_charuco(&self) -> Option<&Ptr<aruco::CharucoBoard>> {
        self.charuco.as_ref()
    }
    pub fn markers(&self) -> &[MarkerGeometry] {
        &self.markers
    }
    /// ChArUco inner chessboard corners (index = charuco id); empty for a GridBoard.
    pub fn chessboard_corners(&self) -> &[Point3<f64>] {
        &self.chessboard_corners
    }
    pub fn marker(&self, id: i32) -> Option<&MarkerGeometry> {
        self.markers.iter().find(|m| m.id == id)
    }
    pub fn bits_per_side(&self) -> i32 {
        self.dictionary.marker_size()
    }
    pub fn marker_length_m(&self) -> f64 {
        match self.spec {
            BoardSpec::Grid { marker_length_m, .. } | BoardSpec::Charuco { marker_length_m, .. } => marker_length_m,
        }
    }

    /// Width and height of the printed pattern (without margin), board frame, m.
    pub fn extent_m(&self) -> (f64, f64) {
        match self.spec {
            BoardSpec::Grid {
                markers_x,
                markers_y,
                marker_length_m: l,
                separation_m: s,
                ..
            } => (markers_x as f64 * (l + s) - s, markers_y as f64 * (l + s) - s),
            BoardSpec::Charuco {
                squares_x,
                squares_y,
                square_length_m,
                ..
            } => (squares_x as f64 * square_length_m, squares_y as f64 * square_length_m),
        }
    }

    /// Centre of the pattern in the board frame.
    pub fn centre_m(&self) -> Point3<f64> {
        let (w, h) = self.extent_m();
        Point3::new(w / 2.0, h / 2.0, 0.0)
    }

    /// Marker bits incl. a 1-bit black border as rows of 0/255, from OpenCV's own `drawMarker`
    /// at one pixel per bit.
    pub fn marker_bits(&self, id: i32) -> Result<Vec<Vec<u8>>, BoardError> {
        let n = self.bits_per_side() + 2;
        let mut img = Mat::default();
        self.dictionary.draw_marker(id, n, &mut img, 1)?;
        (0..n)
            .map(|r| {
                (0..n)
                    .map(|c| Ok(*img.at_2d::<u8>(r, c)?))
                    .collect::<Result<Vec<u8>, BoardError>>()
            })
            .collect()
    }

    /// The printed board as an exact texture for the renderer: white paper (with margin) on
    /// `background`, black ChArUco squares, and every marker's bit cells at its object points.
    pub fn texture(&self, background: Option<u8>) -> Result<BoardTexture, BoardError> {
        let (w, h) = self.extent_m();
        let m = self.spec.margin_m();
        let mut rects = vec![Rect {
            x0: -m,
            y0: -m,
            x1: w + m,
            y1: h + m,
            value: 255,
        }];
        if let BoardSpec::Charuco {
            squares_x,
            squares_y,
            square_length_m: sl,
            ..
        } = self.spec
        {
            for sy in 0..squares_y {
                for sx in 0..squares_x {
                    let (cx, cy) = ((sx as f64 + 0.5) * sl, (sy as f64 + 0.5) * sl);
                    let has_marker = self.markers.iter().any(|mk| {
                        let (x0, y0, x1, y1) = bounds(&mk.corners);
                        cx > x0 && cx < x1 && cy > y0 && cy < y1
                    });
                    if !has_marker {
                        let (x0, y0) = (sx as f64 * sl, sy as f64 * sl);
                        rects.push(Rect {
                            x0,
                            y0,
                            x1: x0 + sl,
                            y1: y0 + sl,
                            value: 0,
                        });
                    }
                }
            }
        }
        for mk in &self.markers {
            let (x0, y0, x1, y1) = bounds(&mk.corners);
            // Corner 0 is top-left and corner 1 top-right in the 4.6 frame (+y down): bit row r
            // runs along +y, bit column c along +x. A marker stored otherwise is refused rather
            // than rendered wrong.
            let c = &mk.corners;
            if !((c[0].x - x0).abs() < 1e-6 && (c[0].y - y0).abs() < 1e-6 && (c[2].x - x1).abs() < 1e-6) {
                return Err(BoardError::Field {
                    field: "kind",
                    reason: format!("marker {} corners are not in the 4.6 top-left, +y-down order", mk.id),
                });
            }
            let bits = self.marker_bits(mk.id)?;
            let n = bits.len();
            let cell = (x1 - x0) / n as f64;
            for (r, row) in bits.iter().enumerate() {
                for (col, &v) in row.iter().enumerate() {
                    rects.push(Rect {
                        x0: x0 + col as f64 * cell,
                        y0: y0 + r as f64 * cell,
                        x1: if col + 1 == n { x1 } else { x0 + (col + 1) as f64 * cell },
                        y1: if r + 1 == n { y1 } else { y0 + (r + 1) as f64 * cell },
                        value: v,
                    });
                }
            }
        }
        Ok(BoardTexture::from_rects(
            background.unwrap_or(DEFAULT_BACKGROUND),
            &rects,
        ))
    }
}

fn bounds(c: &[Point3<f64>; 4]) -> (f64, f64, f64, f64) {
    let xs = c.iter().map(|p| p.x);
    let ys = c.iter().map(|p| p.y);
    (
        xs.clone().fold(f64::MAX, f64::min),
        ys.clone().fold(f64::MAX, f64::min),
        xs.fold(f64::MIN, f64::max),
        ys.fold(f64::MIN, f64::max),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_board_frame_is_the_4_6_top_left_y_down_convention() {
        let b = Board::new(&BoardSpec::default_grid()).unwrap();
        let m0 = b.marker(0).unwrap();
        // Marker 0 at the origin, corners clockwise seen from the camera, +y down: (0,0), (L,0),
        // (L,L), (0,L); marker 1 to its right, marker 5 (markers_x = 5) below it.
        let l = 0.03;
        let expect = [(0.0, 0.0), (l, 0.0), (l, l), (0.0, l)];
        for (c, e) in m0.corners.iter().zip(expect) {
            assert!(
                (c.x - e.0).abs() < 1e-6 && (c.y - e.1).abs() < 1e-6 && c.z == 0.0,
                "{:?}",
                m0.corners
            );
        }
        assert!((b.marker(1).unwrap().corners[0].x - 0.036).abs() < 1e-6);
        assert!((b.marker(5).unwrap().corners[0].y - 0.036).abs() < 1e-6);
        assert_eq!(b.extent_m(), (5.0 * 0.036 - 0.006, 7.0 * 0.036 - 0.006));
    }

    #[test]
    fn charuco_geometry_and_texture() {
        let b = Board::new(&BoardSpec::charuco_5x7()).unwrap();
        assert_eq!(b.markers().len(), 17);
        assert_eq!(b.chessboard_corners().len(), 4 * 6);
        assert!((b.chessboard_corners()[0].x - 0.03).abs() < 1e-6 && (b.chessboard_corners()[0].y - 0.03).abs() < 1e-6);
        let t = b.texture(None).unwrap();
        // Each chess square is black or holds a marker with a white ring around it.
        let black = (0..5 * 7)
            .filter(|k| t.value((k % 5) as f64 * 0.03 + 0.002, (k / 5) as f64 * 0.03 + 0.002) == 0)
            .count();
        assert_eq!(black, 35 - 17);
    }

    #[test]
    fn bad_board_fields_are_named() {
        let mut spec = BoardSpec::default_grid();
        if let BoardSpec::Grid { dictionary, .. } = &mut spec {
            *dictionary = "DICT_9X9".into();
        }
        assert!(Board::new(&spec).unwrap_err().to_string().contains("dictionary"));
        let spec = BoardSpec::Grid {
            dictionary: "DICT_4X4_50".into(),
            markers_x: 8,
            markers_y: 8,
            marker_length_m: 0.02,
            separation_m: 0.005,
            first_id: 0,
            margin_m: 0.0,
        };
        assert!(spec.validate().unwrap_err().to_string().contains("first_id"));
        let even = BoardSpec::Charuco {
            dictionary: "DICT_4X4_50".into(),
            squares_x: 5,
            squares_y: 6,
            square_length_m: 0.03,
            marker_length_m: 0.02,
            margin_m: 0.0,
            allow_even_rows: false,
        };
        assert!(even.validate().unwrap_err().to_string().contains("squares_y"));
    }
}
