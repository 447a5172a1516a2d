//! The simulator's hot path — plant (elastic drives behind the torque loop) + KRC (command delay
//! line, supervision, sensor bias and noise) + wall + breathing + tissue + nurse + teleoperator +
//! the default controller — allocates nothing per control cycle (counting global allocator,
//! per-thread counter; its own test binary).

use std::path::Path;
use trocar_controllers::arm::ArmModel;
use trocar_sim::{Controller, JointPdGravity, Scenario, World};

#[path = "../../test-support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::allocations;

#[test]
fn a_control_cycle_allocates_nothing() {
    counting_alloc::assert_counter_sees_allocations();
    // 001_nurse_push with breathing and a tissue plane added: every per-step module is active.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/001_nurse_push.toml");
    let text = std::fs::read_to_string(path).unwrap().replace(
        "[reference]",
        "[breathing]\nprofile = \"lujan\"\namplitude_m = 0.01\nperiod_s = 4.0\n\n[tissue]\ndepth_below_tip_m = -0.001\n\n[reference]",
    );
    let text = text.replace("start_s = 2.0", "start_s = 0.2");
    // The hardware envelope on top: a two-cycle delay line and the payload error.
    let text = format!("envelope = \"hardware\"\n{text}");
    let s = Scenario::from_toml_str(&text, Path::new(".")).unwrap();
    assert_eq!(s.plant_config.drive.model, trocar_sim::plant::DriveModel::Elastic);
    assert_eq!(s.krc_config.command_delay_cycles, 2);
    let mut world = World::new(&s).unwrap();
    let mut arm_model = ArmModel::new(s.nominal.clone()).unwrap();
    let mut controller = JointPdGravity::new(
        JointPdGravity::DEFAULT_KP.into(),
        JointPdGravity::DEFAULT_KD.into(),
        false,
    );
    controller.reset();
    let before = allocations();
    for _ in 0..1500 {
        let (state, inputs) = world.observe();
        let arm = arm_model.compute(&state.q, &state.qd);
        let tau = controller.step(&state, &arm, &inputs);
        world.advance(&tau);
    }
    let after = allocations();
    assert_eq!(
        after - before,
        0,
        "{} allocations in 1500 control cycles",
        after - before
    );
    // Every module really ran.
    assert!(world.truth.hand_force.norm() > 1.0);
    assert!(world.truth.wall_force.norm() > 0.0);
    assert!(world.truth.tissue_force.norm() > 0.0);
}
