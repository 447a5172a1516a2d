//! The speed limit on X_d. Every operator (the scripted path, the AR path follower, a haptic
//! master) hands its desired tip through here, so a jump of a task path or a master — a
//! re-planned path, a master re-homed, a forged message that passed authentication — moves
//! the desired tip at no more than `operator.max_tip_speed_mps`, whatever the operator's own
//! interpolation would do (001 eq. 15 slews a 10 cm step at k₀·0.1 m = 2 m/s).

use nalgebra::Vector3;

/// How much this tick's X_d was limited.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Slewed {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    /// The speed the operator asked for (m/s), when it was above the limit.
    pub limited_from_mps: Option<f64>,
}

/// Limits the distance X_d moves per tick; restarted at the tip on every teleop entry.
#[derive(Clone, Copy, Debug)]
pub struct SlewLimiter {
    max_speed_mps: f64,
    last: Option<Vector3<f64>>,
}

impl SlewLimiter {
    pub fn new(max_speed_mps: f64) -> Self {
        Self {
            max_speed_mps,
            last: None,
        }
    }

    pub fn max_speed_mps(&self) -> f64 {
        self.max_speed_mps
    }

    /// Start from `position` (the tip at teleop entry, or wherever X_d is when it is not the
    /// operator's).
    pub fn restart(&mut self, position: Vector3<f64>) {
        self.last = Some(position);
    }

    /// The operator's `(position, velocity)` limited to `max_speed_mps` over `dt`.
    pub fn limit(&mut self, position: Vector3<f64>, velocity: Vector3<f64>, dt: f64) -> Slewed {
        let Some(last) = self.last else {
            self.last = Some(position);
            return Slewed {
                position,
                velocity,
                limited_from_mps: None,
            };
        };
        let step = position - last;
        let max_step = self.max_speed_mps * dt;
        let distance = step.norm();
        let out = if distance > max_step {
            let direction = step / distance;
            Slewed {
                position: last + direction * max_step,
                // Feed-forward along the limited motion, not the operator's.
                velocity: direction * self.max_speed_mps,
                limited_from_mps: Some(distance / dt),
            }
        } else {
            let speed = velocity.norm();
            Slewed {
                position,
                velocity: if speed > self.max_speed_mps {
                    velocity * (self.max_speed_mps / speed)
                } else {
                    velocity
                },
                limited_from_mps: None,
            }
        };
        self.last = Some(out.position);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_10_cm_jump_is_followed_at_the_limit_and_small_motion_passes_unchanged() {
        let dt = 1e-3;
        let mut s = SlewLimiter::new(0.1);
        s.restart(Vector3::zeros());
        // 1 cm/s: untouched.
        let a = s.limit(Vector3::new(1e-5, 0.0, 0.0), Vector3::new(0.01, 0.0, 0.0), dt);
        assert_eq!(a.position, Vector3::new(1e-5, 0.0, 0.0));
        assert_eq!(a.limited_from_mps, None);
        // A 10 cm jump: 0.1 mm per tick, reported at the speed asked for.
        let target = Vector3::new(0.1 + 1e-5, 0.0, 0.0);
        let mut ticks = 0;
        let mut p = a.position;
        while (target - p).norm() > 1e-12 {
            let o = s.limit(target, Vector3::zeros(), dt);
            assert!(
                (o.position - p).norm() <= 0.1 * dt + 1e-15,
                "moved {}",
                (o.position - p).norm()
            );
            assert!(o.velocity.norm() <= 0.1 + 1e-12);
            if ticks == 0 {
                assert!((o.limited_from_mps.unwrap() - 100.0).abs() < 1e-6);
            }
            p = o.position;
            ticks += 1;
            assert!(ticks < 2000, "never arrived");
        }
        // 0.1 m at 0.1 m/s: 1000 ticks (the last partial one unlimited).
        assert!((999..=1001).contains(&ticks), "{ticks} ticks");
    }
}
