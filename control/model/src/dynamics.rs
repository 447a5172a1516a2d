//! Inverse dynamics (RNEA), the joint-space mass matrix (CRBA), gravity, non-linear effects and
//! forward dynamics with external wrenches, for the equation of motion
//! `M(q) q̈ + C(q, q̇) q̇ + g(q) = τ + Σ Jₖᵀ(q) wₖ`.

use super::error::ModelError;
use super::multibody::{Data, Model};
use super::spatial::{Force, Inertia, Motion};
use nalgebra::{Cholesky, SMatrix, SVector, Vector3};

/// A wrench from the environment acting on a body: force `force` applied at the base-frame
/// point `point` plus a free moment `torque`, both in the base frame (N, Nm).
/// Example: the abdominal wall pushing on the tool shaft where it crosses the wall.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExternalWrench {
    /// Index of the moving joint whose body receives the wrench.
    pub body: usize,
    /// Point of application, base frame (m).
    pub point: Vector3<f64>,
    /// Force applied at `point`, base frame (N).
    pub force: Vector3<f64>,
    /// Free moment added to the moment of `force` about `point`, base frame (Nm).
    pub torque: Vector3<f64>,
}

impl ExternalWrench {
    /// A pure force `force` (N) at the base-frame point `point` (m) on body `body`, no free moment.
    pub fn force_at(body: usize, point: Vector3<f64>, force: Vector3<f64>) -> Self {
        Self {
            body,
            point,
            force,
            torque: Vector3::zeros(),
        }
    }

    fn spatial(&self) -> Force {
        Force::at_point(&self.force, &self.torque, &self.point)
    }
}

/// M(q), C(q, q̇) q̇ and g(q) from one kinematics pass ([`Model::all_terms`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AllTerms<const N: usize> {
    /// Joint-space mass matrix M(q).
    pub mass: SMatrix<f64, N, N>,
    /// Coriolis and centrifugal torques C(q, q̇) q̇.
    pub coriolis: SVector<f64, N>,
    /// Gravity torques g(q).
    pub gravity: SVector<f64, N>,
}

impl<const N: usize> Model<N> {
    /// Recursive Newton–Euler inverse dynamics on a valid kinematics pass (placements,
    /// subspaces, inertias): τ = M q̈ + C q̇ + g − Σ Jᵀw. `with_gravity = false` drops g.
    fn rnea_pass(
        &self,
        data: &mut Data<N>,
        qd: &SVector<f64, N>,
        qdd: Option<&SVector<f64, N>>,
        with_gravity: bool,
        external: &[ExternalWrench],
    ) -> SVector<f64, N> {
        // Gravity enters as a fictitious upward acceleration of the base (Featherstone §5.3).
        let mut a = Motion::new(
            Vector3::zeros(),
            if with_gravity { -self.gravity } else { Vector3::zeros() },
        );
        let mut v = Motion::ZERO;
        for i in 0..N {
            let s = data.subspaces[i];
            let vj = s.scale(qd[i]);
            v = v.add(&vj);
            a = a.add(&v.cross(&vj));
            if let Some(qdd) = qdd {
                a = a.add(&s.scale(qdd[i]));
            }
            data.velocities[i] = v;
            data.accelerations[i] = a;
            let inertia = &data.inertias[i];
            data.forces[i] = inertia.apply(&a).add(&v.cross_force(&inertia.apply(&v)));
        }
        for w in external {
            data.forces[w.body] = data.forces[w.body].sub(&w.spatial());
        }
        let mut tau = SVector::<f64, N>::zeros();
        let mut f = Force::ZERO;
        for i in (0..N).rev() {
            f = f.add(&data.forces[i]);
            tau[i] = data.subspaces[i].dot(&f);
        }
        tau
    }

    /// Inverse dynamics τ = M(q) q̈ + C(q, q̇) q̇ + g(q) (RNEA, O(N)).
    pub fn rnea(
        &self,
        data: &mut Data<N>,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        qdd: &SVector<f64, N>,
    ) -> SVector<f64, N> {
        self.kinematics_and_inertias(data, q);
        self.rnea_pass(data, qd, Some(qdd), true, &[])
    }

    /// Inverse dynamics with external wrenches: τ = M q̈ + C q̇ + g − Σ Jₖᵀ wₖ.
    pub fn rnea_with_wrenches(
        &self,
        data: &mut Data<N>,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        qdd: &SVector<f64, N>,
        external: &[ExternalWrench],
    ) -> SVector<f64, N> {
        self.kinematics_and_inertias(data, q);
        self.rnea_pass(data, qd, Some(qdd), true, external)
    }

