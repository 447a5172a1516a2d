//! Spatial algebra in the base ("world") frame, in the style of Featherstone's
//! *Rigid Body Dynamics Algorithms*, ch. 2, but with 3-vectors instead of 6×6 matrices.
//!
//! Every quantity here is expressed in the robot base frame and taken about the base origin O:
//! - [`Motion`] `(w, v)`: angular velocity `w` and the linear velocity `v` of the body-fixed point
//!   that currently coincides with O (so the velocity of a point p is `v + w × p`).
//! - [`Force`] `(n, f)`: moment `n` about O and force `f`.
//! - [`Inertia`] `(m, h = m·c, I_O)`: mass, first moment and rotational inertia about O.
//!
//! Working about a fixed origin makes the chain's composite inertias a plain sum and the
//! Jacobian columns the motion subspaces themselves, which keeps the algorithms short.

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

/// A rigid transform: rotation `rot` then translation `trans` (`x_parent = rot · x_child + trans`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    /// Rotation: the child frame's axes as columns in parent coordinates.
    pub rot: Matrix3<f64>,
    /// Position of the child frame's origin in the parent frame (m).
    pub trans: Vector3<f64>,
}

impl Default for Transform {
    fn default() -> Self {
        Self::identity()
    }
}

impl Transform {
    /// The identity: child and parent frames coincide.
    pub fn identity() -> Self {
        Self {
            rot: Matrix3::identity(),
            trans: Vector3::zeros(),
        }
    }

    /// From a rotation and a translation (m); `rot` is taken as given (not re-orthonormalised).
    pub fn new(rot: Matrix3<f64>, trans: Vector3<f64>) -> Self {
        Self { rot, trans }
    }

    /// URDF `<origin xyz rpy>`: R = Rz(yaw) · Ry(pitch) · Rx(roll) (fixed-axis roll, pitch, yaw).
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        Self {
            rot: rotation_from_rpy(rpy),
            trans: Vector3::from(xyz),
        }
    }

    /// `self ∘ other`: first `other`, then `self`.
    #[inline(always)]
    pub fn compose(&self, other: &Transform) -> Transform {
        Transform {
            rot: self.rot * other.rot,
            trans: self.rot * other.trans + self.trans,
        }
    }

    /// Map a point from child to parent coordinates: `rot · p + trans`.
    #[inline(always)]
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot * p + self.trans
    }

    /// The parent-in-child transform: `(rotᵀ, −rotᵀ · trans)`.
    pub fn inverse(&self) -> Transform {
        let rt = self.rot.transpose();
        Transform {
            rot: rt,
            trans: -(rt * self.trans),
        }
    }

    /// The homogeneous 4×4 matrix, row-major nested arrays (for JSON output).
    pub fn to_rows(&self) -> [[f64; 4]; 4] {
        let mut out = [[0.0; 4]; 4];
        for (r, row) in out.iter_mut().enumerate().take(3) {
            for (c, cell) in row.iter_mut().enumerate().take(3) {
                *cell = self.rot[(r, c)];
            }
            row[3] = self.trans[r];
        }
        out[3][3] = 1.0;
        out
    }
}

/// URDF rpy convention: R = Rz(y) Ry(p) Rx(r).
pub fn rotation_from_rpy(rpy: [f64; 3]) -> Matrix3<f64> {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let (sy, cy) = rpy[2].sin_cos();
    Matrix3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

/// Rotation by angle `q` about the unit `axis` (Rodrigues), given `(sin q, cos q)`.
#[inline(always)]
pub fn axis_rotation(axis: &Vector3<f64>, sin_q: f64, cos_q: f64) -> Matrix3<f64> {
    let (x, y, z) = (axis.x, axis.y, axis.z);
    let c1 = 1.0 - cos_q;
    let (xs, ys, zs) = (x * sin_q, y * sin_q, z * sin_q);
    let (xyc, xzc, yzc) = (x * y * c1, x * z * c1, y * z * c1);
    Matrix3::new(
        cos_q + x * x * c1,
        xyc - zs,
        xzc + ys,
        xyc + zs,
        cos_q + y * y * c1,
        yzc - xs,
        xzc - ys,
        yzc + xs,
        cos_q + z * z * c1,
    )
}

/// `r · s · rᵀ` for a symmetric `s`, computing only the upper triangle.
#[inline(always)]
pub fn rotate_symmetric(r: &Matrix3<f64>, s: &Matrix3<f64>) -> Matrix3<f64> {
    let a = r * s;
    let e = |i: usize, j: usize| a[(i, 0)] * r[(j, 0)] + a[(i, 1)] * r[(j, 1)] + a[(i, 2)] * r[(j, 2)];
    let (m00, m01, m02, m11, m12, m22) = (e(0, 0), e(0, 1), e(0, 2), e(1, 1), e(1, 2), e(2, 2));
    Matrix3::new(m00, m01, m02, m01, m11, m12, m02, m12, m22)
}

/// How a joint axis is aligned, so the rotation `R · Rot(axis, q)` can skip the zeros.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AxisKind {
    /// ±x, ±y, ±z: index and sign.
    Aligned(usize, bool),
    /// Any other unit axis: the full Rodrigues rotation.
    General,
}

