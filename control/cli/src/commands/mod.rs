//! One module per `trocar-control` subcommand that lives in this crate (`daemon` and `ctl` are
//! the daemon crate's own, shared with the `trocar-daemon` binary).
pub mod fri_attack;
pub mod model;
pub mod reproduce;
pub mod sim;
pub mod sim_robot;
pub mod sweep;
