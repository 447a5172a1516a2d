//! The hardware-faithful drive (docs/simulator.md §2, docs/lwr4plus-model.md §8): the FRI command
//! path's delay, the elastic joint against its analytic two-mass step response, and the KRC's
//! torque loop dividing the rotor inertia by 1 + K_T.
//!
//! All tests drive joint A6 (index 6): its axis is the tool shaft, about which link 7 and the
//! tool are symmetric, so its gravity torque is zero, the wall does not act on a spin of the
//! shaft, and its reaction on the other (much heavier, gravity-compensated) joints is small.

use nalgebra::{Complex, SVector};
use std::path::Path;
use trocar_sim::{Scenario, World};

type J = SVector<f64, 7>;

const A6: usize = 6;

/// A quiet scenario: no friction, no noise, no bias, exact encoders, no breathing or people.
fn scenario(extra_drive: &str, delay: usize, physics_hz: f64) -> Scenario {
    let text = format!(
        "name = \"drive\"\nduration_s = 1.0\n\n[rates]\ncontrol_hz = 1000.0\nphysics_hz = {physics_hz:.1}\nlog_hz = 1000.0\n\n\
         [robot]\nfriction_scale = 0.0\n\n[krc]\nencoder_resolution_rad = 0.0\ntorque_noise_nm = 0.0\ntorque_bias_nm = 0.0\n\
         command_delay_cycles = {delay}\n\n[drive]\n{extra_drive}\n"
    );
    Scenario::from_toml_str(&text, Path::new(".")).unwrap()
}

/// Command `step` on A6 from sample `k0` on (zero before); returns per cycle (t, q_A6, τ_J A6)
/// at each observation.
fn step_response(s: &Scenario, k0: usize, step: f64, cycles: usize) -> Vec<(f64, f64, f64)> {
    let mut world = World::new(s).unwrap();
    let mut out = Vec::with_capacity(cycles);
    for k in 0..cycles {
        let (state, _) = world.observe();
        out.push((state.time, world.plant.q[A6], world.plant.tau_joint[A6]));
        let mut tau = J::zeros();
        if k >= k0 {
            tau[A6] = step;
        }
        world.advance(&tau);
    }
    out
}

/// Link inertia about A6 at q0 (plant model) and the drive's apparent rotor inertia.
fn inertias(s: &Scenario) -> (f64, f64) {
    let mut data = trocar_model::Data::<7>::new();
    let m = s.plant_model.crba(&mut data, &J::from(s.spec.robot.q0));
    (m[(A6, A6)], s.plant_config.drive.apparent_rotor_inertia()[A6])
}

/// Two-mass step response from rest (motor B', link M, spring K, damper D, torque u from τ = 0):
/// relative coordinate x = θ − q obeys ẍ + (D/μ) ẋ + (K/μ) x = u/B' (μ = B'M/(B'+M)), and
/// momentum gives q = (u τ²/2 − B' x)/(B' + M), τ_J = K x + D ẋ. Returns (q − q0, τ_J).
fn analytic(u: f64, b: f64, m: f64, k: f64, d: f64, tau: f64) -> (f64, f64) {
    let mu = b * m / (b + m);
    let (c1, c0) = (d / mu, k / mu);
    let disc = Complex::new(c1 * c1 - 4.0 * c0, 0.0).sqrt();
    let l1 = (-c1 + disc) / 2.0;
    let l2 = (-c1 - disc) / 2.0;
    let x_ss = u / (b * c0);
    let (e1, e2) = ((l1 * tau).exp(), (l2 * tau).exp());
    let x = x_ss * (1.0 + (l2 * e1 - l1 * e2) / (l1 - l2)).re;
    let xd = x_ss * (l1 * l2 * (e1 - e2) / (l1 - l2)).re;
    ((u * tau * tau / 2.0 - b * x) / (b + m), k * x + d * xd)
}

#[test]
fn a_torque_computed_from_sample_k_acts_from_cycle_k_plus_the_delay() {
    for delay in [1usize, 3] {
        let s = scenario("", delay, 5000.0);
        let k0 = 10;
        let r = step_response(&s, k0, 1.0, k0 + delay + 3);
        let q0 = r[0].1;
        // Nothing moves until the command acts: through cycle k0 + delay the joint is at rest
        // (to rounding of the gravity-compensated arm).
        for (i, (_, q, _)) in r.iter().enumerate().take(k0 + delay + 1) {
            assert!(
                (q - q0).abs() < 1e-12,
                "delay {delay}: A6 moved by {:e} at cycle {i}",
                q - q0
            );
        }
        // One cycle later it has (1 Nm on ≈ 0.06 kg·m² for 1 ms: ≈ 8e-6 rad).
        let moved = r[k0 + delay + 1].1 - q0;
        assert!(
            moved > 1e-6,
            "delay {delay}: A6 moved only {moved:e} one cycle after the command acted"
        );
    }
}

