//! Forward kinematics, geometric Jacobians and the acceleration bias J̇q̇.
//!
//! Jacobians are 6×N in the base frame with rows (linear; angular) and describe the velocity of
//! a point: Pinocchio's `LOCAL_WORLD_ALIGNED` convention.

use super::chain::JointKind;
use super::multibody::{Data, FrameId, Model};
use super::spatial::{rotate_about_axis, rotate_symmetric, Inertia, Motion, Transform};
use nalgebra::{SMatrix, SVector, Vector3, Vector6};

impl<const N: usize> Model<N> {
    /// Forward kinematics: fills `data.placements` (base-frame pose of every joint frame) and the
    /// joint motion subspaces. O(N), no allocation.
    pub fn forward_kinematics(&self, data: &mut Data<N>, q: &SVector<f64, N>) {
        let mut parent = Transform::identity();
        for i in 0..N {
            let j = &self.joints[i];
            let rot_po = if j.origin_unrotated {
                parent.rot
            } else {
                parent.rot * j.origin.rot
            };
            let trans_o = parent.rot * j.origin.trans + parent.trans;
            let z = rot_po * j.axis;
            let (placement, subspace) = match j.kind {
                JointKind::Revolute => {
                    let (s, c) = q[i].sin_cos();
                    let x = Transform::new(rotate_about_axis(&rot_po, j.axis_kind, &j.axis, s, c), trans_o);
                    (x, Motion::new(z, trans_o.cross(&z)))
                }
                JointKind::Prismatic => (
                    Transform::new(rot_po, trans_o + z * q[i]),
                    Motion::new(Vector3::zeros(), z),
                ),
            };
            data.placements[i] = placement;
            data.subspaces[i] = subspace;
            parent = placement;
        }
    }

    /// Forward kinematics plus the base-frame inertia of every body (used by the dynamics).
    pub(crate) fn kinematics_and_inertias(&self, data: &mut Data<N>, q: &SVector<f64, N>) {
        self.forward_kinematics(data, q);
        for i in 0..N {
            let j = &self.joints[i];
            let x = &data.placements[i];
            let c = x.apply(&j.com);
            let i_c = rotate_symmetric(&x.rot, &j.inertia_com);
            data.inertias[i] = Inertia::from_com(j.mass, &c, &i_c);
        }
    }

    /// Spatial velocity of every body, given a valid forward kinematics.
    pub(crate) fn body_velocities(&self, data: &mut Data<N>, qd: &SVector<f64, N>) {
        let mut v = Motion::ZERO;
        for i in 0..N {
            v = v.add(&data.subspaces[i].scale(qd[i]));
            data.velocities[i] = v;
        }
    }

    /// Base-frame placement of a named frame (after [`Model::forward_kinematics`]).
    pub fn frame_placement(&self, data: &Data<N>, frame: FrameId) -> Transform {
        let f = &self.frames[frame.0];
        match f.body {
            Some(b) => data.placements[b].compose(&f.placement),
            None => f.placement,
        }
    }

    /// Base-frame position of a named frame's origin (shoulder, elbow, wrist, tool tip …).
    pub fn frame_position(&self, data: &Data<N>, frame: FrameId) -> Vector3<f64> {
        self.frame_placement(data, frame).trans
    }

    /// Base-frame placement of the tip frame.
    pub fn tip_placement(&self, data: &Data<N>) -> Transform {
        self.frame_placement(data, self.tip)
    }

    /// Geometric Jacobian (6×N, rows linear then angular, base frame) of the point `point` (base
    /// coordinates) rigidly attached to body `body` (`None`: the base, whose Jacobian is zero).
    pub fn point_jacobian(&self, data: &Data<N>, body: Option<usize>, point: &Vector3<f64>) -> SMatrix<f64, 6, N> {
        let mut jac = SMatrix::<f64, 6, N>::zeros();
        let Some(b) = body else { return jac };
        for k in 0..=b {
            let s = &data.subspaces[k];
            let lin = s.point_velocity(point);
            jac.fixed_view_mut::<3, 1>(0, k).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, k).copy_from(&s.w);
        }
        jac
    }

    /// Position rows (3×N) of [`Model::point_jacobian`].
    pub fn point_position_jacobian(
        &self,
        data: &Data<N>,
        body: Option<usize>,
        point: &Vector3<f64>,
    ) -> SMatrix<f64, 3, N> {
        let mut jac = SMatrix::<f64, 3, N>::zeros();
        let Some(b) = body else { return jac };
        for k in 0..=b {
            jac.fixed_view_mut::<3, 1>(0, k)
                .copy_from(&data.subspaces[k].point_velocity(point));
        }
        jac
    }

    /// Geometric Jacobian of a named frame's origin.
    pub fn frame_jacobian(&self, data: &Data<N>, frame: FrameId) -> SMatrix<f64, 6, N> {
        let p = self.frame_position(data, frame);
        self.point_jacobian(data, self.frames[frame.0].body, &p)
    }

    /// Geometric Jacobian of the tip frame (after [`Model::forward_kinematics`]).
    pub fn tip_jacobian(&self, data: &Data<N>) -> SMatrix<f64, 6, N> {
        self.frame_jacobian(data, self.tip)
    }

    /// Acceleration bias J̇(q, q̇) q̇ of a named frame: its classical linear and angular
    /// acceleration when q̈ = 0 (rows linear then angular, base frame). Runs the kinematics.
    pub fn frame_jdot_qdot(
        &self,
        data: &mut Data<N>,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        frame: FrameId,
    ) -> Vector6<f64> {
        self.forward_kinematics(data, q);
        self.body_velocities(data, qd);
        let p = self.frame_position(data, frame);
        self.point_jdot_qdot(data, qd, self.frames[frame.0].body, &p)
    }

    /// J̇q̇ of a point on a body, given valid kinematics and body velocities.
    pub(crate) fn point_jdot_qdot(
        &self,
        data: &mut Data<N>,
        qd: &SVector<f64, N>,
        body: Option<usize>,
        p: &Vector3<f64>,
    ) -> Vector6<f64> {
        let Some(b) = body else {
            return Vector6::zeros();
        };
        // Spatial acceleration with q̈ = 0 and no gravity: a_i = a_{i-1} + (v_i × S_i) q̇_i.
        let mut a = Motion::ZERO;
        for i in 0..=b {
            a = a.add(&data.velocities[i].cross(&data.subspaces[i]).scale(qd[i]));
            data.accelerations[i] = a;
        }
        let v = &data.velocities[b];
        // Classical acceleration of the body point p: v̇_O + ω̇ × p + ω × v_p.
        let lin = a.v + a.w.cross(p) + v.w.cross(&v.point_velocity(p));
        Vector6::new(lin.x, lin.y, lin.z, a.w.x, a.w.y, a.w.z)
    }
}
