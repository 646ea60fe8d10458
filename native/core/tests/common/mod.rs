//! Helpers shared by the integration tests (not a test of its own).

pub mod source;
