//! Kinematic calibration: what commissioning learns about a cell from a healthy recording.
//! The arm's own DH deltas, the camera-to-base and tool registration and the delay between
//! the pose and the joint streams, each with its standard error, identified on the parameter
//! set the recording can determine (dependent combinations found from the identification
//! Jacobian's spectrum, not from a hand list); and the UR controller's own calibration file
//! read into a model, as a starting point and a check.
//!
//! Written here rather than taken from a crate: no Rust crate identifies serial-arm kinematics.
//! The Jacobian is checked against finite differences and the whole fit against emulated arms
//! whose true parameters are known.

pub mod fit;
pub mod ident;
pub mod params;
pub(crate) mod spectrum;
pub mod track;
pub mod ur_calibration;

pub use fit::{Estimate, FitError, FitOptions, Fitted, Observation, fit};
pub use params::{Param, Scope};
pub use track::JointTrack;
