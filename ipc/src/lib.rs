//! Wire types and service names shared by the jointwatch producer, daemon and line controllers.
//!
//! This crate is deliberately small: it holds only what crosses a process boundary, so that an
//! integrator's line controller can depend on it (and iceoryx2) and nothing else.

/// Number of joints of the arms jointwatch diagnoses.
pub const JOINTS: usize = 6;
