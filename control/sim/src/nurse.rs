//! A nurse's hand on the elbow (001 Fig. 10, 002 Fig. 7): trapezoidal force profiles
//! (ramp up, hold, release) applied at the elbow point, along a fixed base-frame direction or
//! along the **swivel direction**: the elbow's velocity direction for a positive rotation of the
//! arm plane about the shoulder→wrist axis, `û × r_E` with `û = SW/‖SW‖` and `r_E` the elbow's
//! offset from SW (so a `SwivelPositive` push increases ψ of 002 Fig. 2).
//!
//! A push may also have a **goal** ([`PushDirection::SwivelTo`]): the hand guides the arm to a
//! swivel angle ψ_goal ("human-guided swivel motion", 001 Fig. 10) and lets go there, as a person
//! moving the arm out of the way does, instead of pushing a free null space into its end stops.
//! It pushes along ±ê_ψ toward ψ_goal with the profile's force, eased off linearly over the last
//! [`GOAL_EASE_RAD`] (a hand of stiffness F/[`GOAL_EASE_RAD`] about ψ_goal, saturated at F).

use super::plant::JointLoad;
use nalgebra::Vector3;
use trocar_model::{Data, FrameId, Model, SwivelFrames};

/// At most this many pushes per scenario (fixed size: no allocation on the hot path).
pub const MAX_PUSHES: usize = 8;

/// Over the last this many rad before its goal a [`PushDirection::SwivelTo`] hand eases its force
/// off linearly to zero (rad).
pub const GOAL_EASE_RAD: f64 = 0.1;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PushDirection {
    /// A fixed unit vector in the base frame.
    Fixed(Vector3<f64>),
    SwivelPositive,
    SwivelNegative,
    /// Along ±ê_ψ toward the swivel angle ψ_goal (rad), easing off near it (see the module doc).
    SwivelTo(f64),
}

/// Fraction of a goal push's force at swivel angle `psi` for goal `goal`, signed along +ê_ψ:
/// ±1 farther than [`GOAL_EASE_RAD`] from the goal, linear to 0 at it.
pub fn goal_push_factor(psi: f64, goal: f64) -> f64 {
    ((goal - psi) / GOAL_EASE_RAD).clamp(-1.0, 1.0)
}

/// One push: 0 until `start`, linear ramp to `force` over `ramp`, hold for `hold`, linear
/// release over `release` (s, N).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Push {
    pub start: f64,
    pub ramp: f64,
    pub hold: f64,
    pub release: f64,
    pub force: f64,
    pub direction: PushDirection,
}

impl Push {
    /// Force magnitude at time `t` (N).
    pub fn magnitude(&self, t: f64) -> f64 {
        let x = t - self.start;
        let up = self.ramp;
        let top = up + self.hold;
        let end = top + self.release;
        if x <= 0.0 || x >= end {
            0.0
        } else if x < up {
            self.force * x / up
        } else if x <= top {
            self.force
        } else {
            self.force * (end - x) / self.release
        }
    }
}

/// The arm-plane frames the hand needs.
#[derive(Clone, Copy, Debug)]
pub struct NurseFrames {
    pub shoulder: FrameId,
    pub elbow: FrameId,
    pub wrist: FrameId,
    pub elbow_body: usize,
}

#[derive(Clone, Copy, Debug)]
pub struct Nurse {
    pushes: [Option<Push>; MAX_PUSHES],
    pub frames: NurseFrames,
    /// Hand force of the last sub-step (N).
    pub force: Vector3<f64>,
}

/// Unit swivel direction at the elbow (see the module doc); zero if the arm is stretched.
pub use trocar_controllers::swivel_force::elbow_swivel_direction as swivel_direction;

impl Nurse {
    /// At most [`MAX_PUSHES`] pushes (the scenario validation checks it); extra ones are ignored.
    pub fn new(pushes: &[Push], frames: NurseFrames) -> Self {
        let mut arr = [None; MAX_PUSHES];
        for (slot, p) in arr.iter_mut().zip(pushes) {
            *slot = Some(*p);
        }
        Self {
            pushes: arr,
            frames,
            force: Vector3::zeros(),
        }
    }

    /// Hand force at time `t` for the arm at `data`'s kinematics; adds it to `load`.
    pub fn apply(&mut self, t: f64, model: &Model<7>, data: &Data<7>, load: &mut JointLoad) -> Vector3<f64> {
        self.force = Vector3::zeros();
        if self.pushes.iter().flatten().all(|p| p.magnitude(t) == 0.0) {
            return self.force;
        }
        let s = model.frame_position(data, self.frames.shoulder);
        let e = model.frame_position(data, self.frames.elbow);
        let w = model.frame_position(data, self.frames.wrist);
        let mut f = Vector3::zeros();
        for p in self.pushes.iter().flatten() {
            let m = p.magnitude(t);
            if m != 0.0 {
                let dir = match p.direction {
                    PushDirection::Fixed(d) => d,
                    PushDirection::SwivelPositive => swivel_direction(&s, &e, &w),
                    PushDirection::SwivelNegative => -swivel_direction(&s, &e, &w),
                    PushDirection::SwivelTo(goal) => {
                        let frames = SwivelFrames {
                            shoulder: self.frames.shoulder,
                            elbow: self.frames.elbow,
                            wrist: self.frames.wrist,
                        };
                        let psi = model.swivel(data, &frames).angle;
                        swivel_direction(&s, &e, &w) * goal_push_factor(psi, goal)
                    }
                };
                f += dir * m;
            }
        }
        if f != Vector3::zeros() {
            let jac = model.point_position_jacobian(data, Some(self.frames.elbow_body), &e);
            load.add_point_force(&jac, &f, None);
        }
        self.force = f;
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_goal_push_drives_toward_the_goal_and_lets_go_there() {
        // Far below the goal: full force along +ê_ψ; far above: along −ê_ψ.
        assert_eq!(goal_push_factor(0.0, 0.6), 1.0);
        assert_eq!(goal_push_factor(1.2, 0.6), -1.0);
        // Eased off linearly over the last GOAL_EASE_RAD, zero at the goal.
        assert!((goal_push_factor(0.6 - GOAL_EASE_RAD / 2.0, 0.6) - 0.5).abs() < 1e-12);
        assert_eq!(goal_push_factor(0.6, 0.6), 0.0);
        // A negative goal pushes the other way.
        assert_eq!(goal_push_factor(0.0, -0.6), -1.0);
    }
}
