//! Speed of the fixed-size LWR4+ model, one bench per operation, ids matching the C++ Pinocchio
//! harness (`bench-cpp/pinocchio_bench.cpp`) so `scripts/bench-vs-pinocchio.sh` can put them
//! side by side: fk_jacobian_tip, rnea, crba, coriolis_matrix, aba, nle.
//!
//! Inputs: 1000 random states (fixed seed) cycled; q uniform in the position limits, q̇ in the
//! velocity limits, q̈ in ±5 rad/s², τ in ±½ effort limit — the same distribution the C++
//! harness uses (not the same numbers; timing does not depend on them).
//!
//! `cargo bench -p trocar-control --bench model -- --noplot`

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{SMatrix, SVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use trocar_model::{Chain, Data, ExternalWrench, LoadOptions, Model};

const N: usize = 7;
const CONFIGS: usize = 1000;
const SEED: u64 = 42;

struct State {
    q: SVector<f64, N>,
    qd: SVector<f64, N>,
    qdd: SVector<f64, N>,
    tau: SVector<f64, N>,
}

fn finite_or(x: f64, fallback: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        fallback
    }
}

fn states(chain: &Chain) -> Vec<State> {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    (0..CONFIGS)
        .map(|_| {
            let mut s = State {
                q: SVector::zeros(),
                qd: SVector::zeros(),
                qdd: SVector::zeros(),
                tau: SVector::zeros(),
            };
            for (i, joint) in chain.joints.iter().enumerate() {
                let l = &joint.limits;
                let (lo, hi) = if joint.continuous {
                    (-std::f64::consts::PI, std::f64::consts::PI)
                } else {
                    (
                        finite_or(l.lower, -std::f64::consts::PI),
                        finite_or(l.upper, std::f64::consts::PI),
                    )
                };
                let v = finite_or(l.velocity, 2.0);
                let e = finite_or(l.effort, 100.0);
                s.q[i] = rng.random_range(lo..hi);
                s.qd[i] = rng.random_range(-v..v);
                s.qdd[i] = rng.random_range(-5.0..5.0);
                s.tau[i] = rng.random_range(-0.5 * e..0.5 * e);
            }
            s
        })
        .collect()
}

fn bench_model(c: &mut Criterion) {
    let chain = Chain::from_urdf_file(
        concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/lwr4plus.urdf"),
        "lwr_base",
        "tool_tip",
        &LoadOptions::default(),
    )
    .expect("load lwr4plus.urdf");
    let model: Model<N> = chain.to_model::<N>().expect("7-DoF model");
    let states = states(&chain);
    let mut data = Data::<N>::default();
    let no_wrenches: &[ExternalWrench] = &[];

    // Each iteration takes the next state, so all 1000 are cycled.
    macro_rules! cycled {
        ($name:literal, |$s:ident| $body:expr) => {{
            let mut k = 0usize;
            c.bench_function($name, |b| {
                b.iter(|| {
                    let $s = black_box(&states[k]);
                    k = (k + 1) % CONFIGS;
                    black_box($body)
                })
            });
        }};
    }

    cycled!("fk_jacobian_tip", |s| {
        model.forward_kinematics(&mut data, &s.q);
        let j: SMatrix<f64, 6, N> = model.tip_jacobian(&data);
        j
    });
    cycled!("rnea", |s| model.rnea(&mut data, &s.q, &s.qd, &s.qdd));
    cycled!("crba", |s| {
        let m: SMatrix<f64, N, N> = model.crba(&mut data, &s.q);
        m
    });
    cycled!("coriolis_matrix", |s| {
        let c: SMatrix<f64, N, N> = model.coriolis_matrix(&mut data, &s.q, &s.qd);
        c
    });
    cycled!("aba", |s| model.forward_dynamics(
        &mut data,
        &s.q,
        &s.qd,
        &s.tau,
        no_wrenches
    ));
    cycled!("nle", |s| model.nle(&mut data, &s.q, &s.qd));
}

criterion_group!(benches, bench_model);
criterion_main!(benches);
