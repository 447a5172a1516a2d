//! The synthetic camera following a simulated world (`[source.world]`).
//!
//! The simulator publishes the TRUE trocar as a `TrocarEstimate` on the iceoryx2 service
//! `<iox_prefix>/trocar_estimate` (always local shared memory). Each frame places the board
//! rigidly around the newest sample: with p the true trocar (base frame), o the configured
//! trocar offset in the board frame and R = R_base_board,
//! T_base_board = [R | p − R·o] (so T_base_board · o = p), and the camera sees
//! T_cam_board = T_base_cam⁻¹ · T_base_board with T_base_cam from `camera_pose`. A correct
//! pipeline therefore recovers p. The board only translates: breathing in the simulator moves
//! the whole patient surface, the board does not tilt with it.

use std::time::{Duration, Instant};

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use trocar_shared::config::Iceoryx2Config;
use trocar_shared::field_error::fail;
use trocar_shared::{FieldError, Subscriber, Transport, TransportKind, TrocarEstimate};

use crate::source::SourceError;
use crate::trocar::FrameChain;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldConfig {
    /// iceoryx2 service prefix of the simulator (not the vision service's own prefix).
    pub iox_prefix: String,
    /// R_base_board (x, y, z, w). Default 180° about x: the board lies face-up on the
    /// patient, board +z (into the board) = base −z.
    pub board_rotation_xyzw: [f64; 4],
    /// How long opening the source waits for the first world sample, s.
    pub wait_s: f64,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            iox_prefix: "trocar-world".into(),
            board_rotation_xyzw: [1.0, 0.0, 0.0, 0.0],
            wait_s: 10.0,
        }
    }
}

impl WorldConfig {
    /// Checks ranges; the error names the field (`source.world.<key>`).
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.iox_prefix.is_empty() {
            return fail("source.world.iox_prefix", "must not be empty");
        }
        self.board_rotation()?;
        if !(self.wait_s > 0.0 && self.wait_s.is_finite()) {
            return fail("source.world.wait_s", format!("must be > 0 (got {})", self.wait_s));
        }
        Ok(())
    }

    pub fn board_rotation(&self) -> Result<UnitQuaternion<f64>, FieldError> {
        crate::config::unit_quaternion(self.board_rotation_xyzw, "source.world.board_rotation_xyzw")
    }

    /// The service the simulator publishes the true trocar on.
    pub fn service_name(&self) -> String {
        format!(
            "{}/{}",
            self.iox_prefix,
            trocar_shared::MessageKind::TrocarEstimate.name()
        )
    }

    /// The world must not be the vision service's own output, or it would chase itself.
    pub fn check_distinct_from(&self, transport: &trocar_shared::Config) -> Result<(), FieldError> {
        if transport.transport == TransportKind::Iceoryx2 && transport.iceoryx2.service_prefix == self.iox_prefix {
            return fail(
                "source.world.iox_prefix",
                format!(
                    "must differ from the transport's iceoryx2.service_prefix (`{}`), \
                 or vision would read its own estimates as the world",
                    self.iox_prefix
                ),
            );
        }
        Ok(())
    }
}

/// T_base_board = [R | p − R·o]: the board pose that puts board point `o` at `p`.
pub fn board_in_base(
    r_base_board: &UnitQuaternion<f64>,
    p_base: &Point3<f64>,
    o_board: &Point3<f64>,
) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(p_base.coords - r_base_board * o_board.coords),
        *r_base_board,
    )
}

/// One frame's world state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldSample {
    /// `CLOCK_MONOTONIC` when the sample was read (the frame's capture time).
    pub read_ns: u64,
    /// The true trocar, base frame.
    pub trocar_base: Point3<f64>,
    /// The board pose the camera sees.
    pub t_cam_board: Isometry3<f64>,
}

/// The subscription to the simulator's true trocar.
pub struct World {
    subscriber: Subscriber<TrocarEstimate>,
    _transport: Transport,
    service: String,
    r_base_board: UnitQuaternion<f64>,
    chain: FrameChain,
}