impl AxisKind {
    /// Classify a unit axis; only exact ±eₖ (other components exactly 0) count as aligned.
    pub fn of(axis: &Vector3<f64>) -> AxisKind {
        for k in 0..3 {
            let others_zero = (0..3).filter(|&j| j != k).all(|j| axis[j] == 0.0);
            if others_zero && axis[k].abs() == 1.0 {
                return AxisKind::Aligned(k, axis[k] > 0.0);
            }
        }
        AxisKind::General
    }
}

/// `rot · Rot(axis, q)` given `(sin q, cos q)`; for an aligned axis only two columns change.
#[inline(always)]
pub fn rotate_about_axis(
    rot: &Matrix3<f64>,
    kind: AxisKind,
    axis: &Vector3<f64>,
    sin_q: f64,
    cos_q: f64,
) -> Matrix3<f64> {
    match kind {
        AxisKind::Aligned(k, positive) => {
            // Rot about +e_k maps e_a → c e_a + s e_b and e_b → −s e_a + c e_b, (k, a, b) cyclic.
            let (a, b) = ((k + 1) % 3, (k + 2) % 3);
            let s = if positive { sin_q } else { -sin_q };
            let ca = rot.column(a).into_owned();
            let cb = rot.column(b).into_owned();
            let mut out = *rot;
            out.set_column(a, &(ca * cos_q + cb * s));
            out.set_column(b, &(cb * cos_q - ca * s));
            out
        }
        AxisKind::General => rot * axis_rotation(axis, sin_q, cos_q),
    }
}

/// Skew-symmetric matrix `[a]×` with `[a]× b = a × b`.
#[inline(always)]
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Spatial motion vector (see module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    /// Angular velocity (rad/s), base frame.
    pub w: Vector3<f64>,
    /// Linear velocity of the body-fixed point at the base origin O (m/s), base frame.
    pub v: Vector3<f64>,
}

impl Motion {
    /// No motion.
    pub const ZERO: Motion = Motion {
        w: Vector3::new(0.0, 0.0, 0.0),
        v: Vector3::new(0.0, 0.0, 0.0),
    };

    /// From angular velocity `w` and the linear velocity `v` at the base origin.
    #[inline(always)]
    pub fn new(w: Vector3<f64>, v: Vector3<f64>) -> Self {
        Self { w, v }
    }

    /// Motion cross product `self ×ₘ m` (Featherstone eq. 2.31).
    #[inline(always)]
    pub fn cross(&self, m: &Motion) -> Motion {
        Motion {
            w: self.w.cross(&m.w),
            v: self.w.cross(&m.v) + self.v.cross(&m.w),
        }
    }

    /// Force cross product `self ×* f` (Featherstone eq. 2.32).
    #[inline(always)]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force {
            n: self.w.cross(&f.n) + self.v.cross(&f.f),
            f: self.w.cross(&f.f),
        }
    }

    /// `s · self` (e.g. a joint's motion subspace times q̇ᵢ).
    #[inline(always)]
    pub fn scale(&self, s: f64) -> Motion {
        Motion {
            w: self.w * s,
            v: self.v * s,
        }
    }

    /// `self + o` (velocities add along the chain: vᵢ = vᵢ₋₁ + Sᵢ q̇ᵢ).
    #[inline(always)]
    pub fn add(&self, o: &Motion) -> Motion {
        Motion {
            w: self.w + o.w,
            v: self.v + o.v,
        }
    }

    /// Power pairing `f · m`.
    #[inline(always)]
    pub fn dot(&self, f: &Force) -> f64 {
        self.w.dot(&f.n) + self.v.dot(&f.f)
    }

    /// Linear velocity of the body-fixed point at `p`.
    #[inline(always)]
    pub fn point_velocity(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.v + self.w.cross(p)
    }

    /// As a 6-vector, linear part first (the row order of our Jacobians).
    pub fn to_linear_angular(&self, p: &Vector3<f64>) -> Vector6<f64> {
        let lin = self.point_velocity(p);
        Vector6::new(lin.x, lin.y, lin.z, self.w.x, self.w.y, self.w.z)
    }

    /// 6-vector `(w, v)` for the 6×6 operators.
    #[inline(always)]
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(self.w.x, self.w.y, self.w.z, self.v.x, self.v.y, self.v.z)
    }
}

