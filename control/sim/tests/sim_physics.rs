//! Physics of the plant and the abdominal wall: energy conservation, rest under exact gravity
//! compensation, wall-force direction, shaft-point Jacobian, stability refusal.

use nalgebra::{SVector, Vector3};
use trocar_model::{lwr4plus, Data};
use trocar_sim::plant::{DriveConfig, JointLoad, Plant, PlantConfig};
use trocar_sim::scenario::DEFAULT_Q0;
use trocar_sim::wall::{shaft_closest_point, Wall, WallConfig};
use trocar_sim::Scenario;

type J = SVector<f64, 7>;

/// How the motors start in [`free_plant`].
#[derive(Clone, Copy)]
enum Motors {
    /// Turning with the links, springs relaxed: the springs carry no load.
    WithLinks,
    /// At rest while the links move: the springs wind up and exchange energy with the motors.
    AtRest,
}

fn free_plant(physics_hz: f64, drive: DriveConfig, motors: Motors) -> Plant {
    let mut model = lwr4plus();
    model.gravity = Vector3::zeros();
    let config = PlantConfig {
        physics_hz,
        friction_scale: 0.0,
        end_stop_stiffness: 0.0,
        end_stop_damping: 0.0,
        saturate_torque: false,
        drive,
        ..PlantConfig::default()
    };
    let mut p = Plant::new(model, config, J::from(DEFAULT_Q0)).unwrap();
    p.qd = J::from([0.4, -0.3, 0.5, 0.4, -0.6, 0.5, 0.8]);
    p.theta_d = match motors {
        Motors::WithLinks => p.qd,
        Motors::AtRest => J::zeros(),
    };
    p
}

/// The elastic LWR4+ drive without joint damping: only the integrator can lose energy.
fn undamped_elastic() -> DriveConfig {
    let d = DriveConfig::lwr4plus();
    DriveConfig::with(d.stiffness, d.rotor_inertia, d.torque_gain, 0.0)
}

/// Largest relative energy deviation over `duration_s` of free motion.
fn energy_drift(physics_hz: f64, drive: DriveConfig, motors: Motors, duration_s: f64) -> f64 {
    let mut p = free_plant(physics_hz, drive, motors);
    let e0 = p.kinetic_energy();
    let steps = (physics_hz * duration_s).round() as usize;
    let mut worst: f64 = 0.0;
    for _ in 0..steps {
        p.substep(&J::zeros(), |_, _, _, _| JointLoad::zero());
        worst = worst.max((p.kinetic_energy() - e0).abs() / e0);
    }
    worst
}

#[test]
fn energy_is_conserved_without_torque_friction_or_gravity() {
    let drift_5k = energy_drift(5000.0, DriveConfig::rigid(), Motors::WithLinks, 1.0);
    let drift_10k = energy_drift(10000.0, DriveConfig::rigid(), Motors::WithLinks, 1.0);
    eprintln!("max relative energy error over 1 s: {drift_5k:.3e} at 5 kHz, {drift_10k:.3e} at 10 kHz");
    assert!(drift_5k < 1e-3, "energy drift {drift_5k:e} at 5 kHz");
    // First-order integrator: halving the step roughly halves the energy error.
    assert!(
        drift_10k < 0.7 * drift_5k,
        "drift at 10 kHz {drift_10k:e} vs 5 kHz {drift_5k:e}"
    );
}