impl World {
    /// Subscribes and waits up to `wait_s` for the first sample.
    pub fn connect(cfg: &WorldConfig, chain: FrameChain) -> Result<Self, SourceError> {
        let service = cfg.service_name();
        let r_base_board = cfg.board_rotation().map_err(|e| SourceError::World(e.to_string()))?;
        let tcfg = trocar_shared::Config {
            transport: TransportKind::Iceoryx2,
            iceoryx2: Iceoryx2Config {
                service_prefix: cfg.iox_prefix.clone(),
            },
            ..trocar_shared::Config::default()
        };
        let setup = |e: trocar_shared::TransportError| SourceError::World(format!("iceoryx2 service `{service}`: {e}"));
        let transport = Transport::new(&tcfg).map_err(setup)?;
        let subscriber = transport.subscriber::<TrocarEstimate>().map_err(setup)?;
        let mut world = World {
            subscriber,
            _transport: transport,
            service,
            r_base_board,
            chain,
        };
        let deadline = Instant::now() + Duration::from_secs_f64(cfg.wait_s);
        while world.receive()?.is_none() {
            if Instant::now() >= deadline {
                return Err(SourceError::World(format!(
                    "no sample on iceoryx2 service `{}` within {} s (is the simulator running?)",
                    world.service, cfg.wait_s
                )));
            }
            // Waiting for another process to start, not a hot loop.
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(world)
    }

    /// Takes what arrived and returns the newest sample so far, if any.
    fn receive(&mut self) -> Result<Option<TrocarEstimate>, SourceError> {
        self.subscriber
            .receive()
            .map_err(|e| SourceError::World(format!("iceoryx2 service `{}`: {e}", self.service)))?;
        Ok(self.subscriber.latest().get().copied())
    }

    /// The newest world state. If the simulator stopped publishing, its last sample stands
    /// (a patient that stopped moving).
    pub fn sample(&mut self) -> Result<WorldSample, SourceError> {
        let msg = self
            .receive()?
            .ok_or_else(|| SourceError::World(format!("no sample on iceoryx2 service `{}`", self.service)))?;
        let read_ns = trocar_shared::clock::monotonic_ns();
        let trocar_base = Point3::from(msg.position_m);
        let t_base_board = board_in_base(&self.r_base_board, &trocar_base, &self.chain.trocar_in_board);
        Ok(WorldSample {
            read_ns,
            trocar_base,
            t_cam_board: self.chain.t_base_cam.inverse() * t_base_board,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn board_pose_puts_the_trocar_at_p_and_the_chain_recovers_it() {
        let r = WorldConfig::default().board_rotation().unwrap();
        let (p, o) = (Point3::new(0.55, 0.05, 0.1), Point3::new(0.087, 0.286, 0.0));
        let t_base_board = board_in_base(&r, &p, &o);
        assert!((t_base_board * o - p).norm() < 1e-12);
        // Face-up board: its +z (into the board) points down in the base frame.
        assert!((t_base_board.rotation * nalgebra::Vector3::z() + nalgebra::Vector3::z()).norm() < 1e-12);
        let t_base_cam = Isometry3::from_parts(Translation3::new(0.6, 0.2, 0.6), r);
        let chain = FrameChain::new(t_base_cam, o);
        let t_cam_board = t_base_cam.inverse() * t_base_board;
        assert!((chain.trocar_in_base(&t_cam_board) - p).norm() < 1e-12);
    }

    #[test]
    fn validation_names_the_field() {
        let bad = |w: WorldConfig| w.validate().unwrap_err().to_string();
        let e = bad(WorldConfig {
            wait_s: 0.0,
            ..WorldConfig::default()
        });
        assert!(e.contains("source.world.wait_s: must be > 0"), "{e}");
        let e = bad(WorldConfig {
            board_rotation_xyzw: [1.0, 1.0, 0.0, 0.0],
            ..WorldConfig::default()
        });
        assert!(
            e.contains("source.world.board_rotation_xyzw: must be a unit quaternion"),
            "{e}"
        );
        let e = WorldConfig {
            iox_prefix: "trocar".into(),
            ..WorldConfig::default()
        }
        .check_distinct_from(&trocar_shared::Config::default())
        .unwrap_err();
        assert_eq!(e.field, "source.world.iox_prefix");
        assert!(
            e.rule
                .contains("must differ from the transport's iceoryx2.service_prefix"),
            "{e}"
        );
    }
}
