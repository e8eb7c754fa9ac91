//! End-to-end tests across the workspace
//!
//! # Layout
//! (being built)
