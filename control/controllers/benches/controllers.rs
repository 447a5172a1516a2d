//! Control-step compute time of every controller (one `step` at a typical teleoperation state
//! of the LWR4+, moving through 1000 states), including the cycle's shared kinematics and
//! dynamics (`ArmModel::compute`, timed alone as `arm_model_compute`). Goal: `ihrcc` p50 ≤ 10 µs
//! (1 % of the 1 ms cycle).
//!
//! `cargo bench -p trocar-control --bench controllers -- --noplot`

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{SVector, Vector3};
use std::hint::black_box;
use trocar_controllers::arm::ArmModel;
use trocar_controllers::interface::{ControlInputs, RobotState, SwivelBand, TrocarMotion};
use trocar_controllers::ControllerName;
use trocar_model::lwr4plus;

fn bench_controllers(c: &mut Criterion) {
    let model = lwr4plus();
    let q0 = SVector::<f64, 7>::from_row_slice(&[-1.13, 0.36, 0.0, -1.7, 0.0, 0.91, 0.0]);
    let states: Vec<RobotState> = (0..1000)
        .map(|k| {
            let t = k as f64 * 1e-3;
            let mut s = RobotState::at_rest(q0 + SVector::from_fn(|i, _| 0.02 * (t * 3.0 + i as f64).sin()));
            s.qd = SVector::from_fn(|i, _| 0.05 * (t * 3.0 + i as f64).cos());
            s.time = t;
            s
        })
        .collect();
    let inputs = ControlInputs {
        tip_desired: Vector3::new(-0.229, 0.485, 0.208),
        tip_desired_velocity: Vector3::new(0.01, 0.0, 0.0),
        trocar: TrocarMotion {
            position: Vector3::new(-0.24, 0.49, 0.31),
            velocity: Vector3::zeros(),
        },
        swivel_band: SwivelBand { min: -0.3, max: 0.3 },
        dt: 1e-3,
    };
    let mut arm_model = ArmModel::new(model.clone()).unwrap();
    let mut k = 0usize;
    c.bench_function("arm_model_compute", |b| {
        b.iter(|| {
            k = (k + 1) % states.len();
            let s = black_box(&states[k]);
            black_box(arm_model.compute(&s.q, &s.qd))
        })
    });
    for name in ControllerName::all() {
        let mut controller = name.build(None, model.clone()).unwrap();
        let mut k = 0usize;
        c.bench_function(&format!("step_{name}"), |b| {
            b.iter(|| {
                k = (k + 1) % states.len();
                let s = black_box(&states[k]);
                let arm = arm_model.compute(&s.q, &s.qd);
                black_box(controller.step(s, &arm, black_box(&inputs)))
            })
        });
    }
}

criterion_group!(benches, bench_controllers);
criterion_main!(benches);
