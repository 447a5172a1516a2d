//! trocar control: robot model, controllers, simulator, FRI and the control daemon.
pub mod cli;
pub mod controller;
pub mod daemon;
pub mod fri;
pub mod model;
pub mod pipeline;
pub mod registration;
pub mod reproduce;
pub mod sim;
