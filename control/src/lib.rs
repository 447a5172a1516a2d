//! trocar control: robot model, controllers, simulator, FRI and the control daemon.
pub mod controller;
pub mod fri;
pub mod model;
