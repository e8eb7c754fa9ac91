//! The LED controller's logic, independent of any board
//!
//! # Layout
//! (being built)
