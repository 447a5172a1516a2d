//! Camera-to-robot calibration, eye-to-hand: the camera is fixed, a marker board rides on the
//! flange. Unknowns X = T_base_cam (camera pose in the robot base frame) and
//! Y = T_flange_board; every recorded pair (flange pose F_i = T_base_flange, board pose
//! B_i = T_cam_board from the image) satisfies
//!
//! ```text
//! B_i = X⁻¹ · F_i · Y          (T_cam_board = T_cam_base · T_base_flange · T_flange_board)
//! ```
//!
//! Two OpenCV 4.6 solvers, mapped onto that equation:
//! * `calibrateRobotWorldHandEye` (SHAH, LI) solves ᶜT_w ʷT_b = ᶜT_g ᵍT_b for a camera on the
//!   gripper. Inverting ours gives B_i⁻¹ X⁻¹ = Y⁻¹ F_i⁻¹, i.e. T_board_cam T_cam_base =
//!   T_board_flange T_flange_base: the *board* plays OpenCV's camera and *our camera* plays its
//!   world. Inputs world2cam = B_i⁻¹, base2gripper = F_i⁻¹; outputs base2world = T_cam_base
//!   (= X⁻¹) and gripper2cam = T_board_flange (= Y⁻¹). Both unknowns at once.
//! * `calibrateHandEye` (TSAI, PARK, HORAUD, ANDREFF, DANIILIDIS) solves the eye-in-hand
//!   ᵇT_g ᵍT_c ᶜT_t = const. Passing base→gripper (F_i⁻¹) as "gripper2base" and B_i as
//!   "target2cam" turns it into F_i⁻¹ X B_i = Y, the eye-to-hand form (OpenCV docs), so its
//!   "cam2gripper" output is X = T_base_cam itself. Y is then the chordal mean of F_i⁻¹ X B_i.
//!
//! **Translation polish** (on by default, `refine_translation`): with the solver's rotations
//! fixed, the translation part of B_i = X⁻¹ F_i Y is linear in (t_y, t_x⁻¹):
//! R_x⁻¹ R_Fi t_y + t_x⁻¹ = t_Bi − R_x⁻¹ t_Fi (3n × 6), solved by least squares. Some solvers
//! (LI, and the separable ones under rotation noise) get the rotation right to 0.03° but the
//! translation only to several mm, because they solve translation from a system that amplifies
//! rotation noise (Enebuse et al. 2022); the polish removes that without changing the rotation.
//!
//! **Rotation diversity.** AX = XB problems need two relative motions with non-parallel rotation
//! axes (OpenCV docs; Tsai–Lenz 1989). [`rotation_diversity`] measures the RMS relative rotation
//! perpendicular to the dominant axis over all pose pairs; below the hard minimum the solve is
//! refused (all rotations about one axis leave the translation along it unobservable), below
//! the recommended value it warns.

use nalgebra::{Isometry3, Matrix3, Rotation3, SymmetricEigen, Translation3, UnitQuaternion, Vector3};
use opencv::calib3d;
use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use serde::Serialize;

/// The solver to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// calibrateRobotWorldHandEye, Shah 2013 (both transforms jointly; default).
    Shah,
    /// calibrateRobotWorldHandEye, Li et al. 2010.
    Li,
    /// calibrateHandEye, Tsai–Lenz 1989 (separable).
    Tsai,
    /// calibrateHandEye, Park–Martin 1994 (separable).
    Park,
    /// calibrateHandEye, Horaud–Dornaika 1995 (separable).
    Horaud,
    /// calibrateHandEye, Andreff et al. 1999 (simultaneous).
    Andreff,
    /// calibrateHandEye, Daniilidis 1999 dual quaternions (simultaneous).
    Daniilidis,
}

/// Acceptance rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandEyeConfig {
    pub min_poses: usize,
    /// Below this rotation diversity (deg) the solve is refused.
    pub min_diversity_deg: f64,
    /// Below this it warns.
    pub recommended_diversity_deg: f64,
    /// Re-solve both translations by least squares with the rotations fixed (module doc).
    pub refine_translation: bool,
}

