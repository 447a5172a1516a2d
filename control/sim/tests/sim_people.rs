//! The people and the patient: nurse force profile and swivel push, teleoperator path shapes
//! and the eq. 15 mapping, breathing profiles, KRC external-torque estimate.

use nalgebra::{Matrix3, SVector, Vector3};
use std::path::Path;
use trocar_controllers::arm::ArmModel;
use trocar_sim::breathing::{Breathing, BreathingProfile};
use trocar_sim::nurse::{Push, PushDirection};
use trocar_sim::teleoperator::{TaskPath, Teleoperator};
use trocar_sim::{Controller, JointPdGravity, Scenario, World};

fn scenario(name: &str) -> Scenario {
    Scenario::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../scenarios/{name}.toml"))).unwrap()
}

#[test]
fn nurse_force_ramps_holds_and_releases() {
    let p = Push {
        start: 2.0,
        ramp: 1.0,
        hold: 3.0,
        release: 2.0,
        force: 20.0,
        direction: PushDirection::SwivelPositive,
    };
    let expect = [
        (0.0, 0.0),
        (2.0, 0.0),
        (2.5, 10.0),
        (3.0, 20.0),
        (4.5, 20.0),
        (6.0, 20.0),
        (7.0, 10.0),
        (8.0, 0.0),
        (9.0, 0.0),
    ];
    for (t, f) in expect {
        assert!(
            (p.magnitude(t) - f).abs() < 1e-12,
            "t = {t}: {} N, expected {f}",
            p.magnitude(t)
        );
    }
}

/// Extent (max − min) of the slave target along each axis over `span` seconds.
fn extent(tele: &Teleoperator, span: f64) -> Vector3<f64> {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for k in 0..=20_000 {
        let (x, _) = tele.target(span * k as f64 / 20_000.0);
        lo = lo.inf(&x);
        hi = hi.sup(&x);
    }
    hi - lo
}

#[test]
fn half_ellipse_after_scaling_and_rotation_spans_8_by_15_cm() {
    // 001_teleop: master 30 × 16 cm, σ = 0.5, R = Rz(90°): slave 15 cm along y, 8 cm along x.
    let s = scenario("001_teleop");
    let world = World::new(&s).unwrap();
    let e = extent(&world.teleop, 10.0);
    assert!((e.y - 0.15).abs() < 1e-6, "extent {e:?}");
    assert!((e.x - 0.08).abs() < 1e-6, "extent {e:?}");
    assert!(e.z.abs() < 1e-9);
    // It is a half ellipse: at mid-pass the target is at the apex, 8 cm from the chord.
    let (start, _) = world.teleop.target(0.0);
    let (mid, _) = world.teleop.target(5.0);
    assert!(((mid - start).x.abs() - 0.08).abs() < 1e-6 && ((mid - start).y.abs() - 0.075).abs() < 1e-6);
}

#[test]
fn curve_paths_have_the_002_size_and_consistent_velocities() {
    for path in [
        TaskPath::HalfEllipse {
            width: 0.15,
            height: 0.08,
            period: 10.0,
        },
        TaskPath::Sine {
            width: 0.15,
            height: 0.08,
            period: 10.0,
            waves: 1.5,
        },
        TaskPath::Triangle {
            width: 0.15,
            height: 0.08,
            period: 10.0,
            waves: 1.5,
        },
    ] {
        let tele = Teleoperator::new(
            path,
            1.0,
            Matrix3::identity(),
            Vector3::zeros(),
            0.1,
            f64::INFINITY,
            Vector3::zeros(),
        );
        let e = extent(&tele, 20.0);
        assert!(
            (e.x - 0.15).abs() < 1e-4 && (e.y - 0.08).abs() < 1e-3,
            "{path:?}: {e:?}"
        );
        // Ẋ_r is the derivative of X_r (central differences, away from the triangle's corners).
        for t in [1.3, 4.1, 12.7] {
            let h = 1e-6;
            let (xp, _) = path.sample(t + h);
            let (xm, _) = path.sample(t - h);
            let (_, v) = path.sample(t);
            assert!(((xp - xm) / (2.0 * h) - v).norm() < 1e-5, "{path:?} at {t}");
        }
        // There and back: the start is reached again after two passes.
        assert!(path.sample(20.0).0.norm() < 1e-9);
    }
}

#[test]
fn helix_of_000_has_the_paper_radius_and_climb() {
    let helix = TaskPath::Helix {
        radius: 0.025,
        radius_rate: 0.02,
        frequency: 4.0,
        climb: 0.02,
    };
    for t in [0.0, 0.3, 1.0] {
        let (x, _) = helix.sample(t);
        assert!(((x.x.hypot(x.y)) - (0.025 + 0.02 * t)).abs() < 1e-12);
        assert!((x.z - 0.02 * t).abs() < 1e-12);
    }
}