#[test]
fn elastic_joints_conserve_energy_to_first_order_without_damping() {
    // Link + apparent motor kinetic energy + joint springs. The motors start at rest under
    // moving links, so the springs wind up and carry energy back and forth (with co-moving
    // motors they would stay relaxed and nothing here would exercise them).
    //
    // The springs are integrated implicitly (stable at any stiffness), which dissipates the
    // spring mode like a joint damper of h·K (docs/simulator.md): 2 Nm·s/rad on A1 at 5 kHz,
    // against the default drive damping of 10. The window is 20 ms, short against the
    // spring mode's numerical decay (≈ 1/8 s on A1 at 5 kHz), so the loss is still a rate.
    let window_s = 0.02;
    let drift_5k = energy_drift(5000.0, undamped_elastic(), Motors::AtRest, window_s);
    let drift_20k = energy_drift(20000.0, undamped_elastic(), Motors::AtRest, window_s);
    let damped = energy_drift(5000.0, DriveConfig::lwr4plus(), Motors::AtRest, window_s);
    eprintln!(
        "elastic over {window_s} s: undamped {drift_5k:.3e} at 5 kHz, {drift_20k:.3e} at 20 kHz; \
         default damping {damped:.3e} at 5 kHz"
    );
    // First order: a 4× smaller step predicts ¼ of the loss; asserted with a factor-2 margin.
    assert!(
        drift_20k < 0.5 * drift_5k,
        "drift at 20 kHz {drift_20k:e} vs 5 kHz {drift_5k:e}"
    );
    // The integrator's dissipation is a fraction of the physical drive damping's (h·K / D =
    // 0.2 on A1 at 5 kHz); asserted below 0.4. This also makes the measure non-vacuous: the
    // default damping must show as a loss several times larger.
    assert!(
        drift_5k < 0.4 * damped,
        "numerical loss {drift_5k:e} vs drive damping's {damped:e}"
    );
}

#[test]
fn plant_at_rest_under_exact_gravity_compensation_stays_at_rest() {
    let model = lwr4plus().with_inertial_error(
        &[1.1, 0.9, 1.05, 1.0, 0.95, 1.0, 1.2],
        0.2,
        &Vector3::new(0.0, 0.0, -0.1),
    );
    let q0 = J::from(DEFAULT_Q0);
    let mut plant = Plant::new(model.clone(), PlantConfig::default(), q0).unwrap();
    let mut data = Data::<7>::new();
    for _ in 0..10_000 {
        // The plant's own gravity (exact compensation), with friction and end stops active.
        let g = model.gravity_torque(&mut data, &plant.q);
        plant.substep(&g, |_, _, _, _| JointLoad::zero());
    }
    assert!(
        (plant.q - q0).amax() < 1e-9,
        "drifted by {:e} rad",
        (plant.q - q0).amax()
    );
    assert!(plant.qd.amax() < 1e-9);
    assert!(!plant.flags.torque_saturated && !plant.flags.end_stop);
}

#[test]
fn uncompensated_plant_falls() {
    // The converse of the rest test: without compensation the arm moves (the test above is not vacuous).
    let q0 = J::from(DEFAULT_Q0);
    let mut plant = Plant::new(lwr4plus(), PlantConfig::default(), q0).unwrap();
    for _ in 0..1000 {
        plant.substep(&J::zeros(), |_, _, _, _| JointLoad::zero());
    }
    assert!((plant.q - q0).amax() > 1e-3);
}

fn shaft_at_q0() -> (trocar_model::Model<7>, Data<7>, Vector3<f64>, Vector3<f64>) {
    let model = lwr4plus();
    let mut data = Data::<7>::new();
    model.forward_kinematics(&mut data, &J::from(DEFAULT_Q0));
    let flange = model.frame_position(&data, model.frame_id("lwr_flange").unwrap());
    let tip = model.tip_placement(&data).trans;
    (model, data, flange, tip)
}

