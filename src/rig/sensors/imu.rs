//! The WT61CL attitude sensor as the emulator models it: mounted on the tool, it reports roll,
//! pitch and yaw of its own frame against a gravity-aligned frame whose yaw zero is wherever it
//! was switched on, with 0.05 deg static / 0.1 deg dynamic noise and a yaw that drifts (a
//! 6-axis sensor has no magnetometer). It also reports acceleration (gravity) and angular rate.
//! Everything leaves it as real 11-byte frames.

use nalgebra::{Rotation3, Vector3};
use rand::rngs::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::wt61cl::{FRAME_LEN, Wt61Frame};

/// The WT61CL's usual output rate.
pub const RATE_HZ: f64 = 100.0;

/// Noise and drift of the attitude sensor.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImuNoise {
    /// Angle noise at rest, deg (1 sigma).
    pub static_deg: f64,
    /// Angle noise while turning faster than 5 deg/s, deg.
    pub dynamic_deg: f64,
    /// Constant yaw drift, deg per minute.
    pub yaw_drift_deg_per_min: f64,
    /// Yaw random walk, deg per sqrt(s).
    pub(crate) yaw_walk_deg_per_sqrt_s: f64,
}

impl Default for ImuNoise {
    /// The WT61CL family's stated 0.05 deg static / 0.1 deg dynamic, and a modest yaw drift.
    fn default() -> Self {
        ImuNoise {
            static_deg: 0.05,
            dynamic_deg: 0.1,
            yaw_drift_deg_per_min: 0.5,
            yaw_walk_deg_per_sqrt_s: 0.01,
        }
    }
}

/// Z-Y-X Euler angles (roll x, pitch y, yaw z, deg) of `R = Rz(yaw) Ry(pitch) Rx(roll)`.
pub(crate) fn zyx_from_rotation(r: &Rotation3<f64>) -> [f64; 3] {
    let m = r.matrix();
    let roll = m[(2, 1)].atan2(m[(2, 2)]);
    let pitch = (-m[(2, 0)]).clamp(-1.0, 1.0).asin();
    let yaw = m[(1, 0)].atan2(m[(0, 0)]);
    [roll.to_degrees(), pitch.to_degrees(), yaw.to_degrees()]
}

/// The rotation of Z-Y-X Euler angles (deg).
pub(crate) fn rotation_from_zyx(a: &[f64; 3]) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), a[2].to_radians())
        * Rotation3::from_axis_angle(&Vector3::y_axis(), a[1].to_radians())
        * Rotation3::from_axis_angle(&Vector3::x_axis(), a[0].to_radians())
}

/// An emulated WT61CL.
#[derive(Debug, Clone)]
pub(crate) struct Wt61Emulator {
    noise: ImuNoise,
    yaw0_deg: f64,
    drift_deg: f64,
    last: Option<(f64, Rotation3<f64>)>,
    temp_c: f64,
}

impl Wt61Emulator {
    /// A sensor switched on with its yaw zero `yaw0_deg` away from the base frame's.
    pub fn new(noise: ImuNoise, yaw0_deg: f64) -> Self {
        Wt61Emulator {
            noise,
            yaw0_deg,
            drift_deg: 0.0,
            last: None,
            temp_c: 31.0,
        }
    }

