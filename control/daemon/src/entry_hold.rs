//! Bumpless teleop entry. Before teleop (monitor, hands-on) the daemon commands τ = 0 and the
//! KRC's gravity compensation carries the arm. What that model misses — an instrument heavier
//! than the tool data, heavier links, the abdominal wall leaning on the shaft — is held by joint
//! stiction. The teleop controller starts without knowing it (its compensator starts at zero),
//! so the first motion breaks the stiction and the arm sags until the compensator has learned
//! the load: in the demo 2–3.5 mm at the tip within 0.2 s, which drags the wall and is the
//! largest error of the trocar the daemon uses in a whole run (docs/controllers.md, "Teleop
//! entry").
//!
//! The KRC measures that load: its external-torque estimate τ̂_ext (`RobotState::
//! tau_ext_estimate`, the torque the environment and the model error apply) is, with the arm at
//! rest, exactly the torque stiction is holding. At teleop entry the daemon adds −τ̂_ext
//! (low-passed, and bounded per joint) to the controller's torque and fades it out with a time
//! constant, so the controller's compensator takes the load over gradually instead of all at
//! once; and the torque shaper's hand-over blend starts from it, not from the zero the daemon
//! sent in monitor mode (a blend from zero drops the arm for the blend's 0.3 s). Allocation-
//! free; one instance in the tick.

use trocar_controllers::interface::Joints;

/// Cut-off of the τ̂_ext low-pass (Hz): averages the sensor noise over ≈ 0.1 s.
const CUTOFF_HZ: f64 = 2.0;

/// The load carried at teleop entry and its fade.
#[derive(Clone, Copy, Debug)]
pub struct EntryHold {
    /// Fade time constant (s); 0 = off.
    time_constant_s: f64,
    /// Bound of the held torque per joint (Nm).
    max_nm: f64,
    /// Low-pass coefficient per tick.
    alpha: f64,
    /// τ̂_ext low-passed over the ticks before entry.
    filtered: Joints,
    /// −τ̂_ext at entry, bounded.
    held: Joints,
    /// Entry time (s), when holding.
    since_s: Option<f64>,
}

impl EntryHold {
    /// `time_constant_s` 0 disables it.
    pub fn new(time_constant_s: f64, max_nm: f64, dt: f64) -> Self {
        Self {
            time_constant_s,
            max_nm,
            alpha: 1.0 - (-2.0 * std::f64::consts::PI * CUTOFF_HZ * dt).exp(),
            filtered: Joints::zeros(),
            held: Joints::zeros(),
            since_s: None,
        }
    }

    /// Every tick with a measurement outside teleop: follow τ̂_ext (non-finite samples skipped).
    pub fn observe(&mut self, tau_ext_estimate: &Joints) {
        if tau_ext_estimate.iter().all(|x| x.is_finite()) {
            self.filtered += (tau_ext_estimate - self.filtered) * self.alpha;
        }
    }

    /// Teleop entry at `now_s`: hold the load the arm has now. False when off.
    pub fn start(&mut self, now_s: f64) -> bool {
        if self.time_constant_s <= 0.0 {
            return false;
        }
        let max = self.max_nm;
        self.held = self.filtered.map(|t| (-t).clamp(-max, max));
        self.since_s = Some(now_s);
        true
    }

    /// Teleop left (or a fault): nothing held.
    pub fn stop(&mut self) {
        self.since_s = None;
    }

    /// The torque to add at `now_s`: −τ̂_ext(entry) · exp(−(t − t_entry)/T), zero when not
    /// holding.
    pub fn torque(&self, now_s: f64) -> Joints {
        match self.since_s {
            Some(since) => self.held * (-(now_s - since).max(0.0) / self.time_constant_s).exp(),
            None => Joints::zeros(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holds_the_load_at_entry_and_fades_it_out() {
        let dt = 1e-3;
        let mut h = EntryHold::new(1.0, 5.0, dt);
        let load = Joints::from([1.0, -2.0, 0.5, 8.0, 0.0, 0.0, 0.0]);
        for _ in 0..2000 {
            h.observe(&load);
        }
        h.observe(&Joints::repeat(f64::NAN));
        assert_eq!(h.torque(0.0), Joints::zeros(), "nothing before entry");
        assert!(h.start(3.0));
        let at_entry = h.torque(3.0);
        // Cancels the load, bounded per joint (joint 4's 8 Nm at 5).
        let expected = Joints::from([-1.0, 2.0, -0.5, -5.0, 0.0, 0.0, 0.0]);
        assert!((at_entry - expected).norm() < 1e-6, "{at_entry:?}");
        assert!(
            (h.torque(4.0) - expected * (-1.0f64).exp()).norm() < 1e-6,
            "one time constant"
        );
        h.stop();
        assert_eq!(h.torque(4.0), Joints::zeros());
        let mut off = EntryHold::new(0.0, 5.0, dt);
        off.observe(&load);
        assert!(!off.start(0.0));
        assert_eq!(off.torque(0.0), Joints::zeros(), "time constant 0: off");
    }
}
