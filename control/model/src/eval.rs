//! Every model quantity at one (q, q̇) as plain numbers: what `trocar-control model eval --json`
//! prints and what the Pinocchio oracle tests compare. Run-time sized, so it dispatches to the
//! fixed-size [`Model<N>`] for N = 1..=12.

use super::chain::Chain;
use super::error::ModelError;
use super::multibody::{Data, Model};
use nalgebra::{SMatrix, SVector};
use serde::Serialize;

/// Largest number of moving joints the run-time dispatch supports.
pub const MAX_DOF: usize = 12;

/// All quantities at one state; matrices are row-major nested arrays, joints base → tip.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct EvalReport {
    /// URDF names of the moving joints, base to tip.
    pub joint_names: Vec<String>,
    /// Joint positions evaluated at (rad or m).
    pub q: Vec<f64>,
    /// Joint velocities q̇ evaluated at (rad/s or m/s).
    pub qd: Vec<f64>,
    /// Tip frame pose in the base frame (4×4 homogeneous).
    pub fk_tip: Vec<Vec<f64>>,
    /// Base-frame pose of every moving joint's frame.
    pub joint_frames: Vec<Vec<Vec<f64>>>,
    /// Tip Jacobian (6×n, rows linear then angular, base frame).
    pub jacobian_tip: Vec<Vec<f64>>,
    /// J̇q̇ of the tip (6, linear then angular).
    pub jdot_qdot_tip: Vec<f64>,
    /// Joint-space mass matrix M(q) (n×n, CRBA).
    pub mass: Vec<Vec<f64>>,
    /// Gravity torques g(q) (Nm or N).
    pub gravity: Vec<f64>,
    /// C(q, q̇) q̇ + g(q).
    pub nle: Vec<f64>,
    /// Coriolis matrix C(q, q̇) (n×n), with C q̇ the Coriolis/centrifugal torques and Ṁ − 2C skew.
    pub coriolis: Vec<Vec<f64>>,
    /// Forward dynamics with τ = 0 and no external wrench.
    pub aba_zero_torque: Vec<f64>,
}

fn rows<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> Vec<Vec<f64>> {
    (0..R).map(|r| (0..C).map(|c| m[(r, c)]).collect()).collect()
}

fn check_input(name: &str, values: &[f64], n: usize) -> Result<(), ModelError> {
    if values.len() != n {
        return Err(ModelError::InputLength {
            name: name.into(),
            expected: n,
            found: values.len(),
        });
    }
    if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(ModelError::InputNotFinite {
            name: name.into(),
            index,
            value,
        });
    }
    Ok(())
}

fn evaluate_fixed<const N: usize>(chain: &Chain, q: &[f64], qd: &[f64]) -> Result<EvalReport, ModelError> {
    let model: Model<N> = chain.to_model()?;
    let mut data = Data::<N>::new();
    let qv = SVector::<f64, N>::from_column_slice(q);
    let qdv = SVector::<f64, N>::from_column_slice(qd);
    model.forward_kinematics(&mut data, &qv);
    let fk_tip = model
        .tip_placement(&data)
        .to_rows()
        .iter()
        .map(|r| r.to_vec())
        .collect();
    let joint_frames = data
        .placements
        .iter()
        .map(|x| x.to_rows().iter().map(|r| r.to_vec()).collect())
        .collect();
    let jacobian_tip = rows(&model.tip_jacobian(&data));
    let jdot_qdot_tip = model
        .frame_jdot_qdot(&mut data, &qv, &qdv, model.tip_frame())
        .iter()
        .copied()
        .collect();
    let mass = model.crba(&mut data, &qv);
    let gravity = model.gravity_torque(&mut data, &qv);
    let nle = model.nle(&mut data, &qv, &qdv);
    let coriolis = model.coriolis_matrix(&mut data, &qv, &qdv);
    let aba = model.try_forward_dynamics(&mut data, &qv, &qdv, &SVector::zeros(), &[])?;
    Ok(EvalReport {
        joint_names: model.joint_names.clone(),
        q: q.to_vec(),
        qd: qd.to_vec(),
        fk_tip,
        joint_frames,
        jacobian_tip,
        jdot_qdot_tip,
        mass: rows(&mass),
        gravity: gravity.iter().copied().collect(),
        nle: nle.iter().copied().collect(),
        coriolis: rows(&coriolis),
        aba_zero_torque: aba.iter().copied().collect(),
    })
}

/// Evaluate every quantity of `chain` at (q, q̇); checks lengths and finiteness first.
pub fn evaluate(chain: &Chain, q: &[f64], qd: &[f64]) -> Result<EvalReport, ModelError> {
    let n = chain.dof();
    check_input("q", q, n)?;
    check_input("qd", qd, n)?;
    macro_rules! dispatch {
        ($($n:literal),*) => {
            match n {
                $($n => evaluate_fixed::<$n>(chain, q, qd),)*
                _ => Err(ModelError::DofMismatch { expected: MAX_DOF, found: n }),
            }
        };
    }
    dispatch!(1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12)
}