impl Default for HandEyeConfig {
    fn default() -> Self {
        HandEyeConfig {
            min_poses: 5,
            min_diversity_deg: 3.0,
            recommended_diversity_deg: 15.0,
            refine_translation: true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HandEyeError {
    #[error("{found} usable pose pairs, at least {required} needed")]
    TooFewPoses { found: usize, required: usize },
    #[error(
        "the flange rotations lack diversity: {diversity_deg:.2}° RMS about axes other than the dominant one \
         (need ≥ {required_deg:.1}°); all rotations are (nearly) about one axis, which leaves the \
         calibration unobservable — rotate the flange about at least two different axes"
    )]
    NoRotationDiversity { diversity_deg: f64, required_deg: f64 },
    #[error("OpenCV hand-eye solver failed: {0}")]
    Solver(String),
}

impl From<opencv::Error> for HandEyeError {
    fn from(e: opencv::Error) -> Self {
        HandEyeError::Solver(e.message)
    }
}

/// A solved hand-eye calibration with its residuals.
#[derive(Debug, Clone, PartialEq)]
pub struct HandEye {
    pub method: Method,
    /// Camera pose in the robot base frame (maps camera-frame points into the base frame).
    pub t_base_cam: Isometry3<f64>,
    /// Board pose in the flange frame.
    pub t_flange_board: Isometry3<f64>,
    /// Per pose: angle (deg) and distance (mm) between the measured T_cam_board and
    /// X⁻¹ F_i Y.
    pub residual_rot_deg: Vec<f64>,
    pub residual_trans_mm: Vec<f64>,
    pub diversity_deg: f64,
    pub warnings: Vec<String>,
}

impl HandEye {
    pub fn rms_rot_deg(&self) -> f64 {
        rms(&self.residual_rot_deg)
    }
    pub fn rms_trans_mm(&self) -> f64 {
        rms(&self.residual_trans_mm)
    }
}

pub(crate) fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// RMS relative rotation (deg) about axes perpendicular to the dominant rotation axis, over all
/// pose pairs: √(λ₂ / n_pairs) of the scatter Σ θ² a aᵀ of the relative rotations θ·a.
pub fn rotation_diversity(flange: &[Isometry3<f64>]) -> f64 {
    let mut scatter = Matrix3::<f64>::zeros();
    let mut pairs = 0usize;
    for i in 0..flange.len() {
        for j in i + 1..flange.len() {
            let w = (flange[i].rotation.inverse() * flange[j].rotation).scaled_axis();
            scatter += w * w.transpose();
            pairs += 1;
        }
    }
    if pairs == 0 {
        return 0.0;
    }
    let mut ev: Vec<f64> = SymmetricEigen::new(scatter / pairs as f64)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    ev.sort_by(f64::total_cmp);
    ev[1].max(0.0).sqrt().to_degrees()
}

fn mat_r(r: &Rotation3<f64>) -> opencv::Result<Mat> {
    let m = r.matrix();
    Mat::from_slice_2d(&[
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ])
}

fn mat_t(t: &Vector3<f64>) -> opencv::Result<Mat> {
    Mat::from_slice_2d(&[[t.x], [t.y], [t.z]])
}

fn split(poses: impl Iterator<Item = Isometry3<f64>>) -> opencv::Result<(Vector<Mat>, Vector<Mat>)> {
    let mut rs = Vector::<Mat>::new();
    let mut ts = Vector::<Mat>::new();
    for p in poses {
        rs.push(mat_r(&p.rotation.to_rotation_matrix())?);
        ts.push(mat_t(&p.translation.vector)?);
    }
    Ok((rs, ts))
}

fn isometry(r: &Mat, t: &Mat) -> Result<Isometry3<f64>, HandEyeError> {
    let mut r64 = Mat::default();
    r.convert_to(&mut r64, opencv::core::CV_64F, 1.0, 0.0)?;
    let mut t64 = Mat::default();
    t.convert_to(&mut t64, opencv::core::CV_64F, 1.0, 0.0)?;
    let (rv, tv) = (r64.data_typed::<f64>()?, t64.data_typed::<f64>()?);
    if rv.len() != 9 || tv.len() != 3 || rv.iter().chain(tv).any(|v| !v.is_finite()) {
        return Err(HandEyeError::Solver(format!(
            "solver returned {} rotation and {} translation values (or non-finite ones)",
            rv.len(),
            tv.len()
        )));
    }
    let m = Matrix3::from_row_slice(rv);
    // Re-orthonormalise: the solvers return a rotation to round-off only.
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m));
    Ok(Isometry3::from_parts(Translation3::new(tv[0], tv[1], tv[2]), rot))
}

/// Chordal mean of rigid transforms (mean translation, quaternion mean with sign alignment).
pub fn mean_isometry(poses: &[Isometry3<f64>]) -> Isometry3<f64> {
    let q0 = poses[0].rotation;
    let mut q = nalgebra::Vector4::zeros();
    let mut t = Vector3::zeros();
    for p in poses {
        let c = p.rotation.coords;
        q += if c.dot(&q0.coords) < 0.0 { -c } else { c };
        t += p.translation.vector;
    }
    let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(q));
    Isometry3::from_parts(Translation3::from(t / poses.len() as f64), rot)
}

/// The translation polish of the module doc; rotations are kept.
fn refine_translations(
    flange: &[Isometry3<f64>],
    board: &[Isometry3<f64>],
    x: &Isometry3<f64>,
    y: &Isometry3<f64>,
) -> (Isometry3<f64>, Isometry3<f64>) {
    let n = flange.len();
    let r_cb = x.rotation.inverse().to_rotation_matrix().into_inner();
    let mut a = nalgebra::DMatrix::<f64>::zeros(3 * n, 6);
    let mut b = nalgebra::DVector::<f64>::zeros(3 * n);
    for (i, (f, bp)) in flange.iter().zip(board).enumerate() {
        let rf = f.rotation.to_rotation_matrix().into_inner();
        a.fixed_view_mut::<3, 3>(3 * i, 0).copy_from(&(r_cb * rf));
        a.fixed_view_mut::<3, 3>(3 * i, 3).copy_from(&Matrix3::identity());
        b.fixed_rows_mut::<3>(3 * i)
            .copy_from(&(bp.translation.vector - r_cb * f.translation.vector));
    }
    let Ok(sol) = a.svd(true, true).solve(&b, 1e-12) else {
        return (*x, *y);
    };
    let t_y = Vector3::new(sol[0], sol[1], sol[2]);
    let t_cam_base = Vector3::new(sol[3], sol[4], sol[5]);
    let x_inv = Isometry3::from_parts(Translation3::from(t_cam_base), x.rotation.inverse());
    (
        x_inv.inverse(),
        Isometry3::from_parts(Translation3::from(t_y), y.rotation),
    )
}

