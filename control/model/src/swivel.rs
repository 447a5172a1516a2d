//! Swivel angle ψ of a 7-DoF S-R-S arm (002 Fig. 2) and its gradient ∂ψ/∂q.
//!
//! ψ is the rotation about the shoulder→wrist axis SW that takes the reference plane B-S-W to
//! the arm plane S-E-W. With n_ref = BS × SW, n_arm = SE × EW (both ⟂ SW) and û = SW/|SW|:
//!   ψ = atan2((n_ref × n_arm)·û, n_ref·n_arm) ∈ (−π, π].
//! 002 writes the first normal as BS × SE, which is the normal of plane B-S-E, not of the
//! reference plane B-S-W, and takes the sign from (BS × SE)·SW; the atan2 form above is the
//! consistent version (docs/controllers.md). ψ is undefined when the arm is stretched (S, E, W
//! collinear) or SW is parallel to BS: `conditioning` then goes to 0.

use super::multibody::{Data, FrameId, Model};
use nalgebra::{SVector, Vector3};

/// The frames that define the arm plane: shoulder, elbow and wrist centre (origins of URDF
/// links, e.g. `lwr_link_2`, `lwr_link_4`, `lwr_link_6` for the LWR4+). B is the base origin.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SwivelFrames {
    /// Frame whose origin is the shoulder S.
    pub shoulder: FrameId,
    /// Frame whose origin is the elbow E.
    pub elbow: FrameId,
    /// Frame whose origin is the wrist centre W.
    pub wrist: FrameId,
}

/// ψ, ∂ψ/∂q and how well ψ is defined (|n̂_ref| · |n̂_arm| with normals scaled by the segment
/// lengths: 1 for perpendicular segments, 0 when degenerate).
#[derive(Clone, Copy, Debug)]
pub struct Swivel<const N: usize> {
    /// Swivel angle ψ = atan2((n_ref × n_arm)·û, n_ref·n_arm) ∈ (−π, π] (rad).
    pub angle: f64,
    /// ∂ψ/∂q (rad per rad or m), so ψ̇ = gradientᵀ q̇; set to 0 when both atan2 arguments vanish.
    pub gradient: SVector<f64, N>,
    /// sin∠(BS, SW) · sin∠(SE, EW) ∈ [0, 1]: 1 for perpendicular segments, 0 when ψ is undefined.
    pub conditioning: f64,
}

impl<const N: usize> Model<N> {
    /// Look up the shoulder, elbow and wrist frames by URDF link name (e.g.
    /// [`LWR4PLUS_SHOULDER`](crate::LWR4PLUS_SHOULDER), [`LWR4PLUS_ELBOW`](crate::LWR4PLUS_ELBOW),
    /// [`LWR4PLUS_WRIST`](crate::LWR4PLUS_WRIST)); fails with `UnknownFrame` for a name not in the chain.
    pub fn swivel_frames(&self, shoulder: &str, elbow: &str, wrist: &str) -> Result<SwivelFrames, super::ModelError> {
        Ok(SwivelFrames {
            shoulder: self.frame_id(shoulder)?,
            elbow: self.frame_id(elbow)?,
            wrist: self.frame_id(wrist)?,
        })
    }

    /// Swivel angle and its gradient (after [`Model::forward_kinematics`]).
    pub fn swivel(&self, data: &Data<N>, frames: &SwivelFrames) -> Swivel<N> {
        let s = self.frame_position(data, frames.shoulder);
        let e = self.frame_position(data, frames.elbow);
        let w = self.frame_position(data, frames.wrist);
        let js = self.point_position_jacobian(data, self.frame_body(frames.shoulder), &s);
        let je = self.point_position_jacobian(data, self.frame_body(frames.elbow), &e);
        let jw = self.point_position_jacobian(data, self.frame_body(frames.wrist), &w);
        let (bs, se, sw) = (s, e - s, w - s);
        let ew = w - e;
        let sw_norm = sw.norm();
        let u = sw / sw_norm;
        let n_ref = bs.cross(&sw);
        let n_arm = se.cross(&ew);
        let x = n_ref.dot(&n_arm);
        let y = n_ref.cross(&n_arm).dot(&u);
        let angle = y.atan2(x);
        let conditioning = (n_ref.norm() / (bs.norm() * sw_norm)) * (n_arm.norm() / (se.norm() * ew.norm()));
        // Differentiate along each joint's column of the point Jacobians.
        let denom = x * x + y * y;
        let mut gradient = SVector::<f64, N>::zeros();
        for k in 0..N {
            let ds: Vector3<f64> = js.column(k).into();
            let de: Vector3<f64> = je.column(k).into();
            let dw: Vector3<f64> = jw.column(k).into();
            let (dbs, dse, dsw, dew) = (ds, de - ds, dw - ds, dw - de);
            let du = (dsw - u * u.dot(&dsw)) / sw_norm;
            let dn_ref = dbs.cross(&sw) + bs.cross(&dsw);
            let dn_arm = dse.cross(&ew) + se.cross(&dew);
            let dx = dn_ref.dot(&n_arm) + n_ref.dot(&dn_arm);
            let dy = (dn_ref.cross(&n_arm) + n_ref.cross(&dn_arm)).dot(&u) + n_ref.cross(&n_arm).dot(&du);
            gradient[k] = if denom > 0.0 { (x * dy - y * dx) / denom } else { 0.0 };
        }
        Swivel {
            angle,
            gradient,
            conditioning,
        }
    }
}
