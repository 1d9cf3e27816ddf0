//! Sensors of the paper's rig: the WT61CL serial protocol, and emulations of the optical
//! tracker and the attitude sensor.

pub mod imu;
pub mod optitrack;
pub mod wt61cl;
