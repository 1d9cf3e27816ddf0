//! Wire types, service names and QoS shared by the jointwatch producer, daemon and line
//! controllers, over iceoryx2 shared memory.
//!
//! This crate holds only what crosses a process boundary, so that an integrator's line
//! controller depends on it and iceoryx2 and nothing else (see `examples/line_controller.rs`).
//! Every process of a cell must be built against the same iceoryx2 version (`=0.10.0`) and
//! open services through [`services`], which fixes their names and QoS.

#![deny(missing_docs)]

pub mod domain;
pub mod error;
pub mod heartbeat;
pub mod management;
pub mod outputs;
pub mod ownership;
#[cfg(feature = "serde")]
pub mod record;
pub mod services;
pub mod settings;
pub mod signal;
pub mod time;
#[cfg(feature = "serde")]
pub mod watch_line;
pub mod wire;

pub use domain::{DomainConfig, RobotName};
pub use error::IpcError;
pub use wire::{
    EventKind, FaultEvent, PoseSample, SessionControl, SessionKind, Status, Verdict, flags,
};

/// Number of joints of the arms jointwatch diagnoses.
pub const JOINTS: usize = 6;
