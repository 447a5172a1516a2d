//! The stop's hand-over to the KRC. Stopping ramps the daemon's torque to zero (`safety.blend_s`)
//! while the KRC is still in command mode, and what the KRC's gravity model misses (an
//! instrument heavier than the tool data, heavier links, the wall on the shaft) was until then
//! held by the controller: without a hand-over the arm sags during the ramp (7.2–8.3 mm at the
//! tip in 0.3 s on the demo's plant, docs/safety.md F7) and goes on sagging after it.
//!
//! FRI's torque recipe already carries a joint-impedance set point and stiffness (0 while the
//! daemon commands): the KRC applies `k (jntPos − q) − D q̇` with its normalised damping on top of
//! `addJntTrq`. At the stop the daemon raises the stiffness in step with the torque's ramp —
//! stiffness × share, torque × (1 − share) — so the KRC's own joint impedance takes the arm over
//! without a step, and keeps holding it after the daemon stops answering (the KRC repeats the last
//! command, then holds in monitor mode). The set point is the configuration the arm has, offset by
//! the torque being handed over divided by the final stiffness (bounded per joint): at the stop's
//! configuration the spring then pushes with exactly that torque, so the sum of the two stays what
//! held the arm and it does not sag by torque / stiffness (1.5 mm at the tip on the demo's plant
//! at 1 000 Nm/rad without the offset).
//! Allocation-free; one instance in the tick.

use trocar_controllers::interface::Joints;
use trocar_fri::remote::JointHold;

/// The joint-impedance hold the stop hands the arm to.
#[derive(Clone, Copy, Debug)]
pub struct StopHold {
    /// Stiffness at the end of the ramp (Nm/rad); 0 = off (the ramp to zero alone).
    stiffness_nm_rad: f64,
    /// Bound of the torque carried into the set point, per joint (Nm).
    max_nm: f64,
    /// The configuration held, from the stop's first cycle.
    position: Option<Joints>,
}

impl StopHold {
    /// `stiffness_nm_rad` 0 disables it; `max_nm` bounds the torque carried over per joint.
    pub fn new(stiffness_nm_rad: f64, max_nm: f64) -> Self {
        Self {
            stiffness_nm_rad,
            max_nm,
            position: None,
        }
    }

    /// The stop starts with the arm at `q` and `tau` (the torque about to ramp to zero) holding
    /// it: set the point the spring pulls toward so that, at `q`, it carries `tau` (bounded).
    /// Not when off or either is not finite.
    pub fn start(&mut self, q: &Joints, tau: &Joints) {
        let finite = q.iter().chain(tau.iter()).all(|x| x.is_finite());
        if self.stiffness_nm_rad > 0.0 && finite {
            let max = self.max_nm;
            self.position = Some(q + tau.map(|t| t.clamp(-max, max)) / self.stiffness_nm_rad);
        }
    }

    /// The hold to send with a torque that has gone `share` (0 … 1) of its way to zero.
    pub fn at(&self, share: f64) -> Option<JointHold> {
        let position = self.position?;
        let k = self.stiffness_nm_rad * share.clamp(0.0, 1.0);
        Some(JointHold {
            position: position.into(),
            stiffness: [k; 7],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holds_where_the_stop_began_with_the_stiffness_rising_as_the_torque_falls() {
        let q = Joints::from([0.1, 0.5, 0.0, -1.2, 0.0, 0.6, 0.2]);
        let tau = Joints::from([2.0, -3.0, 0.0, 1.0, 0.0, 0.0, 40.0]);
        let mut h = StopHold::new(1000.0, 5.0);
        assert_eq!(h.at(0.5), None, "nothing before the stop");
        h.start(&q, &tau);
        let half = h.at(0.5).unwrap();
        // At q the full spring carries the torque handed over (joint 7's 40 Nm bounded to 5).
        let carried = (Joints::from(half.position) - q) * 1000.0;
        let expected = Joints::from([2.0, -3.0, 0.0, 1.0, 0.0, 0.0, 5.0]);
        assert!((carried - expected).amax() < 1e-9, "{carried}");
        assert_eq!(half.stiffness, [500.0; 7]);
        assert_eq!(h.at(0.0).unwrap().stiffness, [0.0; 7], "bumpless at the start");
        assert_eq!(
            h.at(1.5).unwrap().stiffness,
            [1000.0; 7],
            "never above the configured value"
        );
    }

    #[test]
    fn off_or_with_a_non_finite_configuration_it_holds_nothing() {
        let mut off = StopHold::new(0.0, 5.0);
        off.start(&Joints::zeros(), &Joints::zeros());
        assert_eq!(off.at(1.0), None);
        let mut nan = StopHold::new(1000.0, 5.0);
        nan.start(&Joints::repeat(f64::NAN), &Joints::zeros());
        assert_eq!(nan.at(1.0), None);
        nan.start(&Joints::zeros(), &Joints::repeat(f64::NAN));
        assert_eq!(nan.at(1.0), None);
    }
}
