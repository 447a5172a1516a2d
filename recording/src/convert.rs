//! nalgebra values as Foxglove messages: what the daemon's scene and vision's recording both
//! build their poses, points and colours with.

use foxglove::messages::{Color, Point3, Pose, Quaternion, Vector3 as FxVector3};
use nalgebra::{UnitQuaternion, Vector3};

/// A vector (m, or any unit the field wants).
pub fn vector(v: &Vector3<f64>) -> FxVector3 {
    FxVector3 { x: v.x, y: v.y, z: v.z }
}

/// A point of a line or a triangle list.
pub fn point(v: &Vector3<f64>) -> Point3 {
    Point3 { x: v.x, y: v.y, z: v.z }
}

/// A rotation.
pub fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

/// No rotation.
pub fn identity() -> Quaternion {
    quaternion(&UnitQuaternion::identity())
}

/// A position and an orientation.
pub fn pose(p: &Vector3<f64>, q: &UnitQuaternion<f64>) -> Pose {
    Pose {
        position: Some(vector(p)),
        orientation: Some(quaternion(q)),
    }
}

/// A colour, components in [0, 1].
pub fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}
