//! The simulated world: scene renderer, simulated LED controller, camera and robot, and the
//! synthetic dataset generator.
//!
//! # Layout
//! - [`leds`]: [`leds::LedPanel`], which LEDs are lit now (controller -> camera).
//! - [`controller`]: [`controller::SimController`], the firmware core behind a pty.
//! - [`robot`]: [`robot::SimRobot`], a robot arm that walks poses over the rig's TCP line
//!   protocol.
//! - (being built: renderer, camera, dataset)

pub mod controller;
pub mod leds;
pub mod robot;
