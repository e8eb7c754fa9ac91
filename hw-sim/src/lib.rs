//! The simulated world: renderer, simulated LED controller, camera and robot, synthetic data
//!
//! # Layout
//! (being built)