#[test]
fn wall_force_points_from_the_shaft_toward_the_trocar() {
    let (model, data, flange, tip) = shaft_at_q0();
    let axis = (tip - flange).normalize();
    let on_shaft = tip - axis * 0.1;
    let config = WallConfig::default();
    let flange_id = model.frame_id("lwr_flange").unwrap();
    let tool_body = model.frame_body(model.tip_frame()).unwrap();
    for offset in [
        Vector3::new(0.004, 0.0, 0.0),
        Vector3::new(0.0, -0.003, 0.001),
        Vector3::new(-0.002, 0.002, 0.0),
    ] {
        let trocar = on_shaft + offset;
        let mut wall = Wall::new(config, trocar);
        let mut load = JointLoad::zero();
        let c = wall.apply(&model, &data, &J::zeros(), flange_id, tool_body, &mut load);
        let toward = trocar - c.point;
        assert!(
            c.force.dot(&toward) > 0.0,
            "force {:?} does not point toward the trocar",
            c.force
        );
        assert!(
            c.force.dot(&axis).abs() < 1e-9 * c.force.norm(),
            "force has a component along the shaft"
        );
        assert!((c.force.norm() - config.contact_stiffness * toward.norm()).abs() < 1e-9);
        assert!((c.rcm_error - toward.norm()).abs() < 1e-12);
        // Applied through the shaft point's Jacobian.
        let jac = model.point_position_jacobian(&data, Some(tool_body), &c.point);
        assert!((load.tau - jac.transpose() * c.force).amax() < 1e-12);
        // Newton's third law on the trocar: it is pulled back toward the shaft.
        let before = (wall.position - c.point).norm();
        for _ in 0..50 {
            wall.integrate(2e-4);
        }
        assert!((wall.position - c.point).norm() < before);
    }
}

#[test]
fn shaft_point_jacobian_matches_finite_differences() {
    let (model, data, flange, tip) = shaft_at_q0();
    let tool_body = model.frame_body(model.tip_frame()).unwrap();
    let trocar = tip + (flange - tip) * 0.45 + Vector3::new(0.003, -0.002, 0.0);
    let (c, _, _, clamped) = shaft_closest_point(&flange, &tip, &trocar);
    assert!(!clamped);
    let jac = model.point_position_jacobian(&data, Some(tool_body), &c);
    // The material point of the tool at c, carried by the tool body.
    let x = data.placements[tool_body];
    let local = x.inverse().apply(&c);
    let q0 = J::from(DEFAULT_Q0);
    let eps = 1e-6;
    let mut d = Data::<7>::new();
    for k in 0..7 {
        let mut qp = q0;
        let mut qm = q0;
        qp[k] += eps;
        qm[k] -= eps;
        model.forward_kinematics(&mut d, &qp);
        let p = d.placements[tool_body].apply(&local);
        model.forward_kinematics(&mut d, &qm);
        let m = d.placements[tool_body].apply(&local);
        let fd = (p - m) / (2.0 * eps);
        let col: Vector3<f64> = jac.column(k).into();
        assert!((fd - col).norm() < 1e-7, "joint {k}: fd {fd:?} vs J {col:?}");
    }
}

#[test]
fn scenario_refuses_a_physics_rate_beyond_the_stability_limit() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/demo.toml")).unwrap();
    let base = std::path::Path::new(".");
    // The shipped rate is fine.
    let s = Scenario::from_toml_str(&text, base).unwrap();
    eprintln!(
        "stiffest mode at q0: ω = {:.0} rad/s ({})",
        s.stiffest_mode.0, s.stiffest_mode.1
    );
    assert!(s.stiffest_mode.0 / 5000.0 <= 1.0);
    // A 10⁴× stiffer wall at 5 kHz is refused, naming the rate and the spring.
    let stiff = text.replace("[trocar]", "[wall]\ncontact_stiffness_n_m = 2.0e7\n\n[trocar]");
    let Err(e) = Scenario::from_toml_str(&stiff, base) else {
        panic!("a 2e7 N/m wall at 5 kHz was accepted")
    };
    assert_eq!(e.field, "rates.physics_hz", "{e}");
    assert!(e.rule.contains("wall.contact_stiffness_n_m"), "{e}");
    // ... and accepted at a rate that satisfies the limit.
    let fast = stiff.replace("physics_hz = 5000.0", "physics_hz = 20000.0");
    assert!(Scenario::from_toml_str(&fast, base).is_ok());
}
