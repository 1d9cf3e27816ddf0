//! The WT61CL's side of the live producer: its latest attitude, and the orientation a pose
//! takes from it (`orientation = imu`): the sensor's attitude with its yaw aligned once to the
//! optical orientation. An attitude older than [`IMU_STALE_NS`] leaves the optical orientation
//! in place, counted.

use nalgebra::Rotation3;

use super::silence::{SILENT_NS, Silence};
use crate::sensors::imu::ImuAligner;
use crate::sensors::wt61cl::Wt61Frame;
use crate::sensors::wt61cl_port::Wt61Port;
use crate::source::Source;

/// A WT61CL attitude older than this is not used, ns (the sensor sends at 100 Hz).
pub(crate) const IMU_STALE_NS: u64 = 100_000_000;

/// The sensor's latest attitude and what the poses took from it.
pub(crate) struct Attitude {
    /// The angles (deg) and when they arrived (ns).
    latest: Option<([f64; 3], u64)>,
    quiet: Silence,
    aligner: ImuAligner,
    /// Poses oriented by the sensor.
    pub oriented: u64,
    /// Poses that kept the optical orientation because the attitude was stale.
    pub stale: u64,
}

impl Attitude {
    pub fn new(now_ns: u64) -> Self {
        Attitude {
            latest: None,
            quiet: Silence::new("the WT61CL", now_ns),
            aligner: ImuAligner::default(),
            oriented: 0,
            stale: 0,
        }
    }

    /// Reads the port when it is readable; logs a sensor gone quiet.
    pub fn poll(&mut self, port: &mut Wt61Port, readable: bool, now_ns: u64) {
        let latest = &mut self.latest;
        if readable
            && let Err(e) = port.poll_readings(&mut |f, t| {
                if let Wt61Frame::Angle { deg, .. } = *f {
                    *latest = Some((deg, t));
                }
            })
        {
            tracing::warn!("{e}");
        }
        match self.latest {
            Some((_, t)) if now_ns.saturating_sub(t) < SILENT_NS => self.quiet.heard(t),
            _ => self.quiet.check(now_ns),
        }
    }

    /// The orientation of a pose that arrived at `arrival_ns`, optically `optical`: the
    /// sensor's, or none when its attitude is stale.
    pub fn orient(&mut self, optical: &Rotation3<f64>, arrival_ns: u64) -> Option<Rotation3<f64>> {
        match self.latest {
            Some((deg, t)) if arrival_ns.saturating_sub(t) < IMU_STALE_NS => {
                self.oriented += 1;
                Some(self.aligner.orientation(&deg, optical))
            }
            _ => {
                self.stale += 1;
                None
            }
        }
    }
}
