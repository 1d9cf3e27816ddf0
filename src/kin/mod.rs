//! Kinematics of the arm: the DH model as data, forward and inverse kinematics, the geometric
//! Jacobian, and the rotation conventions they are reported in.

pub mod convention;
pub mod fk;
pub mod ik;
pub mod jacobian;
pub mod model;
pub mod rotation;
pub mod trig;

/// A rigid transform in mm with its rotation as a matrix: what FK returns and IK takes.
pub type Pose = nalgebra::IsometryMatrix3<f64>;

pub use convention::{JointConvention, ToUr};
pub use fk::{Chain, ChainFrames};
pub use ik::{IkError, IkSolutions};
pub use model::{DhJoint, FrameSpec, Joints, ModelError, RobotModel};
pub use rotation::EulerPaper;
