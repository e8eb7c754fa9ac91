//! The rig daemon: hardware backends, capture, solvers, storage, HTTP API
//!
//! # Layout
//! (being built)
