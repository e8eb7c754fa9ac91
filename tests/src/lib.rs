//! End-to-end tests across the workspace: `rigd serve` started in-process on ephemeral
//! ports, driven over HTTP and the robot line protocol as a user would.
//!
//! # Layout
//! - `tests/serve_http.rs`: capture over HTTP, follow the events, check the normal map
//!   against the saved ground truth and against least squares on the same capture; a
//!   queue overflow gets 429; a robot walks three poses; a restart keeps finished captures
//!   and reports the cut-off one failed.
