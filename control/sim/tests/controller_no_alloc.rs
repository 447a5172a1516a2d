//! Every controller's `step` (with the cycle's `ArmModel::compute`) allocates nothing, over 2000 cycles of a simulated run
//! (counting global allocator; its own test binary).

#[path = "../../test-support/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::allocations;
use std::path::Path;
use trocar_controllers::arm::ArmModel;
use trocar_controllers::ControllerName;
use trocar_sim::{Scenario, World};

#[test]
fn every_controller_step_allocates_nothing() {
    counting_alloc::assert_counter_sees_allocations();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/goals.toml");
    let scenario = Scenario::from_file(&path).unwrap();
    for name in ControllerName::all() {
        let mut controller = name.build(None, scenario.nominal.clone()).unwrap();
        let mut arm_model = ArmModel::new(scenario.nominal.clone()).unwrap();
        let mut world = World::new(&scenario).unwrap();
        controller.reset();
        let mut cycle = |world: &mut World| {
            let (state, inputs) = world.observe();
            let arm = arm_model.compute(&state.q, &state.qd);
            let tau = controller.step(&state, &arm, &inputs);
            world.advance(&tau);
        };
        // Warm-up cycle outside the count (first-use initialisation, if any).
        cycle(&mut world);
        let before = allocations();
        for _ in 0..2000 {
            cycle(&mut world);
        }
        assert_eq!(allocations() - before, 0, "controller {name} allocated in its step");
    }
}
