//! Sensors of the paper's rig: the WT61CL serial protocol and its reader on a real serial port,
//! and emulations of the optical tracker and the attitude sensor.

pub mod imu;
pub mod optitrack;
pub mod wt61cl;
pub mod wt61cl_port;
pub mod wt61cl_serve;