#[test]
fn elastic_joint_step_response_matches_the_two_mass_solution() {
    // A lightly damped joint (ζ = 0.01, the low end) at the low-end stiffness and the high-end
    // torque gain, so the joint mode rings; 100 kHz physics resolves it (ω h ≈ 0.02).
    let s = scenario(
        "stiffness_nm_rad = [5000.0, 5000.0, 3000.0, 3000.0, 3000.0, 1000.0, 1000.0]\ndamping_ratio = 0.01\ntorque_gain = 10.0",
        2,
        100_000.0,
    );
    let d = &s.plant_config.drive;
    let (m, b) = inertias(&s);
    let (k, damping) = (d.stiffness[A6], d.damping[A6]);
    let omega = (k * (b + m) / (b * m)).sqrt();
    eprintln!("A6: link M = {m:.3e}, apparent rotor B' = {b:.3e} kg·m², K = {k}, D = {damping:.3e}; joint mode ω = {omega:.0} rad/s");
    // Precondition: the ringing is resolved and is more than a rounding error.
    assert!(omega / 100_000.0 < 0.05);
    let u = 2.0;
    let (k0, delay) = (5, 2);
    let r = step_response(&s, k0, u, 40);
    let (t_act, q0) = (r[k0 + delay].0, r[0].1);
    let mut worst_q: f64 = 0.0;
    let mut worst_tau: f64 = 0.0;
    let (mut peak_q, mut peak_tau): (f64, f64) = (0.0, 0.0);
    let mut rigid_gap: f64 = 0.0;
    for (t, q, tau_j) in &r[k0 + delay..] {
        let (qa, ta) = analytic(u, b, m, k, damping, t - t_act);
        worst_q = worst_q.max((q - q0 - qa).abs());
        worst_tau = worst_tau.max((tau_j - ta).abs());
        peak_q = peak_q.max(qa.abs());
        peak_tau = peak_tau.max(ta.abs());
        // A rigid joint would carry u·M/(B'+M) from the first instant.
        rigid_gap = rigid_gap.max((tau_j - u * m / (b + m)).abs());
    }
    eprintln!(
        "33 ms after the step: |q − q_analytic| ≤ {:.2} % of peak, |τ_J − τ_J,analytic| ≤ {:.2} % of peak; rigid model off by {:.0} %",
        100.0 * worst_q / peak_q,
        100.0 * worst_tau / peak_tau,
        100.0 * rigid_gap / peak_tau
    );
    // Margins: 1 % on the link angle, 5 % on the joint torque (first-order integrator, the
    // small reaction of the other joints); the rigid answer is off by far more (≥ 50 %).
    assert!(
        worst_q < 0.01 * peak_q,
        "link angle off by {worst_q:e} (peak {peak_q:e})"
    );
    assert!(
        worst_tau < 0.05 * peak_tau,
        "joint torque off by {worst_tau:e} (peak {peak_tau:e})"
    );
    assert!(
        rigid_gap > 0.5 * peak_tau,
        "the joint did not ring: not an elastic response"
    );
}

/// Apparent inertia u·τ/q̇ seen at A6 30 ms after a torque step (the joint mode has died out).
fn apparent_inertia(torque_gain: f64) -> (f64, f64, f64) {
    let s = scenario(&format!("torque_gain = {torque_gain:.1}"), 1, 5000.0);
    let (m, b_apparent) = inertias(&s);
    let u = 1.0;
    let (k0, n) = (2, 30);
    let r = step_response(&s, k0, u, k0 + 1 + n + 1);
    let dt = 1e-3;
    let qd = (r[k0 + 1 + n].1 - r[k0 + n].1) / dt;
    // Midpoint of the last cycle: q̇ there ≈ u (n − ½) T_c / I.
    let apparent = u * (n as f64 - 0.5) * dt / qd;
    (apparent, b_apparent + m, s.plant_config.drive.rotor_inertia[A6] + m)
}

#[test]
fn the_krc_torque_loop_divides_the_rotor_inertia_by_one_plus_k_t() {
    // The ends of the K_T range and no loop at all; B = Jubien's IA7 = 0.399 kg·m².
    let (open, expected_open, _) = apparent_inertia(0.0);
    let mut previous = open;
    for k_t in [4.0, 10.0] {
        let (seen, expected, physical) = apparent_inertia(k_t);
        eprintln!("K_T = {k_t}: apparent inertia {seen:.4} kg·m², expected B/(1+K_T) + M = {expected:.4}, physical B + M = {physical:.4}");
        // Margin 3 % (the discrete velocity estimate, the other joints' reaction).
        assert!(
            (seen / expected - 1.0).abs() < 0.03,
            "K_T = {k_t}: {seen} vs {expected}"
        );
        assert!(seen < previous, "a larger K_T must make the joint lighter");
        previous = seen;
    }
    assert!(
        (open / expected_open - 1.0).abs() < 0.03,
        "no loop: {open} vs {expected_open}"
    );
    // The range's top end makes A6 about 10× lighter than its bare rotor.
    assert!(open / previous > 8.0, "reduction only {:.1}×", open / previous);
}
