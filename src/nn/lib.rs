//! The paper's network: a one-hidden-layer sigmoid MLP, its input scaling, and its trainers.

pub mod fixed;
pub mod mlp;
pub mod scaling;
pub mod train;

pub use mlp::{Dims, Mlp};
pub use scaling::MinMax;
pub use train::{Samples, Split, StopReason, TrainOptions, TrainOutcome, TrainerKind};
