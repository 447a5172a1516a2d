//! The in-process simulator as a robot, clocked by absolute-deadline sleeps.

use super::{JointHold, LinkStatus, Robot, Sample, Wait};
use std::io;
use trocar_controllers::interface::{Joints, RobotState};
use trocar_shared::clock::monotonic_ns;
use trocar_shared::timing::DeadlineClock;
use trocar_sim::World;

/// The in-process simulator, one control cycle per tick.
pub struct SimRobot {
    pub world: World,
    clock: Option<DeadlineClock>,
    period_ns: u64,
    /// The last measurement: the KRC's joint impedance of a hold acts on it.
    measured: RobotState,
}

impl SimRobot {
    /// `paced`: sleep to absolute deadlines (real time); otherwise run as fast as possible
    /// (tests, benchmarks of compute time).
    pub fn new(world: World, paced: bool) -> Self {
        let period_ns = (world.control_dt() * 1e9).round() as u64;
        Self {
            clock: paced.then(|| DeadlineClock::new(period_ns)),
            world,
            period_ns,
            measured: RobotState::at_rest(Joints::zeros()),
        }
    }
}

impl Robot for SimRobot {
    fn wait_state(&mut self) -> io::Result<Wait> {
        let late = self.clock.as_mut().map_or(0, |c| c.wait());
        let now = monotonic_ns();
        let deadline = self.clock.as_ref().map_or(now + self.period_ns, |c| c.deadline_ns());
        let (state, inputs) = self.world.observe();
        self.measured = state;
        Ok(Wait::Sample(Sample {
            state,
            link: LinkStatus::default(),
            sim_trocar: Some(inputs.trocar),
            wakeup_late_ns: late,
            deadline_ns: deadline,
        }))
    }

    fn write_command(&mut self, tau: &Joints, hold: Option<&JointHold>) -> io::Result<()> {
        // A hold is what the KRC adds for the command's joint impedance (as `sim-robot` does).
        let impedance = hold.map_or(Joints::zeros(), |h| {
            let (q, qd) = (self.measured.q, self.measured.qd);
            self.world
                .krc
                .hold_torque(&Joints::from(h.position), &Joints::from(h.stiffness), &q, &qd)
        });
        self.world.advance(&(tau + impedance));
        Ok(())
    }

    fn period_s(&self) -> f64 {
        self.world.control_dt()
    }
}
