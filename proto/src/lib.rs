//! The wire protocol between host and LED controller: messages, framing, versions
//!
//! # Layout
//! (being built)
