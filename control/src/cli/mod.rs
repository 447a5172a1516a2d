//! Subcommands of `trocar-control`, one module each.
pub mod model;
