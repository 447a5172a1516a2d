//! The last stage before the wire: every torque that leaves the daemon is finite, within the
//! URDF effort limits, rate-limited (≈ 1 Nm/ms, like libfranka) and blended on every hand-over.

use trocar_controllers::interface::Joints;

/// Limits the torque stage enforces.
#[derive(Clone, Copy, Debug)]
pub struct TorqueLimits {
    /// |τ_i| ≤ effort_i.
    pub effort: Joints,
    /// |Δτ_i| per tick.
    pub step: f64,
    /// Blend duration in ticks.
    pub blend_ticks: u32,
}

/// The last stage before the wire: NaN guard, hand-over blend, rate limit, clamp.
#[derive(Clone, Debug)]
pub struct TorqueShaper {
    pub limits: TorqueLimits,
    last: Joints,
    blend_from: Joints,
    blend_left: u32,
    /// The target's share of the last shaped torque (the blend's smoothstep; 1 when not blending).
    share: f64,
    /// Peak |τ| sent and peak |Δτ| per tick, for metrics.
    pub peak_abs: f64,
    pub peak_step: f64,
}

/// What the shaper did to one torque.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Shaped {
    pub clamped_joint: Option<usize>,
    pub rate_limited_joint: Option<usize>,
    pub non_finite: bool,
}

impl TorqueShaper {
    pub fn new(limits: TorqueLimits) -> Self {
        Self {
            limits,
            last: Joints::zeros(),
            blend_from: Joints::zeros(),
            blend_left: 0,
            share: 1.0,
            peak_abs: 0.0,
            peak_step: 0.0,
        }
    }

    /// Start a ramped hand-over from the torque last sent to whatever comes next.
    pub fn hand_over(&mut self) {
        self.blend_from = self.last;
        self.blend_left = self.limits.blend_ticks;
    }

    /// [`TorqueShaper::hand_over`] from `from` instead of the torque last sent: teleop entry
    /// blends from the torque that holds the arm (`entry_hold.rs`).
    pub fn hand_over_from(&mut self, from: Joints) {
        self.blend_from = from;
        self.blend_left = self.limits.blend_ticks;
    }

    pub fn blending(&self) -> bool {
        self.blend_left > 0
    }

    /// Not commanding (monitor mode, drives off): the KRC applies nothing of ours, so the next
    /// commanded torque ramps up from zero.
    pub fn idle(&mut self) {
        self.last = Joints::zeros();
        self.blend_left = 0;
    }

    pub fn last(&self) -> Joints {
        self.last
    }

    /// How far the last shaped torque has gone from the hand-over's start to its target
    /// (0 … 1, the blend's smoothstep; 1 when not blending).
    pub fn share(&self) -> f64 {
        self.share
    }

    /// Shape `target` into the torque to send. Never returns a non-finite or over-limit value.
    pub fn shape(&mut self, target: &Joints) -> (Joints, Shaped) {
        let mut info = Shaped::default();
        let mut tau = *target;
        if tau.iter().any(|x| !x.is_finite()) {
            info.non_finite = true;
            tau = Joints::zeros();
        }
        if self.blend_left > 0 {
            let alpha = 1.0 - f64::from(self.blend_left) / f64::from(self.limits.blend_ticks + 1);
            // Smoothstep: zero slope at both ends, so the blend itself adds no torque-rate kink.
            let s = alpha * alpha * (3.0 - 2.0 * alpha);
            tau = self.blend_from * (1.0 - s) + tau * s;
            self.blend_left -= 1;
            self.share = s;
        } else {
            self.share = 1.0;
        }
        for i in 0..7 {
            let step = tau[i] - self.last[i];
            if step.abs() > self.limits.step {
                tau[i] = self.last[i] + self.limits.step.copysign(step);
                info.rate_limited_joint.get_or_insert(i);
            }
            let e = self.limits.effort[i];
            if tau[i].abs() > e {
                tau[i] = tau[i].clamp(-e, e);
                info.clamped_joint.get_or_insert(i);
            }
            self.peak_step = self.peak_step.max((tau[i] - self.last[i]).abs());
            self.peak_abs = self.peak_abs.max(tau[i].abs());
        }
        self.last = tau;
        (tau, info)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shaper() -> TorqueShaper {
        TorqueShaper::new(TorqueLimits {
            effort: Joints::from_element(10.0),
            step: 1.0,
            blend_ticks: 100,
        })
    }

    #[test]
    fn shaper_never_emits_non_finite_over_limit_or_fast_torque() {
        let mut s = shaper();
        let mut prev = Joints::zeros();
        for k in 0..200 {
            let target = match k % 4 {
                0 => Joints::from_element(f64::NAN),
                1 => Joints::from_element(1e6),
                2 => Joints::from_element(-1e6),
                _ => Joints::from_element(f64::INFINITY),
            };
            let (tau, _) = s.shape(&target);
            assert!(tau.iter().all(|x| x.is_finite() && x.abs() <= 10.0));
            assert!((tau - prev).amax() <= 1.0 + 1e-12);
            prev = tau;
        }
    }

    #[test]
    fn hand_over_blends_without_a_jump() {
        let mut s = shaper();
        for _ in 0..20 {
            s.shape(&Joints::from_element(5.0));
        }
        s.hand_over();
        let (first, _) = s.shape(&Joints::from_element(-5.0));
        assert!((first[0] - 5.0).abs() < 0.01, "first blended torque {first}");
        // From another torque (the load at teleop entry): the blend starts there, within the
        // rate limit of the torque last sent.
        s.hand_over_from(Joints::from_element(-4.5));
        let (next, _) = s.shape(&Joints::from_element(-5.0));
        assert!(
            (next[0] - (first[0] - 1.0)).abs() < 1e-12,
            "rate-limited toward -4.5: {next}"
        );
        for _ in 0..9 {
            s.shape(&Joints::from_element(-5.0));
        }
        assert!(
            (s.last()[0] + 4.5).abs() < 0.05,
            "at the start of the blend: {}",
            s.last()
        );
    }
}