    /// Gravity torques g(q) (= RNEA with q̇ = q̈ = 0).
    pub fn gravity_torque(&self, data: &mut Data<N>, q: &SVector<f64, N>) -> SVector<f64, N> {
        self.kinematics_and_inertias(data, q);
        self.gravity_pass(data)
    }

    /// g(q) on a valid kinematics pass.
    fn gravity_pass(&self, data: &Data<N>) -> SVector<f64, N> {
        // Every body has the same spatial acceleration −g, so τ_i = S_i · Σ_{k≥i} I_k (−g).
        let a = Motion::new(Vector3::zeros(), -self.gravity);
        let mut tau = SVector::<f64, N>::zeros();
        let mut f = Force::ZERO;
        for i in (0..N).rev() {
            f = f.add(&data.inertias[i].apply(&a));
            tau[i] = data.subspaces[i].dot(&f);
        }
        tau
    }

    /// Non-linear effects C(q, q̇) q̇ + g(q) (= RNEA with q̈ = 0; Pinocchio's `nonLinearEffects`).
    pub fn nle(&self, data: &mut Data<N>, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SVector<f64, N> {
        self.kinematics_and_inertias(data, q);
        self.rnea_pass(data, qd, None, true, &[])
    }

    /// Coriolis and centrifugal torques C(q, q̇) q̇ (RNEA without gravity and with q̈ = 0).
    pub fn coriolis_torque(&self, data: &mut Data<N>, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SVector<f64, N> {
        self.kinematics_and_inertias(data, q);
        self.rnea_pass(data, qd, None, false, &[])
    }

    /// CRBA on a valid kinematics pass: M_ij = S_iᵀ I^c_j S_j for i ≤ j, with the composite
    /// inertia I^c_j of bodies j..N (a plain sum in base-frame coordinates).
    pub(crate) fn crba_pass(&self, data: &mut Data<N>) -> SMatrix<f64, N, N> {
        let mut m = SMatrix::<f64, N, N>::zeros();
        let mut composite = Inertia::ZERO;
        for j in (0..N).rev() {
            composite = composite.add(&data.inertias[j]);
            data.composite[j] = composite;
            let f = composite.apply(&data.subspaces[j]);
            for i in 0..=j {
                let mij = data.subspaces[i].dot(&f);
                m[(i, j)] = mij;
                m[(j, i)] = mij;
            }
        }
        m
    }

    /// Joint-space mass matrix M(q), full and symmetric (CRBA, O(N²)).
    pub fn crba(&self, data: &mut Data<N>, q: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        self.kinematics_and_inertias(data, q);
        self.crba_pass(data)
    }

    /// Mass matrix and non-linear effects from one kinematics pass.
    pub fn mass_and_nle(
        &self,
        data: &mut Data<N>,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
    ) -> (SMatrix<f64, N, N>, SVector<f64, N>) {
        self.kinematics_and_inertias(data, q);
        let m = self.crba_pass(data);
        let h = self.rnea_pass(data, qd, None, true, &[]);
        (m, h)
    }

    /// Everything a controller needs from one kinematics pass (Pinocchio's `computeAllTerms`):
    /// placements and subspaces in `data` (frame placements and Jacobians can be read after it),
    /// and M(q), C(q, q̇) q̇ and g(q). Each equals what [`Model::crba`],
    /// [`Model::coriolis_torque`] and [`Model::gravity_torque`] return, bit for bit.
    pub fn all_terms(&self, data: &mut Data<N>, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> AllTerms<N> {
        self.kinematics_and_inertias(data, q);
        let mass = self.crba_pass(data);
        let coriolis = self.rnea_pass(data, qd, None, false, &[]);
        let gravity = self.gravity_pass(data);
        AllTerms {
            mass,
            coriolis,
            gravity,
        }
    }

    /// Forward dynamics q̈ = M⁻¹ (τ + Σ Jₖᵀ wₖ − C q̇ − g), by CRBA + RNEA + Cholesky.
    /// Returns `None` if M is not positive definite (an invalid model; the loader prevents it).
    pub fn forward_dynamics(
        &self,
        data: &mut Data<N>,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        tau: &SVector<f64, N>,
        external: &[ExternalWrench],
    ) -> Option<SVector<f64, N>> {
        self.kinematics_and_inertias(data, q);
        let m = self.crba_pass(data);
        let bias = self.rnea_pass(data, qd, None, true, external);
        Cholesky::new(m).map(|c| c.solve(&(tau - bias)))
    }

    /// [`Model::forward_dynamics`] with a typed error.
    pub fn try_forward_dynamics(
        &self,
        data: &mut Data<N>,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        tau: &SVector<f64, N>,
        external: &[ExternalWrench],
    ) -> Result<SVector<f64, N>, ModelError> {
        self.forward_dynamics(data, q, qd, tau, external)
            .ok_or(ModelError::SingularMassMatrix)
    }
}
