//! `TaskPath`: an AR task path (the papers' line / sine / helix / half-ellipse / triangle).

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

use super::check;
use super::{Header, PathKind, ValidationError, WORKSPACE_LIMIT_M};

/// Points a path can carry. 48 × 24 B keeps the whole frame (header + payload + tag) inside
/// one 1500-byte Ethernet MTU, so a path never travels as IP fragments.
pub const MAX_PATH_POINTS: usize = 48;

/// A task path in the robot base frame, defined by vision on the board (so it moves with the
/// patient) and re-published whenever the board moves.
///
/// Only the first `point_count` entries of `points_m` are part of the path; the rest must be
/// zero so that every path has exactly one encoding.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("trocar.TaskPath.v1")]
pub struct TaskPath {
    /// Sequence number and publish time.
    pub header: Header,
    /// `CLOCK_MONOTONIC` ns (of the vision machine) of the camera frame the path was placed from.
    pub capture_ns: u64,
    /// Identifies the path; the same id with new points is the same task moved.
    pub path_id: u32,
    /// [`PathKind`] code.
    pub kind: u32,
    /// Number of valid entries in `points_m`, `1..=MAX_PATH_POINTS`.
    pub point_count: u32,
    /// Explicit padding, must be 0.
    pub reserved: u32,
    /// Way points, m, robot base frame.
    #[serde(with = "super::big_array")]
    pub points_m: [[f64; 3]; MAX_PATH_POINTS],
}

impl Default for TaskPath {
    fn default() -> Self {
        TaskPath {
            header: Header::default(),
            capture_ns: 0,
            path_id: 0,
            kind: 0,
            point_count: 0,
            reserved: 0,
            points_m: [[0.0; 3]; MAX_PATH_POINTS],
        }
    }
}

impl TaskPath {
    /// A path from `points` (at most [`MAX_PATH_POINTS`]; extra points are cut off). The
    /// header is left for the publisher to stamp.
    pub fn new(path_id: u32, kind: PathKind, capture_ns: u64, points: &[[f64; 3]]) -> Self {
        let n = points.len().min(MAX_PATH_POINTS);
        let mut path = TaskPath {
            capture_ns,
            path_id,
            kind: kind.code(),
            point_count: n as u32,
            ..TaskPath::default()
        };
        path.points_m[..n].copy_from_slice(&points[..n]);
        path
    }

    /// The valid way points.
    pub fn points(&self) -> &[[f64; 3]] {
        &self.points_m[..(self.point_count as usize).min(MAX_PATH_POINTS)]
    }

    /// The decoded kind (`None` only for an unvalidated message with a bad code).
    pub fn kind(&self) -> Option<PathKind> {
        PathKind::from_code(self.kind)
    }
}

super::impl_message!(TaskPath);

impl TaskPath {
    /// The type's own rules; `validate()` checks the header first, then these.
    fn validate_body(&self) -> Result<(), ValidationError> {
        check::require(self.capture_ns > 0, "capture_ns", "must be > 0")?;
        check::code(self.kind, PathKind::from_code, "kind")?;
        check::require(
            (1..=MAX_PATH_POINTS as u32).contains(&self.point_count),
            "point_count",
            "must be in 1..=48",
        )?;
        check::reserved(self.reserved, "reserved")?;
        let (used, unused) = self.points_m.split_at(self.point_count as usize);
        for p in used {
            check::vec3(
                p,
                WORKSPACE_LIMIT_M,
                ["points_m[i][0]", "points_m[i][1]", "points_m[i][2]"],
                "must be within ±3 m of the robot base",
            )?;
        }
        check::require(
            unused.iter().all(|p| *p == [0.0; 3]),
            "points_m[point_count..]",
            "unused points must be 0",
        )
    }
}
