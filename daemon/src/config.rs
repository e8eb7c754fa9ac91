//! The daemon's configuration. (being built)
