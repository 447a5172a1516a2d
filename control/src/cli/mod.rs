//! Subcommands of `trocar-control`, one module each.
pub mod ctl;
pub mod daemon;
pub mod demo;
pub mod model;
pub mod reproduce;
pub mod sim;
pub mod sim_robot;