    /// The three frames (acceleration, angular rate, angles) the sensor sends at `t_s` when its
    /// true orientation in the base frame is `r_base_sensor` (base z up, against gravity).
    pub fn frames(
        &mut self,
        t_s: f64,
        r_base_sensor: &Rotation3<f64>,
        rng: &mut ChaCha8Rng,
    ) -> [[u8; FRAME_LEN]; 3] {
        let (omega_dps, dt) = match self.last {
            Some((t0, r0)) if t_s > t0 => {
                let dt = t_s - t0;
                let d = jointwatch_kin::rotation::rotation_log(&(r0.inverse() * r_base_sensor));
                (d.map(|v| v.to_degrees() / dt), dt)
            }
            _ => (Vector3::zeros(), 0.0),
        };
        self.last = Some((t_s, *r_base_sensor));
        if dt > 0.0 {
            self.drift_deg += self.noise.yaw_drift_deg_per_min / 60.0 * dt;
            if self.noise.yaw_walk_deg_per_sqrt_s > 0.0 {
                self.drift_deg += Normal::new(0.0, self.noise.yaw_walk_deg_per_sqrt_s * dt.sqrt())
                    .expect("finite")
                    .sample(rng);
            }
        }
        let world_yaw = Rotation3::from_axis_angle(
            &Vector3::z_axis(),
            (self.drift_deg - self.yaw0_deg).to_radians(),
        );
        let r_world_sensor = world_yaw * r_base_sensor;
        let sd = if omega_dps.norm() > 5.0 {
            self.noise.dynamic_deg
        } else {
            self.noise.static_deg
        };
        let mut angles = zyx_from_rotation(&r_world_sensor);
        if sd > 0.0 {
            let n = Normal::new(0.0, sd).expect("finite sd");
            for a in &mut angles {
                *a += n.sample(rng);
            }
        }
        let g = r_world_sensor.inverse() * Vector3::z();
        [
            Wt61Frame::Accel {
                g: [g.x, g.y, g.z],
                temp_c: self.temp_c,
            }
            .encode(),
            Wt61Frame::Gyro {
                dps: [omega_dps.x, omega_dps.y, omega_dps.z],
                temp_c: self.temp_c,
            }
            .encode(),
            Wt61Frame::Angle {
                deg: angles.map(jointwatch_kin::rotation::wrap_deg),
                temp_c: self.temp_c,
            }
            .encode(),
        ]
    }
}

/// Turns decoded IMU angles into a base-frame orientation: the sensor's yaw zero is unknown, so
/// it is aligned once against a reference orientation (the optical one at start-up).
#[derive(Debug, Clone, Default)]
pub(crate) struct ImuAligner {
    yaw_offset: Option<Rotation3<f64>>,
}

impl ImuAligner {
    /// The base-frame orientation for decoded angles; the first call aligns against
    /// `reference` (the yaw between the two frames is taken from it).
    pub fn orientation(
        &mut self,
        angles_deg: &[f64; 3],
        reference: &Rotation3<f64>,
    ) -> Rotation3<f64> {
        let r_imu = rotation_from_zyx(angles_deg);
        let off = *self.yaw_offset.get_or_insert_with(|| {
            let d = reference * r_imu.inverse();
            let yaw = d.matrix()[(1, 0)].atan2(d.matrix()[(0, 0)]);
            Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
        });
        off * r_imu
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::wt61cl::Decoder;
    use rand::SeedableRng;

    #[test]
    fn frames_decode_to_the_attitude_and_yaw_drifts() {
        let r = Rotation3::from_euler_angles(0.3, -0.2, 1.1);
        let quiet = ImuNoise {
            static_deg: 0.0,
            dynamic_deg: 0.0,
            yaw_drift_deg_per_min: 6.0,
            yaw_walk_deg_per_sqrt_s: 0.0,
        };
        let mut imu = Wt61Emulator::new(quiet, 40.0);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut dec = Decoder::default();
        let mut aligner = ImuAligner::default();
        let mut yaw_err = Vec::new();
        for k in 0..=100 {
            let t = k as f64 * 0.1;
            for f in imu.frames(t, &r, &mut rng) {
                dec.feed(&f, |frame| {
                    if let Wt61Frame::Angle { deg, .. } = frame {
                        let est = aligner.orientation(&deg, &r);
                        let e = jointwatch_kin::rotation::rotation_log(&(est * r.inverse()));
                        yaw_err.push(e.z.to_degrees());
                        assert!(e.x.abs() < 0.01 && e.y.abs() < 0.01);
                    }
                    if let Wt61Frame::Accel { g, .. } = frame {
                        assert!(
                            ((g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt() - 1.0).abs() < 2e-3
                        );
                    }
                });
            }
        }
        assert_eq!(yaw_err.len(), 101);
        assert!(yaw_err[0].abs() < 0.01, "aligned at start: {}", yaw_err[0]);
        assert!(
            (yaw_err[100] - 1.0).abs() < 0.02,
            "6 deg/min for 10 s: {}",
            yaw_err[100]
        );
    }
}