/// Solves X = T_base_cam and Y = T_flange_board from matched flange poses (T_base_flange) and
/// board poses (T_cam_board); see the module doc for the mapping onto OpenCV.
pub fn solve_hand_eye(
    flange: &[Isometry3<f64>],
    board: &[Isometry3<f64>],
    method: Method,
    cfg: &HandEyeConfig,
) -> Result<HandEye, HandEyeError> {
    assert_eq!(flange.len(), board.len(), "flange and board poses must be paired");
    let required = cfg.min_poses.max(3);
    if flange.len() < required {
        return Err(HandEyeError::TooFewPoses {
            found: flange.len(),
            required,
        });
    }
    let diversity = rotation_diversity(flange);
    if diversity < cfg.min_diversity_deg {
        return Err(HandEyeError::NoRotationDiversity {
            diversity_deg: diversity,
            required_deg: cfg.min_diversity_deg,
        });
    }
    let mut warnings = Vec::new();
    if diversity < cfg.recommended_diversity_deg {
        warnings.push(format!(
            "rotation diversity {diversity:.1}° is below the recommended {:.0}°: the result is sensitive to noise; \
             record poses rotated further about two or more axes",
            cfg.recommended_diversity_deg
        ));
    }
    if flange.len() < 10 {
        warnings.push(format!("only {} poses; 15–30 are recommended", flange.len()));
    }
    let (t_base_cam, t_flange_board) = match method {
        Method::Shah | Method::Li => {
            let (rw, tw) = split(board.iter().map(|b| b.inverse()))?;
            let (rb, tb) = split(flange.iter().map(|f| f.inverse()))?;
            let (mut r_bw, mut t_bw, mut r_gc, mut t_gc) =
                (Mat::default(), Mat::default(), Mat::default(), Mat::default());
            let m = if method == Method::Shah {
                calib3d::RobotWorldHandEyeCalibrationMethod::CALIB_ROBOT_WORLD_HAND_EYE_SHAH
            } else {
                calib3d::RobotWorldHandEyeCalibrationMethod::CALIB_ROBOT_WORLD_HAND_EYE_LI
            };
            calib3d::calibrate_robot_world_hand_eye(&rw, &tw, &rb, &tb, &mut r_bw, &mut t_bw, &mut r_gc, &mut t_gc, m)?;
            (isometry(&r_bw, &t_bw)?.inverse(), isometry(&r_gc, &t_gc)?.inverse())
        }
        _ => {
            let (rg, tg) = split(flange.iter().map(|f| f.inverse()))?;
            let (rt, tt) = split(board.iter().copied())?;
            let (mut r_x, mut t_x) = (Mat::default(), Mat::default());
            let m = match method {
                Method::Tsai => calib3d::HandEyeCalibrationMethod::CALIB_HAND_EYE_TSAI,
                Method::Park => calib3d::HandEyeCalibrationMethod::CALIB_HAND_EYE_PARK,
                Method::Horaud => calib3d::HandEyeCalibrationMethod::CALIB_HAND_EYE_HORAUD,
                Method::Andreff => calib3d::HandEyeCalibrationMethod::CALIB_HAND_EYE_ANDREFF,
                _ => calib3d::HandEyeCalibrationMethod::CALIB_HAND_EYE_DANIILIDIS,
            };
            calib3d::calibrate_hand_eye(&rg, &tg, &rt, &tt, &mut r_x, &mut t_x, m)?;
            let x = isometry(&r_x, &t_x)?;
            let ys: Vec<Isometry3<f64>> = flange.iter().zip(board).map(|(f, b)| f.inverse() * x * b).collect();
            (x, mean_isometry(&ys))
        }
    };
    let (t_base_cam, t_flange_board) = if cfg.refine_translation {
        refine_translations(flange, board, &t_base_cam, &t_flange_board)
    } else {
        (t_base_cam, t_flange_board)
    };
    let (mut residual_rot_deg, mut residual_trans_mm) = (Vec::new(), Vec::new());
    for (f, b) in flange.iter().zip(board) {
        let predicted = t_base_cam.inverse() * f * t_flange_board;
        residual_rot_deg.push((predicted.rotation.inverse() * b.rotation).angle().to_degrees());
        residual_trans_mm.push((predicted.translation.vector - b.translation.vector).norm() * 1e3);
    }
    Ok(HandEye {
        method,
        t_base_cam,
        t_flange_board,
        residual_rot_deg,
        residual_trans_mm,
        diversity_deg: diversity,
        warnings,
    })
}