/// Spatial force vector (see module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Force {
    /// Moment about the base origin O (Nm), base frame.
    pub n: Vector3<f64>,
    /// Force (N), base frame.
    pub f: Vector3<f64>,
}

impl Force {
    /// No force.
    pub const ZERO: Force = Force {
        n: Vector3::new(0.0, 0.0, 0.0),
        f: Vector3::new(0.0, 0.0, 0.0),
    };

    /// A pure force `f` acting at point `p` (and a free moment `torque`).
    #[inline(always)]
    pub fn at_point(f: &Vector3<f64>, torque: &Vector3<f64>, p: &Vector3<f64>) -> Force {
        Force {
            n: p.cross(f) + torque,
            f: *f,
        }
    }

    /// `self + o` (wrenches on one body add).
    #[inline(always)]
    pub fn add(&self, o: &Force) -> Force {
        Force {
            n: self.n + o.n,
            f: self.f + o.f,
        }
    }

    /// `self − o`.
    #[inline(always)]
    pub fn sub(&self, o: &Force) -> Force {
        Force {
            n: self.n - o.n,
            f: self.f - o.f,
        }
    }

    /// From the 6-vector `(n, f)`, moment first (the output order of the 6×6 operators).
    #[inline(always)]
    pub fn from_vector(x: &Vector6<f64>) -> Force {
        Force {
            n: Vector3::new(x[0], x[1], x[2]),
            f: Vector3::new(x[3], x[4], x[5]),
        }
    }
}

/// Spatial inertia about the base origin: mass `m`, first moment `h = m c`, rotational inertia
/// `i_o` about O. Sums of [`Inertia`] are the inertia of the rigidly joined bodies.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Inertia {
    /// Mass (kg).
    pub m: f64,
    /// First moment of mass `h = m · c` about O (kg·m), with `c` the centre of mass.
    pub h: Vector3<f64>,
    /// Rotational inertia about O (kg·m²): `I_O = I_c − m [c]×²`.
    pub i_o: Matrix3<f64>,
}

impl Inertia {
    /// No mass: the neutral element of [`Inertia::add`].
    pub const ZERO: Inertia = Inertia {
        m: 0.0,
        h: Vector3::new(0.0, 0.0, 0.0),
        i_o: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// From mass, centre of mass `c` and rotational inertia about the centre of mass `i_c`,
    /// all in the frame the result is expressed in (parallel-axis theorem: `I_O = I_c − m [c]×²`).
    #[inline(always)]
    pub fn from_com(m: f64, c: &Vector3<f64>, i_c: &Matrix3<f64>) -> Inertia {
        let s = skew(c);
        Inertia {
            m,
            h: c * m,
            i_o: i_c - s * s * m,
        }
    }

    /// Inertia of the two bodies rigidly joined: a plain sum, both being about the same origin.
    #[inline(always)]
    pub fn add(&self, o: &Inertia) -> Inertia {
        Inertia {
            m: self.m + o.m,
            h: self.h + o.h,
            i_o: self.i_o + o.i_o,
        }
    }

    /// Momentum `I · v`.
    #[inline(always)]
    pub fn apply(&self, v: &Motion) -> Force {
        Force {
            n: self.i_o * v.w + self.h.cross(&v.v),
            f: v.v * self.m - self.h.cross(&v.w),
        }
    }

    /// Centre of mass (undefined for a massless body).
    pub fn com(&self) -> Vector3<f64> {
        self.h / self.m
    }

    /// Rotational inertia about the centre of mass.
    pub fn inertia_about_com(&self) -> Matrix3<f64> {
        let c = self.com();
        let s = skew(&c);
        self.i_o + s * s * self.m
    }

    /// Re-express an inertia given in a frame `x` into the parent frame of `x`.
    pub fn transformed(&self, x: &Transform) -> Inertia {
        if self.m == 0.0 {
            // Pure rotational inertia (no mass): no parallel-axis term.
            return Inertia {
                m: 0.0,
                h: Vector3::zeros(),
                i_o: x.rot * self.i_o * x.rot.transpose(),
            };
        }
        let c = x.apply(&self.com());
        let i_c = x.rot * self.inertia_about_com() * x.rot.transpose();
        Inertia::from_com(self.m, &c, &i_c)
    }

    /// The 6×6 matrix acting on `(w, v)` and giving `(n, f)`.
    pub fn to_matrix(&self) -> Matrix6<f64> {
        let mut out = Matrix6::zeros();
        let hx = skew(&self.h);
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.i_o);
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&hx);
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-hx));
        out.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * self.m));
        out
    }
}

/// 6×6 matrix of `x ↦ v ×* x` on force vectors (for the Coriolis matrix).
pub fn motion_cross_force_matrix(v: &Motion) -> Matrix6<f64> {
    let wx = skew(&v.w);
    let vx = skew(&v.v);
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&wx);
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&vx);
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&wx);
    out
}

