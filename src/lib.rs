//! jointwatch: diagnoses which joint of a UR10 arm carries a constant angle offset, from the
//! measured end pose.
//!
//! The library holds everything the `jointwatch` binary runs, in layers from the bottom up
//! (each may use only the ones below it; `tests/it/layering.rs` checks it):
//!
//! | layer | what it holds |
//! |---|---|
//! | [`util`] | bounded file reads, the CSV table reader, the work pool, child processes |
//! | [`kin`], [`nn`] | UR10 kinematics and trajectories; the fixed-size MLP and its trainers |
//! | [`feed`] | the recorded feed format and its conversion to wire samples |
//! | [`detect`], [`rig`] | residuals, calibration, model, decision and the engine; the emulator, sensors and producer (neither uses the other) |
//! | [`daemon`] | the inference daemon: ports, reactor, watchdog, metrics |
//! | [`bridge`], [`record`] | the daemon's events and status out to an MQTT broker; a cell's samples, events and status into an MCAP recording |
//! | [`offline`] | datasets, training, the paper's tables, studies, `diagnose`, plots |
//! | [`bench`] | the cross-process benchmarks |
//!
//! The data path reads across them: a source in `rig` publishes wire samples (`jointwatch-ipc`),
//! the daemon hands each to the `detect` engine (window, features, network, decision), and the
//! engine's events go back out on the wire.

// Numerical kernels (matrix blocks, joint loops) read more plainly with explicit indices.
#![allow(clippy::needless_range_loop)]

pub mod util;

pub mod kin;
pub mod nn;

pub mod feed;

pub mod detect;
pub mod rig;

pub mod daemon;

pub mod bridge;
pub mod offline;
pub mod record;
#[cfg(feature = "zenoh")]
pub mod tunnel;

pub mod bench;
