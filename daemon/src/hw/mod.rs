//! Hardware backends behind small traits. Nothing outside this module knows which LED
//! controller or camera is attached.
//!
//! # Layout
//! - [`camera`]: the [`camera::Camera`] trait and its backends.
//! - [`lights`]: the [`lights::LightController`] trait and the serial LED-controller backend.

pub mod camera;
pub mod lights;
