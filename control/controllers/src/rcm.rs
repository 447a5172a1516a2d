//! Remote-centre-of-motion geometry: the error d, the wrist target, and the RCM-respecting tool
//! orientation.
//!
//! Notation: tip X (000: r₁), wrist / tool holder r₂ (the flange, joint θₙ₋₁ of 000), trocar P_t
//! (000: r₀), tool axis û = (X − r₂)/‖X − r₂‖ pointing from the holder to the tip.

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

/// RCM error d = ‖(P_t − X) × û‖: the distance of the trocar from the tool-shaft line
/// (000 eq. 25, 001 eq. 26).
#[inline]
pub fn rcm_error(trocar: &Vector3<f64>, tip: &Vector3<f64>, holder: &Vector3<f64>) -> f64 {
    rcm_error_along(trocar, tip, &tool_axis(tip, holder))
}

/// RCM error for a known unit shaft direction `axis` through the tip.
#[inline]
pub fn rcm_error_along(trocar: &Vector3<f64>, tip: &Vector3<f64>, axis: &Vector3<f64>) -> f64 {
    (trocar - tip).cross(axis).norm()
}

/// Unit tool axis from the holder (wrist/flange) to the tip.
#[inline]
pub fn tool_axis(tip: &Vector3<f64>, holder: &Vector3<f64>) -> Vector3<f64> {
    (tip - holder).normalize()
}

/// Wrist target (000 eq. 24): the point on the line from the desired tip through the trocar, at
/// the current tip–holder distance beyond the tip, r₂d = r₁d + (r₀ − r₁d)/‖r₀ − r₁d‖ · ‖r₂ − r₁‖.
/// Placing the holder there makes the shaft pass through the trocar.
#[inline]
pub fn wrist_target(
    tip_des: &Vector3<f64>,
    trocar: &Vector3<f64>,
    tip: &Vector3<f64>,
    holder: &Vector3<f64>,
) -> Vector3<f64> {
    tip_des + (trocar - tip_des).normalize() * (holder - tip).norm()
}

/// Wrist error of the RCM null-space task (001 eq. 16): e_N1 = N₁ − N₁d. 001 writes
/// e_N1 = (P_t − X) × û / λ, a vector perpendicular to the needed correction; the consistent
/// form with the same magnitude d/λ is the trocar's offset from the shaft, reversed (the holder
/// moves away from the side the trocar lies on to swing the shaft onto it):
/// e_N1 = −(I − ûûᵀ)(P_t − X)/λ, with λ ∈ (0, 1] the tip-to-trocar over tip-to-holder ratio.
#[inline]
pub fn wrist_error_lambda(
    trocar: &Vector3<f64>,
    tip: &Vector3<f64>,
    holder: &Vector3<f64>,
    lambda: f64,
) -> Vector3<f64> {
    let u = tool_axis(tip, holder);
    let offset = trocar - tip;
    -(offset - u * u.dot(&offset)) / lambda
}

/// Desired tool orientation that keeps the shaft through the trocar (002 eq. 3): rotate the
/// actual orientation `r` by the smallest rotation that takes the actual axis û (the tool z axis,
/// holder→tip) onto û_d = (X_d − P_t)/‖X_d − P_t‖ (from the trocar toward the desired tip).
///
/// 002 writes the axis as û_d × û (which rotates û_d onto û, the wrong way) and prints Γ with a
/// sign slip in one entry; Rodrigues' formula with u_r = û × û_d / ‖û × û_d‖ is the consistent
/// version. Returns `r` unchanged when the axes already agree.
pub fn rcm_orientation(
    r: &Matrix3<f64>,
    tool_axis_actual: &Vector3<f64>,
    tip_des: &Vector3<f64>,
    trocar: &Vector3<f64>,
) -> Matrix3<f64> {
    let u = tool_axis_actual.normalize();
    let u_des = (tip_des - trocar).normalize();
    let axis = u.cross(&u_des);
    let s = axis.norm();
    let c = u.dot(&u_des);
    if s < 1e-12 {
        return *r;
    }
    let rotation = Rotation3::from_axis_angle(&Unit::new_unchecked(axis / s), s.atan2(c));
    rotation.into_inner() * r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rcm_error_is_the_trocar_distance_from_the_shaft_line() {
        let holder = Vector3::new(0.0, 0.0, 0.3);
        let tip = Vector3::new(0.0, 0.0, 0.0);
        assert!((rcm_error(&Vector3::new(0.004, 0.003, 0.1), &tip, &holder) - 0.005).abs() < 1e-12);
        assert!(rcm_error(&Vector3::new(0.0, 0.0, 0.2), &tip, &holder) < 1e-15);
    }

    #[test]
    fn wrist_target_lies_on_the_tip_trocar_line_at_shaft_length() {
        let tip = Vector3::new(0.1, -0.05, 0.2);
        let holder = Vector3::new(0.15, 0.0, 0.5);
        let tip_des = Vector3::new(0.12, -0.04, 0.21);
        let trocar = Vector3::new(0.13, 0.0, 0.32);
        let w = wrist_target(&tip_des, &trocar, &tip, &holder);
        assert!(
            ((w - tip_des).norm() - (holder - tip).norm()).abs() < 1e-12,
            "at shaft length"
        );
        assert!((w - tip_des).cross(&(trocar - tip_des)).norm() < 1e-12, "on the line");
        assert!((w - tip_des).dot(&(trocar - tip_des)) > 0.0, "beyond the trocar side");
        assert!(
            rcm_error(&trocar, &tip_des, &w) < 1e-12,
            "the shaft then passes through the trocar"
        );
    }

    #[test]
    fn wrist_error_moves_the_holder_to_swing_the_shaft_onto_the_trocar() {
        let tip = Vector3::zeros();
        let holder = Vector3::new(0.0, 0.0, 0.3);
        let trocar = Vector3::new(0.01, 0.0, 0.15);
        let e = wrist_error_lambda(&trocar, &tip, &holder, 0.5);
        // Magnitude d/λ, pointing away from the trocar side: moving the holder by −e fixes it.
        assert!((e.norm() - 0.02).abs() < 1e-12);
        let corrected = holder - e;
        assert!(rcm_error(&trocar, &tip, &corrected) < 1e-12);
    }

    #[test]
    fn rcm_orientation_points_the_tool_from_the_trocar_to_the_desired_tip() {
        let r = Rotation3::from_euler_angles(0.3, 0.2, -0.1).into_inner();
        let axis = r.column(2).into_owned();
        let trocar = Vector3::new(0.0, 0.0, 0.0);
        let tip_des = Vector3::new(0.02, -0.01, -0.09);
        let r_des = rcm_orientation(&r, &axis, &tip_des, &trocar);
        let z_des = r_des.column(2).into_owned();
        assert!((z_des - (tip_des - trocar).normalize()).norm() < 1e-12);
        assert!((r_des.transpose() * r_des - Matrix3::identity()).norm() < 1e-12);
    }
}
