//! The abdominal wall and the trocar (000 eq. 4: `M_P P̈ + H_P Ṗ + G_P(P) = F_e`).
//!
//! The trocar is a point mass `m_t` at P, held to its (breathing) rest position `r(t)` by the
//! tissue spring-damper `K_t, D_t`, and pushed by the tool shaft through a stiff contact
//! spring-damper `K_w, D_w`. The shaft is the segment flange → tool tip. Its **crossing point**
//! `c` is the point of the shaft closest to P (clamped to the segment); with `û` the shaft
//! direction and `Π = I − ûûᵀ`:
//!
//! `F_e = −K_w Π (c − P) − D_w Π (ċ − Ṗ)` on the tool at `c` (points from the shaft toward the
//! trocar), and `−F_e` on the trocar, so
//! `m_t P̈ = −K_t (P − r) − D_t (Ṗ − ṙ) − F_e`.
//!
//! `ċ = J_c(q) q̇` is the velocity of the tool's material point at `c`. The robot takes `F_e`
//! through `J_cᵀ` with its damping `D_w J_cᵀ Π J_c` implicit (see `plant`); the trocar's own
//! 3-D linear dynamics are integrated by implicit Euler (unconditionally stable), with the shaft
//! held at its sub-step start.
//!
//! If the closest point is the tip (P beyond the tip: the tool has been pulled out of the
//! trocar) there is no contact and no force.

use super::plant::JointLoad;
use nalgebra::{Matrix3, Vector3};
use trocar_model::{Data, Model};

/// Scenario `[wall]` (SI units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallConfig {
    /// Shaft–trocar contact stiffness and damping, perpendicular to the shaft (N/m, N·s/m).
    pub contact_stiffness: f64,
    pub contact_damping: f64,
    /// Trocar (abdominal-wall) mass and its spring-damper to the rest position (kg, N/m, N·s/m).
    pub trocar_mass: f64,
    pub tissue_stiffness: f64,
    pub tissue_damping: f64,
}

impl Default for WallConfig {
    fn default() -> Self {
        Self {
            contact_stiffness: 2000.0,
            contact_damping: 20.0,
            trocar_mass: 0.2,
            tissue_stiffness: 500.0,
            tissue_damping: 10.0,
        }
    }
}

/// The shaft–trocar geometry and force of one sub-step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallContact {
    /// Crossing point on the shaft (base frame).
    pub point: Vector3<f64>,
    /// Unit shaft direction flange → tip.
    pub axis: Vector3<f64>,
    /// Distance of the crossing point from the flange along the shaft (m).
    pub along: f64,
    /// Velocity of the tool's material point at the crossing point (m/s).
    pub point_velocity: Vector3<f64>,
    /// Force of the wall on the tool, F_e (N).
    pub force: Vector3<f64>,
    /// RCM error d (001 eq. 26 / 000 eq. 25): distance from the trocar to the shaft *line* (m).
    pub rcm_error: f64,
    /// The trocar lies beyond the tip or behind the flange: no contact.
    pub out_of_trocar: bool,
}

impl WallContact {
    fn none() -> Self {
        Self {
            point: Vector3::zeros(),
            axis: Vector3::z(),
            along: 0.0,
            point_velocity: Vector3::zeros(),
            force: Vector3::zeros(),
            rcm_error: 0.0,
            out_of_trocar: false,
        }
    }
}

/// The shaft line flange → tip and the point of the segment closest to `p`:
/// `(closest point, unit axis, distance from the flange, clamped?)`.
pub fn shaft_closest_point(
    flange: &Vector3<f64>,
    tip: &Vector3<f64>,
    p: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>, f64, bool) {
    let d = tip - flange;
    let length = d.norm();
    let axis = d / length;
    let s = axis.dot(&(p - flange));
    let clamped = !(0.0..=length).contains(&s);
    let s = s.clamp(0.0, length);
    (flange + axis * s, axis, s, clamped)
}

