//! The generalised-momentum observer recovers a known constant external torque on the
//! simulator's plant within 2 %.

use nalgebra::SVector;
use trocar_controllers::observer::MomentumObserver;
use trocar_model::{lwr4plus, Data};
use trocar_sim::plant::{JointLoad, Plant, PlantConfig};

type Joints = SVector<f64, 7>;

#[test]
fn momentum_observer_recovers_a_constant_external_torque_within_two_percent() {
    let model = lwr4plus();
    let q0 = Joints::from_row_slice(&[-1.13, 0.36, 0.0, -1.7, 0.0, 0.91, 0.0]);
    let config = PlantConfig {
        friction_scale: 0.0,
        ..PlantConfig::default()
    };
    let mut plant = Plant::new(model.clone(), config, q0).unwrap();
    let tau_ext = Joints::from_row_slice(&[3.0, -4.0, 2.0, 1.5, -0.8, 0.5, 0.2]);
    let mut observer = MomentumObserver::new(Joints::repeat(40.0));
    let mut data = Data::new();
    let substeps = 5;
    let dt = 1e-3;
    let kp = Joints::from_row_slice(&[400.0, 400.0, 200.0, 200.0, 40.0, 20.0, 4.0]);
    let kd = Joints::from_row_slice(&[20.0, 20.0, 6.0, 6.0, 0.8, 0.3, 0.06]);
    let mut estimate = Joints::zeros();
    for _ in 0..3000 {
        let (q, qd) = (plant.q, plant.qd);
        // Joint PD around q0 plus exact gravity: the robot moves while the torque acts.
        let tau_motor = kp.component_mul(&(q0 - q)) - kd.component_mul(&qd) + model.gravity_torque(&mut data, &q);
        let mass = model.crba(&mut data, &q);
        let coriolis = model.coriolis_matrix(&mut data, &q, &qd);
        let gravity = model.gravity_torque(&mut data, &q);
        estimate = observer.step(&mass, &coriolis, &gravity, &qd, &plant.tau_joint, dt);
        for _ in 0..substeps {
            plant.substep(&tau_motor, |_, _, _, _| JointLoad {
                tau: tau_ext,
                damping: nalgebra::SMatrix::zeros(),
            });
        }
    }
    let err = (estimate - tau_ext).norm() / tau_ext.norm();
    assert!(
        err < 0.02,
        "observer error {:.2} % (estimate {estimate}, truth {tau_ext})",
        err * 100.0
    );
}
