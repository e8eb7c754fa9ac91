//! The simulated world: scene renderer, simulated LED controller, camera and robot, and the
//! synthetic dataset generator.
//!
//! # Layout
//! - [`leds`]: [`leds::LedPanel`], which LEDs are lit now (controller -> camera).
//! - [`controller`]: [`controller::SimController`], the firmware core behind a pty.
//! - (being built: renderer, controller, camera, robot, dataset)

pub mod controller;
pub mod leds;
