//! The hot-path model API allocates nothing: a counting global allocator observes every call.
//! (Its own test binary, so the allocator applies only here.)

use nalgebra::{SMatrix, SVector, Vector3};
use trocar_model::projector::{hierarchical_projectors, inertia_weighted_pinv, task_projection};
use trocar_model::{lwr4plus, Data, ExternalWrench, LWR4PLUS_ELBOW, LWR4PLUS_SHOULDER, LWR4PLUS_WRIST};

#[path = "../../test-support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::allocations;

#[test]
fn fk_jacobians_dynamics_and_projectors_allocate_nothing() {
    // Set-up may allocate (URDF parsing, names).
    let model = lwr4plus();
    let mut data = Data::<7>::new();
    let tip = model.tip_frame();
    let elbow = model.frame_id(LWR4PLUS_ELBOW).unwrap();
    let wrist = model.frame_id(LWR4PLUS_WRIST).unwrap();
    let swivel = model
        .swivel_frames(LWR4PLUS_SHOULDER, LWR4PLUS_ELBOW, LWR4PLUS_WRIST)
        .unwrap();
    let elbow_body = model.frame_body(elbow).unwrap();
    let mut checksum = 0.0;

    let before = allocations();
    for k in 0..1000 {
        let t = k as f64 * 1e-3;
        let q = SVector::<f64, 7>::from_fn(|i, _| 0.3 * (t + i as f64).sin());
        let qd = SVector::<f64, 7>::from_fn(|i, _| 0.5 * (t * 2.0 + i as f64).cos());
        let tau = SVector::<f64, 7>::from_fn(|i, _| (i as f64) - 3.0);
        model.forward_kinematics(&mut data, &q);
        let j_tip = model.tip_jacobian(&data);
        let j_elbow = model.frame_jacobian(&data, elbow);
        let j_wrist = model.frame_jacobian(&data, wrist);
        let p = model.frame_position(&data, elbow);
        let j_point = model.point_jacobian(&data, Some(elbow_body), &p);
        let s = model.swivel(&data, &swivel);
        let bias = model.frame_jdot_qdot(&mut data, &q, &qd, tip);
        let rnea = model.rnea(&mut data, &q, &qd, &tau);
        let m = model.crba(&mut data, &q);
        let g = model.gravity_torque(&mut data, &q);
        let h = model.nle(&mut data, &q, &qd);
        let c = model.coriolis_matrix(&mut data, &q, &qd);
        let wrench = ExternalWrench::force_at(elbow_body, p, Vector3::new(1.0, 2.0, 3.0));
        let qdd = model.forward_dynamics(&mut data, &q, &qd, &tau, &[wrench]).unwrap();
        let m_inv = m.try_inverse().unwrap();
        let jt: SMatrix<f64, 3, 7> = j_tip.fixed_rows::<3>(0).into();
        let jw: SMatrix<f64, 3, 7> = j_wrist.fixed_rows::<3>(0).into();
        let jbar = inertia_weighted_pinv(&jt, &m_inv).unwrap();
        let proj = task_projection(&j_tip, &m_inv).unwrap();
        let hier = hierarchical_projectors(&jt, &jw, &m_inv).unwrap();
        checksum += j_tip[(0, 0)] + j_elbow[(1, 1)] + j_point[(2, 2)] + s.angle + bias[0] + rnea[0] + m[(0, 0)];
        checksum +=
            g[1] + h[2] + c[(1, 2)] + qdd[3] + jbar[(0, 0)] + proj.nullspace_transpose[(1, 1)] + hier.second[(2, 2)];
    }
    let after = allocations();
    assert!(checksum.is_finite());
    assert_eq!(
        after - before,
        0,
        "the model hot path allocated {} times in 1000 iterations",
        after - before
    );
}

#[test]
fn the_counter_sees_allocations() {
    counting_alloc::assert_counter_sees_allocations();
}