#[test]
fn eq15_interpolation_converges_to_the_target_with_rate_k0() {
    // Target 2.5 cm away at t = 0 (the 000 helix start offset), fixed master: the error decays as e^{−k0 t}.
    let path = TaskPath::Line {
        velocity: Vector3::zeros(),
    };
    let anchor = Vector3::new(0.025, 0.0, 0.0);
    let mut tele = Teleoperator::new(
        path,
        1.0,
        Matrix3::identity(),
        anchor,
        2.0,
        f64::INFINITY,
        Vector3::zeros(),
    );
    let dt = 1e-3;
    for k in 0..1000 {
        tele.advance(k as f64 * dt, dt);
    }
    let expected = 0.025 * (-2.0f64).exp();
    assert!(
        ((anchor - tele.desired).norm() - expected).abs() < 1e-4,
        "{:?}",
        tele.desired
    );
}

#[test]
fn breathing_profiles_have_their_amplitude_and_period() {
    let lujan = Breathing {
        profile: BreathingProfile::Lujan {
            amplitude: 0.01,
            period: 4.0,
            exponent: 2,
        },
        axis: Vector3::z(),
    };
    let (s0, _) = lujan.displacement(0.0);
    let (s_half, v_half) = lujan.displacement(2.0);
    let (s_period, _) = lujan.displacement(4.0);
    assert!(s0.abs() < 1e-15 && (s_half - 0.01).abs() < 1e-12 && s_period.abs() < 1e-12);
    assert!(v_half.abs() < 1e-12, "inhale peak is a turning point");
    // Equal to its 2-harmonic expansion A(5/8 − ½ cos ωt − ⅛ cos 2ωt).
    for t in [0.3, 1.1, 2.9] {
        let w = std::f64::consts::TAU / 4.0;
        let series = 0.01 * (0.625 - 0.5 * (w * t).cos() - 0.125 * (2.0 * w * t).cos());
        assert!((lujan.displacement(t).0 - series).abs() < 1e-12);
    }
    let paper = Breathing {
        profile: BreathingProfile::Sine {
            amplitude: 0.05,
            frequency: 5.0,
        },
        axis: Vector3::z(),
    };
    let (s, v) = paper.displacement(0.05); // a quarter period
    assert!((s - 0.05).abs() < 1e-12 && v.abs() < 1e-9);
    let (rest, _) = paper.rest(&Vector3::new(1.0, 2.0, 3.0), 0.05);
    assert!((rest - Vector3::new(1.0, 2.0, 3.05)).norm() < 1e-12);
}

/// ψ change and the KRC's τ̂_ext (before, during) of a 20 N push from t = 2 s (001_nurse_push)
/// in `direction`, with a soft joint PD so the hand can move the arm.
fn push(direction: &str) -> (f64, f64, f64) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/001_nurse_push.toml");
    let text = std::fs::read_to_string(path).unwrap().replace(
        "direction = { swivel_to_rad = 0.6 }",
        &format!("direction = \"{direction}\""),
    );
    let s = Scenario::from_toml_str(&text, Path::new(".")).unwrap();
    let mut world = World::new(&s).unwrap();
    let kp = SVector::<f64, 7>::from([40.0, 40.0, 20.0, 20.0, 10.0, 5.0, 2.0]);
    let kd = SVector::<f64, 7>::from([8.0, 8.0, 3.0, 3.0, 0.5, 0.2, 0.05]);
    let mut arm_model = ArmModel::new(s.nominal.clone()).unwrap();
    let mut pd = JointPdGravity::new(kp, kd, false);
    world.observe();
    let psi_start = world.truth.swivel;
    let mut before = 0.0;
    for k in 0..6000 {
        let (state, inputs) = world.observe();
        if k == 1900 {
            before = state.tau_ext_estimate.norm();
        }
        let tau = pd.step(&state, &arm_model.compute(&state.q, &state.qd), &inputs);
        world.advance(&tau);
    }
    let (state, _) = world.observe();
    assert!(
        world.truth.hand_force.norm() > 19.9,
        "hand force {:?}",
        world.truth.hand_force
    );
    (world.truth.swivel - psi_start, before, state.tau_ext_estimate.norm())
}

#[test]
fn a_swivel_push_on_the_elbow_turns_the_arm_plane_its_way_and_the_krc_sees_it() {
    let (plus, before, during) = push("swivel+");
    let (minus, _, _) = push("swivel-");
    assert!(plus > 0.003, "swivel+ push turned ψ by {plus} rad");
    assert!(minus < -0.003, "swivel- push turned ψ by {minus} rad");
    // The KRC's external-torque estimate sees the hand (≈ J_eᵀ F_h at steady state).
    assert!(during > 5.0 * before.max(0.2), "τ̂_ext {before} → {during} Nm");
}
