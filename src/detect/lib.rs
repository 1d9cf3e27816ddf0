//! Detection: from a wire sample to a fault decision. The pose residual against the cell's
//! model and its per-joint GLRT ([`residual`]), the commissioning that gives the cell's own
//! model ([`calib`], [`baseline`], [`commission`]), the network's inputs ([`features`]), the model file and the
//! shipped models ([`model_file`], [`registry`]), the classes a diagnosis names ([`class`]), the decision rule and
//! its scores ([`score`]), the tracked slow change saved across restarts ([`tracked_file`]),
//! and the per-robot engine that runs all of it on each sample without allocating
//! ([`engine`]).
//!
//! Uses `kin`, `nn`, `feed` and `util`; never the rig, the daemon or the offline tools.

pub mod baseline;
pub mod calib;
pub mod class;
pub mod commission;
pub mod commission_report;
pub mod engine;
pub mod features;
pub mod model_file;
pub mod registry;
pub mod residual;
pub mod score;
pub mod tracked_file;
