//! jointwatch: diagnoses which joint of a UR10 arm carries a constant angle offset, from the
//! measured end pose.
//!
//! The library holds everything the `jointwatch` binary runs: kinematics, trajectories, the
//! recorded-feed format, the paper's fault database, the networks and their trainers, the
//! metrics and the paper's studies.

pub mod kin;
