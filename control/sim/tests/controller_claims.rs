//! Each paper's claim on the simulator: the compensated controller beats its baseline on the
//! paper's own metric, with the papers' gains and the shipped scenarios.
//!
//! The claims were established on Simulator I's rigid plant (same-cycle torque, no rotor
//! inertia, link-side friction 0.1 × Jubien) and are asserted there in full. On the default
//! hardware-faithful plant (elastic joints, rotor inertia through the torque loop, next-cycle
//! FRI command) the tip / RCM / force parts of 001's and 002's claims still hold and are asserted
//! too; what does not hold there yet (000's RBF advantage; 001's and 002's swivel-band bounds) is
//! Controllers II's (docs/simulator.md §2, "What changed for the controllers").

use std::path::PathBuf;
use trocar_controllers::registry;
use trocar_sim::metrics::Metrics;
use trocar_sim::runner::run_with_controller;
use trocar_sim::{RunOptions, Scenario};

#[derive(Clone, Copy, PartialEq)]
enum Plant {
    /// Simulator I: rigid joints, torque acting in the cycle it was computed for.
    Rigid,
    /// The default: elastic joints, rotor inertia, the KRC torque loop, next-cycle command.
    Hardware,
}

fn run_on(plant: Plant, scenario: &str, controller: &str) -> Metrics {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios")
        .join(scenario);
    let mut scenario = Scenario::from_file(&path).unwrap();
    if plant == Plant::Rigid {
        let mut spec = scenario.spec.clone();
        spec.drive.model = trocar_sim::plant::DriveModel::Rigid;
        spec.robot.friction_scale = 0.1;
        spec.krc.command_delay_cycles = 0;
        spec.krc.torque_bias_nm = 0.0;
        scenario = Scenario::from_spec(spec, scenario.source.clone(), &scenario.base_dir).unwrap();
    }
    let mut c = registry::build(controller, None, scenario.nominal.clone()).unwrap();
    run_with_controller(&scenario, c.as_mut(), &RunOptions::default())
        .unwrap()
        .metrics
}

fn run(scenario: &str, controller: &str) -> Metrics {
    run_on(Plant::Rigid, scenario, controller)
}

#[test]
fn neural_admittance_beats_decoupled_on_trajectory_and_rcm_rmse_under_breathing() {
    // 000 Table I metrics, on the paper's three paths with a realistic moving RCM (Lujan breathing,
    // 10 mm, 4 s). On the paper's own 0.05 m at 5 Hz RCM motion the RBF does not help the RCM
    // error (docs/results.md); that motion is 5 g of peak acceleration (docs/simulator.md).
    for scenario in [
        "000_line_breathing.toml",
        "000_sine_breathing.toml",
        "000_helix_breathing.toml",
    ] {
        let base = run(scenario, "decoupled");
        let neural = run(scenario, "neural-admittance");
        assert!(
            neural.tip_error_m.rmse < base.tip_error_m.rmse,
            "{scenario}: trajectory RMSE neural {:.3} mm vs decoupled {:.3} mm",
            neural.tip_error_m.rmse * 1e3,
            base.tip_error_m.rmse * 1e3
        );
        assert!(
            neural.rcm_error_m.rmse < base.rcm_error_m.rmse,
            "{scenario}: RCM RMSE neural {:.3} mm vs decoupled {:.3} mm",
            neural.rcm_error_m.rmse * 1e3,
            base.rcm_error_m.rmse * 1e3
        );
    }
}

