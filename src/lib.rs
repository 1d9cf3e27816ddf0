//! jointwatch: diagnoses which joint of a UR10 arm carries a constant angle offset, from the
//! measured end pose.
//!
//! The library holds everything the `jointwatch` binary runs: kinematics, trajectories, the
//! recorded-feed format, the paper's fault database, the networks and their trainers, the
//! metrics and the paper's studies.

// Numerical kernels (matrix blocks, joint loops) read more plainly with explicit indices.
#![allow(clippy::needless_range_loop)]

pub mod baseline;
pub mod bench;
pub mod calib;
pub mod child;
pub mod convert;
pub mod cpu;
pub mod daemon;
pub mod dataset;
pub mod diagnose;
pub mod emulated_dataset;
pub mod emulator;
pub mod engine;
pub mod features;
pub mod feed;
pub mod files;
pub mod fit;
pub mod fit_residual;
pub mod kin;
pub mod kpca;
pub mod metrics;
pub mod model_file;
pub mod nn;
pub mod paper;
pub mod parallel;
pub mod plot;
pub mod producer;
pub mod residual;
pub mod sensors;
pub mod study;
pub mod table;
pub mod traj;