/// RCM error d = ‖(P − X) × û‖ (001 eq. 26), shared with the controllers.
pub use trocar_controllers::rcm::rcm_error_along as rcm_error;

#[derive(Clone, Copy, Debug)]
pub struct Wall {
    pub config: WallConfig,
    /// Trocar position and velocity (true state).
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    /// Rest position and its velocity (from the breathing model).
    pub rest: Vector3<f64>,
    pub rest_velocity: Vector3<f64>,
    /// Contact of the last sub-step.
    pub contact: WallContact,
}

impl Wall {
    /// A trocar at rest at `position`.
    pub fn new(config: WallConfig, position: Vector3<f64>) -> Self {
        Self {
            config,
            position,
            velocity: Vector3::zeros(),
            rest: position,
            rest_velocity: Vector3::zeros(),
            contact: WallContact::none(),
        }
    }

    pub fn set_rest(&mut self, rest: Vector3<f64>, rest_velocity: Vector3<f64>) {
        self.rest = rest;
        self.rest_velocity = rest_velocity;
    }

    /// Shaft contact at the current robot state (`data` holds valid kinematics); adds `F_e` and
    /// its damping to `load` and stores the contact.
    pub fn apply(
        &mut self,
        model: &Model<7>,
        data: &Data<7>,
        qd: &nalgebra::SVector<f64, 7>,
        flange: trocar_model::FrameId,
        tool_body: usize,
        load: &mut JointLoad,
    ) -> WallContact {
        let a = model.frame_position(data, flange);
        let b = model.tip_placement(data).trans;
        let (c, axis, along, clamped) = shaft_closest_point(&a, &b, &self.position);
        let jac = model.point_position_jacobian(data, Some(tool_body), &c);
        let cd = jac * qd;
        let mut contact = WallContact {
            point: c,
            axis,
            along,
            point_velocity: cd,
            force: Vector3::zeros(),
            rcm_error: rcm_error(&self.position, &b, &axis),
            out_of_trocar: clamped,
        };
        if !clamped {
            let proj = Matrix3::identity() - axis * axis.transpose();
            let k = self.config.contact_stiffness;
            let d = self.config.contact_damping;
            contact.force = -(proj * (c - self.position)) * k - proj * (cd - self.velocity) * d;
            load.add_point_force(&jac, &contact.force, Some(&(proj * d)));
        }
        self.contact = contact;
        contact
    }

    /// Advance the trocar by `h` (implicit Euler of its linear dynamics, with the shaft of the
    /// last [`Wall::apply`] held fixed).
    pub fn integrate(&mut self, h: f64) {
        let cfg = &self.config;
        let c = &self.contact;
        let (k_eff, d_eff, force) = if c.out_of_trocar {
            (
                Matrix3::identity() * cfg.tissue_stiffness,
                Matrix3::identity() * cfg.tissue_damping,
                Vector3::zeros(),
            )
        } else {
            let proj = Matrix3::identity() - c.axis * c.axis.transpose();
            (
                Matrix3::identity() * cfg.tissue_stiffness + proj * cfg.contact_stiffness,
                Matrix3::identity() * cfg.tissue_damping + proj * cfg.contact_damping,
                -c.force,
            )
        };
        let f0 = -(self.position - self.rest) * cfg.tissue_stiffness
            - (self.velocity - self.rest_velocity) * cfg.tissue_damping
            + force;
        // (m + h D + h² K) Δv = h (f0 − h K v0)
        let a = Matrix3::identity() * cfg.trocar_mass + d_eff * h + k_eff * (h * h);
        let rhs = (f0 - k_eff * self.velocity * h) * h;
        let dv = a.cholesky().map(|ch| ch.solve(&rhs)).unwrap_or_else(Vector3::zeros);
        self.velocity += dv;
        self.position += self.velocity * h;
    }
}
