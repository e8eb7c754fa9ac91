//! Hardware backends behind small traits. Nothing outside this module knows which LED
//! controller or camera is attached.
//!
//! # Layout
//! - [`camera`]: the [`camera::Camera`] trait and its backends: the simulated camera, GenICam
//!   through aravis (feature `aravis`, with aravis's fake GigE camera for `aravis-sim`), UVC
//!   through V4L2 (feature `v4l2`).
//! - [`leds`]: the [`leds::LedController`] trait and its backends: the LED controller
//!   board on USB serial, and LEDs on Raspberry Pi GPIO pins (rppal with feature `gpio`).
//! - [`sim_faults`]: faults the simulated rig injects by itself (`[sim_faults]`), for soaks.

pub mod camera;
pub mod leds;
pub mod sim_faults;
