//! Kinematics of the arm: the DH model as data, forward and inverse kinematics, the geometric
//! Jacobian, the gravity torques its links and payload put on each joint, the rotation
//! conventions they are reported in, and the joint-space trajectories the arm is driven along.

pub mod convention;
pub mod fk;
pub mod gravity;
pub mod ik;
pub mod jacobian;
pub mod model;
pub mod rotation;
pub mod traj;
pub mod trig;

/// A rigid transform in mm with its rotation as a matrix: what FK returns and IK takes.
pub type Pose = nalgebra::IsometryMatrix3<f64>;

/// Joint angles of a six-axis arm in degrees, in a model's own joint convention.
pub type Joints = [f64; 6];

pub use convention::{JointConvention, ToUr};
pub use fk::{Chain, ChainFrames};
pub use gravity::{LinkMasses, Payload};
pub use ik::{IkError, IkSolutions};
pub use model::{DhJoint, FrameSpec, ModelError, RobotModel};
pub use rotation::EulerPaper;
