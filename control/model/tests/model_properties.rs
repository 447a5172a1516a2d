//! Identities the model must satisfy, checked by finite differences and algebra on the shipped
//! LWR4+ at random states (the Pinocchio comparison is in `pinocchio_oracle.rs`).

use nalgebra::{SMatrix, SVector, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trocar_model::projector::{hierarchical_projectors, inertia_weighted_pinv, task_projection};
use trocar_model::{lwr4plus, Data, ExternalWrench, Model, LWR4PLUS_ELBOW, LWR4PLUS_SHOULDER, LWR4PLUS_WRIST};

type V7 = SVector<f64, 7>;

fn random_state(rng: &mut ChaCha8Rng, model: &Model<7>) -> (V7, V7) {
    let q = V7::from_fn(|i, _| {
        let l = model.limits[i];
        rng.random_range(l.lower * 0.9..l.upper * 0.9)
    });
    let qd = V7::from_fn(|i, _| rng.random_range(-1.0..1.0) * model.limits[i].velocity);
    (q, qd)
}

#[test]
fn mdot_minus_two_c_is_skew_symmetric() {
    let model = lwr4plus();
    let mut data = Data::new();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let h = 1e-6;
    for _ in 0..50 {
        let (q, qd) = random_state(&mut rng, &model);
        // Ṁ by central differences along q̇.
        let m_plus = model.crba(&mut data, &(q + qd * h));
        let m_minus = model.crba(&mut data, &(q - qd * h));
        let m_dot = (m_plus - m_minus) / (2.0 * h);
        let c = model.coriolis_matrix(&mut data, &q, &qd);
        let s = m_dot - c * 2.0;
        let asym = (s + s.transpose()).abs().max();
        assert!(asym < 1e-6 * (1.0 + m_dot.abs().max()), "Ṁ − 2C not skew: {asym}");
        // And C q̇ is the velocity part of the RNEA.
        let cqd = model.coriolis_torque(&mut data, &q, &qd);
        assert!((c * qd - cqd).abs().max() < 1e-10);
    }
}

#[test]
fn jacobian_and_jdot_qdot_match_finite_differences_of_the_kinematics() {
    let model = lwr4plus();
    let mut data = Data::new();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let tip = model.tip_frame();
    let h = 1e-6;
    for _ in 0..50 {
        let (q, qd) = random_state(&mut rng, &model);
        model.forward_kinematics(&mut data, &q);
        let j = model.tip_jacobian(&data);
        let p = |data: &mut Data<7>, q: &V7| {
            model.forward_kinematics(data, q);
            model.tip_placement(data)
        };
        let (xp, xm) = (p(&mut data, &(q + qd * h)), p(&mut data, &(q - qd * h)));
        let v_fd = (xp.trans - xm.trans) / (2.0 * h);
        assert!((j.fixed_rows::<3>(0) * qd - v_fd).norm() < 1e-6);
        // Angular velocity: vee((Ṙ) Rᵀ).
        let r_dot = (xp.rot - xm.rot) / (2.0 * h);
        let w = r_dot * p(&mut data, &q).rot.transpose();
        let w_fd = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
        assert!((j.fixed_rows::<3>(3) * qd - w_fd).norm() < 1e-6);
        // J̇ q̇ = d/dt (J q̇) along the motion with q̈ = 0.
        let jq = |data: &mut Data<7>, q: &V7| {
            model.forward_kinematics(data, q);
            model.tip_jacobian(data) * qd
        };
        let bias_fd = (jq(&mut data, &(q + qd * h)) - jq(&mut data, &(q - qd * h))) / (2.0 * h);
        let bias = model.frame_jdot_qdot(&mut data, &q, &qd, tip);
        assert!(
            (bias - bias_fd).norm() < 1e-5 * (1.0 + bias.norm()),
            "{bias} vs {bias_fd}"
        );
    }
}

#[test]
fn external_wrench_acts_through_the_point_jacobian_transpose() {
    let model = lwr4plus();
    let mut data = Data::new();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..20 {
        let (q, qd) = random_state(&mut rng, &model);
        let tau = V7::from_fn(|_, _| rng.random_range(-5.0..5.0));
        model.forward_kinematics(&mut data, &q);
        let elbow = model.frame_id(LWR4PLUS_ELBOW).unwrap();
        let body = model.frame_body(elbow).unwrap();
        let point = model.frame_position(&data, elbow) + Vector3::new(0.03, -0.02, 0.05);
        let force = Vector3::new(10.0, -4.0, 2.0);
        let torque = Vector3::new(0.3, 0.1, -0.2);
        let jac = model.point_jacobian(&data, Some(body), &point);
        let tau_ext = jac.fixed_rows::<3>(0).transpose() * force + jac.fixed_rows::<3>(3).transpose() * torque;
        let wrench = ExternalWrench {
            body,
            point,
            force,
            torque,
        };
        let with = model.forward_dynamics(&mut data, &q, &qd, &tau, &[wrench]).unwrap();
        let equivalent = model
            .forward_dynamics(&mut data, &q, &qd, &(tau + tau_ext), &[])
            .unwrap();
        assert!((with - equivalent).norm() < 1e-9 * (1.0 + with.norm()));
        // Forward dynamics inverts the RNEA.
        let back = model.rnea_with_wrenches(&mut data, &q, &qd, &with, &[wrench]);
        assert!((back - tau).norm() < 1e-9);
    }
}

#[test]
fn projectors_satisfy_their_defining_identities() {
    let model = lwr4plus();
    let mut data = Data::new();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let wrist = model.frame_id(LWR4PLUS_WRIST).unwrap();
    let elbow = model.frame_id(LWR4PLUS_ELBOW).unwrap();
    for _ in 0..50 {
        let (q, _) = random_state(&mut rng, &model);
        let m = model.crba(&mut data, &q);
        let m_inv = m.try_inverse().unwrap();
        let j_tip: SMatrix<f64, 3, 7> = model.tip_jacobian(&data).fixed_rows::<3>(0).into();
        let j_wrist: SMatrix<f64, 3, 7> = model.frame_jacobian(&data, wrist).fixed_rows::<3>(0).into();
        let j_elbow: SMatrix<f64, 3, 7> = model.frame_jacobian(&data, elbow).fixed_rows::<3>(0).into();
        let jbar = inertia_weighted_pinv(&j_tip, &m_inv).unwrap();
        // J J̄ = I; J̄ is M-weighted: J̄ = M⁻¹ Jᵀ (J M⁻¹ Jᵀ)⁻¹, so M J̄ lies in range(Jᵀ).
        assert!((j_tip * jbar - SMatrix::<f64, 3, 3>::identity()).abs().max() < 1e-9);
        let p = task_projection(&j_tip, &m_inv).unwrap();
        let nt = p.nullspace_transpose;
        // Idempotent, and torques through it cause no tip acceleration: J M⁻¹ Nᵀ = 0.
        assert!((nt * nt - nt).abs().max() < 1e-9);
        assert!((j_tip * m_inv * nt).abs().max() < 1e-9);
        // Dynamic consistency: Nᵀ leaves J̄ᵀ-mapped task forces alone (Nᵀ Jᵀ = 0 on J̄ᵀ side).
        let residual = (jbar.transpose() * nt).abs().max();
        assert!(
            residual < 1e-9 * (1.0 + jbar.abs().max()),
            "J̄ᵀNᵀ = {residual}, J̄ max {}",
            jbar.abs().max()
        );
        let h = hierarchical_projectors(&j_tip, &j_wrist, &m_inv).unwrap();
        let tau_elbow = h.second * j_elbow.transpose() * Vector3::new(5.0, -3.0, 2.0);
        assert!(
            (j_tip * m_inv * tau_elbow).norm() < 1e-9,
            "elbow torque must not accelerate the tip: {} (tau {})",
            (j_tip * m_inv * tau_elbow).norm(),
            tau_elbow.norm()
        );
        assert!(
            (j_wrist * m_inv * tau_elbow).norm() < 1e-9,
            "elbow torque must not accelerate the wrist"
        );
        assert!((j_tip * m_inv * h.first * j_wrist.transpose() * Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-9);
        // The swivel motion survives the second projection: a torque along ∇ψ keeps a real part.
        model.forward_kinematics(&mut data, &q);
        let frames = model
            .swivel_frames(LWR4PLUS_SHOULDER, LWR4PLUS_ELBOW, LWR4PLUS_WRIST)
            .unwrap();
        let swivel = model.swivel(&data, &frames);
        if swivel.conditioning > 0.1 {
            let kept = (h.second * swivel.gradient).dot(&(m_inv * swivel.gradient));
            assert!(
                kept > 1e-3 * swivel.gradient.dot(&(m_inv * swivel.gradient)),
                "swivel torque projected away"
            );
        }
    }
}

#[test]
fn swivel_gradient_matches_finite_differences_and_angle_is_the_plane_rotation() {
    let model = lwr4plus();
    let mut data = Data::new();
    let frames = model
        .swivel_frames(LWR4PLUS_SHOULDER, LWR4PLUS_ELBOW, LWR4PLUS_WRIST)
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let h = 1e-6;
    let mut checked = 0;
    for _ in 0..200 {
        let (q, _) = random_state(&mut rng, &model);
        model.forward_kinematics(&mut data, &q);
        let s = model.swivel(&data, &frames);
        if s.conditioning < 0.05 || s.angle.abs() > 3.0 {
            continue; // near-degenerate or at the ±π wrap
        }
        for k in 0..7 {
            let mut qp = q;
            let mut qm = q;
            qp[k] += h;
            qm[k] -= h;
            model.forward_kinematics(&mut data, &qp);
            let ap = model.swivel(&data, &frames).angle;
            model.forward_kinematics(&mut data, &qm);
            let am = model.swivel(&data, &frames).angle;
            assert!(((ap - am) / (2.0 * h) - s.gradient[k]).abs() < 1e-5, "joint {k}");
        }
        checked += 1;
    }
    assert!(checked > 100, "too few well-conditioned samples: {checked}");
    // On the LWR4+, the elbow joint E1 (index 2) rotates the arm plane about the S-W axis only
    // when the elbow is bent: at q = (0, 0.5, θ, -1.2, 0, 0, 0) ψ = θ (to first order exactly).
    for theta in [-0.8, -0.3, 0.4, 1.1] {
        let q = V7::from_row_slice(&[0.0, 0.5, theta, -1.2, 0.0, 0.0, 0.0]);
        model.forward_kinematics(&mut data, &q);
        let s = model.swivel(&data, &frames);
        assert!(s.conditioning > 0.1);
        let reference = {
            let q0 = V7::from_row_slice(&[0.0, 0.5, 0.0, -1.2, 0.0, 0.0, 0.0]);
            model.forward_kinematics(&mut data, &q0);
            model.swivel(&data, &frames).angle
        };
        // Rotating the elbow by θ about S-E changes ψ monotonically in θ (sign convention check).
        assert!(
            (s.angle - reference).signum() == theta.signum(),
            "θ={theta}: ψ={} ref={reference}",
            s.angle
        );
    }
}

#[test]
fn inertial_error_scales_masses_and_adds_payload() {
    let model = lwr4plus();
    let scaled = model.with_inertial_error(&[1.1; 7], 0.5, &Vector3::zeros());
    let base: f64 = model.body_masses().iter().sum();
    let more: f64 = scaled.body_masses().iter().sum();
    assert!((more - (base * 1.1 + 0.5)).abs() < 1e-12);
    let mut d = Data::new();
    let q = V7::from_row_slice(&[0.2, 0.7, 0.0, -1.0, 0.3, 0.5, 0.0]);
    assert!(scaled.gravity_torque(&mut d, &q).norm() > model.gravity_torque(&mut d, &q).norm());
}

/// `all_terms` is the one kinematics pass the controllers share: it must give exactly what the
/// separate calls give (the simulator's published results are byte-identical across the change),
/// and leave `data` valid for frame placements and Jacobians.
#[test]
fn all_terms_equal_the_separate_calls_bit_for_bit() {
    let model = lwr4plus();
    let (mut shared, mut separate) = (Data::new(), Data::new());
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..50 {
        let (q, qd) = random_state(&mut rng, &model);
        let all = model.all_terms(&mut shared, &q, &qd);
        assert_eq!(all.mass, model.crba(&mut separate, &q));
        assert_eq!(all.coriolis, model.coriolis_torque(&mut separate, &q, &qd));
        assert_eq!(all.gravity, model.gravity_torque(&mut separate, &q));
        model.forward_kinematics(&mut separate, &q);
        let tip = model.tip_frame();
        assert_eq!(
            model.frame_placement(&shared, tip).trans,
            model.frame_placement(&separate, tip).trans
        );
        assert_eq!(model.frame_jacobian(&shared, tip), model.frame_jacobian(&separate, tip));
    }
}