#[test]
fn ihrcc_beats_dcac_on_tip_error_rcm_error_and_wall_force_under_nurse_push() {
    let dcac = run("001_nurse_push.toml", "dcac");
    let ihrcc = run("001_nurse_push.toml", "ihrcc");
    assert!(
        ihrcc.tip_error_m.rmse < dcac.tip_error_m.rmse,
        "‖E_X‖: {} vs {}",
        ihrcc.tip_error_m.rmse,
        dcac.tip_error_m.rmse
    );
    assert!(
        ihrcc.rcm_error_m.rmse < dcac.rcm_error_m.rmse,
        "d: {} vs {}",
        ihrcc.rcm_error_m.rmse,
        dcac.rcm_error_m.rmse
    );
    assert!(
        ihrcc.wall_force_n.rmse < dcac.wall_force_n.rmse,
        "‖F_e‖: {} vs {}",
        ihrcc.wall_force_n.rmse,
        dcac.wall_force_n.rmse
    );
    // The 30 N push overpowers DCAC's free null space (the arm swings far out of the band); the
    // swivel spring of IHRCC (k_ψ = 150 N/rad) holds ψ within 0.1 rad of the band edge.
    let band_max = ihrcc.swivel_rad.band_max;
    assert!(
        dcac.swivel_rad.max > band_max + 0.5,
        "DCAC ψ max {}",
        dcac.swivel_rad.max
    );
    assert!(
        ihrcc.swivel_rad.max < band_max + 0.1,
        "IHRCC ψ max {}",
        ihrcc.swivel_rad.max
    );
}

#[test]
fn secs_beats_ccc_on_tip_and_rcm_error_and_keeps_the_swivel_in_band() {
    let ccc = run("002_fixed_pose_hand.toml", "ccc");
    let secs = run("002_fixed_pose_hand.toml", "secs");
    assert!(
        secs.tip_error_m.rmse < ccc.tip_error_m.rmse,
        "‖E_X‖: {} vs {}",
        secs.tip_error_m.rmse,
        ccc.tip_error_m.rmse
    );
    assert!(
        secs.rcm_error_m.rmse < ccc.rcm_error_m.rmse,
        "RCM: {} vs {}",
        secs.rcm_error_m.rmse,
        ccc.rcm_error_m.rmse
    );
    assert_eq!(
        secs.swivel_rad.time_outside_band_s, 0.0,
        "SECS keeps ψ in the safe band"
    );
}

#[test]
fn on_the_hardware_plant_ihrcc_and_secs_still_beat_their_baselines_on_tip_rcm_and_force() {
    let dcac = run_on(Plant::Hardware, "001_nurse_push.toml", "dcac");
    let ihrcc = run_on(Plant::Hardware, "001_nurse_push.toml", "ihrcc");
    for (what, c, b) in [
        ("tip", ihrcc.tip_error_m.rmse, dcac.tip_error_m.rmse),
        ("rcm", ihrcc.rcm_error_m.rmse, dcac.rcm_error_m.rmse),
        ("force", ihrcc.wall_force_n.rmse, dcac.wall_force_n.rmse),
    ] {
        assert!(c < b, "001 nurse push, {what} RMSE: ihrcc {c} vs dcac {b}");
    }
    // The swivel spring still holds ψ far closer to the band than DCAC's free null space (which
    // swings > 2 rad), though no longer within 0.1 rad of its edge (Controllers II).
    assert!(
        ihrcc.swivel_rad.max + 1.0 < dcac.swivel_rad.max,
        "ψ max ihrcc {} dcac {}",
        ihrcc.swivel_rad.max,
        dcac.swivel_rad.max
    );
    let ccc = run_on(Plant::Hardware, "002_fixed_pose_hand.toml", "ccc");
    let secs = run_on(Plant::Hardware, "002_fixed_pose_hand.toml", "secs");
    assert!(
        secs.tip_error_m.rmse < ccc.tip_error_m.rmse,
        "002 tip: {} vs {}",
        secs.tip_error_m.rmse,
        ccc.tip_error_m.rmse
    );
    assert!(
        secs.rcm_error_m.rmse < ccc.rcm_error_m.rmse,
        "002 rcm: {} vs {}",
        secs.rcm_error_m.rmse,
        ccc.rcm_error_m.rmse
    );
    assert!(
        // (A "+ 1.0" rad margin here could never hold: ψ ranges are hundredths of a radian.)
        secs.swivel_rad.range < ccc.swivel_rad.range,
        "ψ range secs {} ccc {}",
        secs.swivel_rad.range,
        ccc.swivel_rad.range
    );
}