/// 6×6 matrix of `x ↦ x ×* f` on motion vectors (Echeandia & Wensing's `f ×̄*`).
pub fn force_bar_cross_matrix(f: &Force) -> Matrix6<f64> {
    // x ×* f = (xw × n + xv × f, xw × f) = (−[n]× xw − [f]× xv, −[f]× xw)
    let nx = skew(&f.n);
    let fx = skew(&f.f);
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-nx));
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-fx));
    out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-fx));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v3(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    #[test]
    fn rpy_matches_composition_of_elementary_rotations() {
        let rpy: [f64; 3] = [0.3, -0.7, 1.1];
        let rx = axis_rotation(&Vector3::x(), rpy[0].sin(), rpy[0].cos());
        let ry = axis_rotation(&Vector3::y(), rpy[1].sin(), rpy[1].cos());
        let rz = axis_rotation(&Vector3::z(), rpy[2].sin(), rpy[2].cos());
        assert!((rotation_from_rpy(rpy) - rz * ry * rx).norm() < 1e-14);
    }

    #[test]
    fn fast_paths_match_the_general_formulas() {
        let r = rotation_from_rpy([0.3, -0.7, 1.1]);
        let s = Matrix3::new(0.1, 0.01, 0.02, 0.01, 0.2, 0.03, 0.02, 0.03, 0.15);
        assert!((rotate_symmetric(&r, &s) - r * s * r.transpose()).norm() < 1e-15);
        for axis in [
            Vector3::x(),
            -Vector3::y(),
            Vector3::z(),
            -Vector3::x(),
            Vector3::new(0.6, 0.0, 0.8),
        ] {
            let kind = AxisKind::of(&axis);
            let (sq, cq) = 0.77f64.sin_cos();
            assert!(
                (rotate_about_axis(&r, kind, &axis, sq, cq) - r * axis_rotation(&axis, sq, cq)).norm() < 1e-15,
                "{axis:?}"
            );
        }
        let c = Vector3::new(0.1, -0.2, 0.3);
        let k = skew(&c);
        assert!((Inertia::from_com(2.0, &c, &s).i_o - (s - k * k * 2.0)).norm() < 1e-15);
    }

    #[test]
    fn inertia_apply_matches_six_by_six_matrix() {
        let i = Inertia::from_com(
            2.5,
            &v3(0.1, -0.2, 0.3),
            &Matrix3::new(0.1, 0.01, 0.0, 0.01, 0.2, 0.02, 0.0, 0.02, 0.15),
        );
        let m = Motion::new(v3(0.4, -1.0, 2.0), v3(-0.3, 0.5, 0.9));
        let direct = i.apply(&m);
        let via = i.to_matrix() * m.to_vector();
        assert!((Force::from_vector(&via).n - direct.n).norm() < 1e-14);
        assert!((Force::from_vector(&via).f - direct.f).norm() < 1e-14);
    }

    #[test]
    fn cross_matrices_match_cross_products() {
        let m = Motion::new(v3(0.4, -1.0, 2.0), v3(-0.3, 0.5, 0.9));
        let x = Motion::new(v3(1.0, 2.0, -0.5), v3(0.2, -0.1, 0.3));
        let f = Force {
            n: v3(0.7, 0.1, -0.4),
            f: v3(-2.0, 1.0, 0.5),
        };
        let a = m.cross_force(&f);
        let b = Force::from_vector(
            &(motion_cross_force_matrix(&m) * Vector6::new(f.n.x, f.n.y, f.n.z, f.f.x, f.f.y, f.f.z)),
        );
        assert!((a.n - b.n).norm() < 1e-14 && (a.f - b.f).norm() < 1e-14);
        let c = x.cross_force(&f);
        let d = Force::from_vector(&(force_bar_cross_matrix(&f) * x.to_vector()));
        assert!((c.n - d.n).norm() < 1e-14 && (c.f - d.f).norm() < 1e-14);
    }

    #[test]
    fn transformed_inertia_keeps_mass_and_moves_com() {
        let i = Inertia::from_com(1.5, &v3(0.0, 0.1, 0.0), &Matrix3::from_diagonal(&v3(0.01, 0.02, 0.03)));
        let x = Transform::from_xyz_rpy([0.5, 0.0, 0.2], [0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        let t = i.transformed(&x);
        assert!((t.m - 1.5).abs() < 1e-15);
        assert!((t.com() - v3(0.4, 0.0, 0.2)).norm() < 1e-14);
        // Rotating 90° about z swaps the x and y principal moments.
        let ic = t.inertia_about_com();
        assert!((ic[(0, 0)] - 0.02).abs() < 1e-14 && (ic[(1, 1)] - 0.01).abs() < 1e-14);
    }
}
