//! The simulated world: scene renderer, simulated LED controller, camera and robot, and the
//! synthetic dataset generator.
//!
//! # Layout
//! - [`leds`]: [`leds::LedPanel`], which LEDs are lit now (controller -> camera).
//! - [`render`]: the renderer (shapes, BRDFs, lights, shadows, sensor).
//! - [`dataset`]: `rig-sim dataset`, training shards for the network.

pub mod dataset;
pub mod leds;
pub mod render;
