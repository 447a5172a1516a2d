//! µs per measurement for vision's trocar motion (the filter, its shadow and the respiratory
//! predictor's refit, `TrocarMotion::measure`) on a 90 s Lujan breath at 30 fps with the demo's
//! noise, against the 33 ms frame budget. `cargo bench -p trocar-vision --bench motion`.

use std::time::Instant;

use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use trocar_shared::respiration::Waveform;
use trocar_vision::dataset::percentile;
use trocar_vision::filter::FilterConfig;
use trocar_vision::motion::TrocarMotion;
use trocar_vision::render::standard_normal;

fn main() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut normal = move || standard_normal(&mut rng);
    let w = Waveform::default();
    let noise = Vector3::new(0.8e-5, 2.7e-5, 2.1e-4);
    let claimed = Vector3::new(0.95e-5, 0.57e-5, 5.2e-5);
    let r = Matrix3::from_diagonal(&claimed.component_mul(&claimed));
    println!("| predictor | frames | p50 µs | p99 µs | max µs | share of a 33 ms frame at p99 |");
    println!("|---|---|---|---|---|---|");
    for enabled in [false, true] {
        let mut config = FilterConfig::default();
        config.breathing.enabled = enabled;
        let mut motion = TrocarMotion::new(config);
        let mut us = Vec::new();
        for k in 0..90 * 30u64 {
            let t = k as f64 / 30.0;
            let truth = Vector3::new(-0.23, 0.49, 0.31 + 0.010 * w.displacement(t).0);
            let z = truth + Vector3::new(normal(), normal(), normal()).component_mul(&noise);
            let t_ns = 1_000_000_000 + (t * 1e9) as u64;
            let start = Instant::now();
            motion.measure(t_ns, &z, &r);
            let published = motion.estimate(t_ns);
            us.push(start.elapsed().as_secs_f64() * 1e6);
            std::hint::black_box(published);
        }
        // The first 8 s learn nothing yet (start-up): score the steady state.
        let steady = &mut us[8 * 30..];
        let (p50, p99) = (percentile(steady, 50.0), percentile(steady, 99.0));
        let max = steady.iter().copied().fold(0.0, f64::max);
        println!(
            "| {} | {} | {p50:.1} | {p99:.1} | {max:.1} | {:.2} % |",
            if enabled { "on" } else { "off (filter and shadow only)" },
            steady.len(),
            p99 / 33_000.0 * 100.0
        );
    }
}
