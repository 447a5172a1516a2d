//! The simulator: without hardware it *is* the robot, the patient and the people around it
//! (docs/simulator.md).
//!
//! | file | concept |
//! |---|---|
//! | `interface` | what a controller sees and returns: [`Controller`], [`RobotState`], [`ControlInputs`]; the default [`JointPdGravity`] |
//! | `plant` | the true LWR4+ + tool dynamics, friction, saturation, end stops; the semi-implicit integrator |
//! | `krc` | KRC emulation: gravity (and Coriolis) compensation from its own model, encoder, torque sensor, τ̂_ext |
//! | `wall` | abdominal wall + trocar mass-spring-damper (000 eq. 4), shaft crossing point, F_e, RCM error |
//! | `breathing` | the trocar's moving rest position: sine (000), Lujan, harmonics |
//! | `tissue` | optional tissue plane at the tip |
//! | `nurse` | hand force on the elbow: ramp / hold / release, fixed or swivel direction |
//! | `teleoperator` | scripted master paths (000, 002), master→slave mapping and 001 eq. 15 |
//! | `scenario` | TOML scenario files and their validation |
//! | `world` | one control cycle of everything above, allocation-free |
//! | `metrics` | RMSE / max / p95, safety events, metrics.json, timeseries.csv |
//! | `plots` | errors.png, path.png, swivel.png |
//! | `runner` | [`run_scenario`], [`write_run`] |
//! | `sweep` | robustness sweep: divergence rule, randomised situations, run summaries, distributions |

pub mod breathing;
pub mod fri_emulator;
pub mod krc;
pub mod metrics;
pub mod nurse;
pub mod plant;
pub mod runner;
pub mod scenario;
pub mod sweep;
pub mod teleoperator;
pub mod tissue;
pub mod trocar_estimate;
pub mod wall;
pub mod world;

pub use metrics::Metrics;
pub use runner::{build_controller, run_scenario, run_with_controller, write_run, RunOptions, RunOutput, SimError};
pub use scenario::Scenario;
pub use trocar_controllers::interface::{
    ControlInputs, Controller, JointPdGravity, Joints, RobotState, SwivelBand, TrocarMotion,
};
pub use world::{Truth, World};
