//! The sweep's simulator half: situations are reproducible from (seed, index) alone and stay in
//! their documented ranges; the divergence rule flags a sagging arm and passes a holding one.

use std::path::Path;
use trocar_sim::scenario::{Envelope, DEFAULT_Q0};
use trocar_sim::sweep::{ranges, run_situation, GainSet, Situation};
use trocar_sim::Scenario;

fn base() -> Scenario {
    Scenario::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/sweep.toml")).unwrap()
}

#[test]
fn situations_depend_only_on_seed_and_index_and_stay_in_their_ranges() {
    assert_eq!(Situation::draw(7, 3), Situation::draw(7, 3));
    assert_ne!(Situation::draw(7, 3), Situation::draw(7, 4));
    assert_ne!(Situation::draw(7, 3), Situation::draw(8, 3));
    let b = base();
    let (mut envelopes, mut paths) = (0, std::collections::BTreeSet::new());
    for i in 0..200 {
        let s = Situation::draw(1, i);
        for (q, q0) in s.q0.iter().zip(DEFAULT_Q0) {
            assert!((q - q0).abs() <= ranges::Q0_OFFSET_RAD);
        }
        assert!((ranges::NURSE_FORCE_N.0..=ranges::NURSE_FORCE_N.1).contains(&s.nurse_force_n));
        assert!((ranges::BREATHING_AMPLITUDE_M.0..=ranges::BREATHING_AMPLITUDE_M.1).contains(&s.breathing_amplitude_m));
        assert!(s.extra_delay_cycles <= ranges::EXTRA_DELAY_CYCLES.1);
        envelopes += usize::from(s.envelope);
        paths.insert(s.path.clone());
        // Every situation builds a valid scenario with what it drew.
        let sc = s.scenario(&b).unwrap();
        assert_eq!(sc.spec.robot.q0, s.q0);
        assert_eq!(
            sc.krc_config.command_delay_cycles,
            1 + s.extra_delay_cycles.max(usize::from(s.envelope))
        );
        assert_eq!(sc.spec.envelope == Envelope::Hardware, s.envelope);
    }
    // 25 % ± 8 % of 200 (≈ 3.3 σ of a binomial) and every path drawn.
    assert!((34..=66).contains(&envelopes), "{envelopes} envelopes in 200");
    assert_eq!(paths.len(), ranges::PATHS.len());
}

#[test]
fn divergence_flags_an_arm_that_does_not_follow_and_passes_one_that_does() {
    let b = base();
    // A situation with a moving task path: gravity-comp (τ_cmd = 0) lets the tip stay behind
    // by more than 25 mm; secs follows it.
    let s = (0..50)
        .map(|i| Situation::draw(5, i))
        .find(|s| s.path != "fixed" && s.path_scale > 0.8 && !s.envelope && s.nurse_force_n < 10.0)
        .expect("a moving, large, calm situation among 50");
    let idle = run_situation(&b, &GainSet::defaults("gravity-comp"), &s).unwrap();
    assert!(idle.divergence.contains(&"tip_error".to_string()), "{idle:?}");
    let secs = run_situation(&b, &GainSet::defaults("secs"), &s).unwrap();
    assert!(secs.divergence.is_empty(), "{secs:?}");
    assert!(secs.tip_error_max_m < 0.025);
}
