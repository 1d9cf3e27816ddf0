//! Checking a received pose sample and turning it into the measurement the window holds.
//! Rejections are a small `Copy` enum: the hot path counts them, it does not format them.

use jointwatch_ipc::{PoseSample, flags};
use nalgebra::{Matrix3, Rotation3, Vector3};

use jointwatch_feed::signals::{MAX_COG_MM, MAX_PAYLOAD_KG, MAX_TORQUE_NM, TEMPERATURE_RANGE_C};
use jointwatch_kin::{EulerPaper, Payload};

/// Why a sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    /// A NaN or infinite number.
    NonFinite,
    /// The orientation is not a unit quaternion (norm off by more than 1e-3).
    BadQuaternion,
    /// Position or joint angles outside the physical range.
    OutOfRange,
    /// Sensor time earlier than the previous sample's.
    TimeBackwards,
    /// The payload names another robot.
    WrongRobot,
    /// The model needs the reported joint angles and the sample has none.
    NoJoints,
    /// The producer flagged the cell as not measurable right now ([`flags::NOT_MEASURABLE`]:
    /// tracking lost, joints stale, the arm not running).
    NotMeasurable,
}

impl Reject {
    /// All kinds, in counter order.
    pub const ALL: [Reject; 7] = [
        Reject::NonFinite,
        Reject::BadQuaternion,
        Reject::OutOfRange,
        Reject::TimeBackwards,
        Reject::WrongRobot,
        Reject::NoJoints,
        Reject::NotMeasurable,
    ];

    /// Index into per-kind counters.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Name for logs and summaries.
    pub fn name(self) -> &'static str {
        match self {
            Reject::NonFinite => "non_finite",
            Reject::BadQuaternion => "bad_quaternion",
            Reject::OutOfRange => "out_of_range",
            Reject::TimeBackwards => "time_backwards",
            Reject::WrongRobot => "wrong_robot",
            Reject::NoJoints => "no_joints",
            Reject::NotMeasurable => "not_measurable",
        }
    }
}

/// Farthest plausible tool position from the base, mm (a UR10 reaches 1.3 m).
pub(crate) const MAX_REACH_MM: f64 = 5000.0;
/// Largest plausible joint angle magnitude, deg (UR joints turn +-360 deg).
pub(crate) const MAX_JOINT_DEG: f64 = 720.0;

/// A checked sample: what the window holds and features read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Producer sequence number.
    pub seq: u64,
    /// Sensor time, ns (CLOCK_MONOTONIC).
    pub sensor_time_ns: u64,
    pub publish_time_ns: u64,
    /// Tool position, mm.
    pub position: Vector3<f64>,
    /// Tool orientation.
    pub rotation: Rotation3<f64>,
    /// Reported joint angles, when the sample has them.
    pub joints: Option<[f64; 6]>,
    /// When the joints were reported, ns (the sensor time when the producer stamped both
    /// alike).
    pub joints_time_ns: u64,
    /// The drives' torques the controller reported with the joints, Nm, when the sample has
    /// them.
    pub torques_nm: Option<[f64; 6]>,
    /// The payload the controller is set to, when the sample says.
    pub payload: Option<Payload>,
    /// The joints' temperatures the controller reported, deg C, when the sample has them.
    pub temperatures_c: Option<[f64; 6]>,
}

impl Measurement {
    /// An all-zero measurement (fills a fresh window).
    pub const ZERO: Measurement = Measurement {
        seq: 0,
        sensor_time_ns: 0,
        publish_time_ns: 0,
        position: Vector3::new(0.0, 0.0, 0.0),
        rotation: Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
            1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0,
        )),
        joints: None,
        joints_time_ns: 0,
        torques_nm: None,
        payload: None,
        temperatures_c: None,
    };
}

impl Measurement {
    /// The pose as the paper writes it: x, y, z mm, roll, pitch, yaw deg (computed on demand:
    /// only the pose network needs the Euler angles).
    pub(crate) fn pose6(&self) -> [f64; 6] {
        let e = EulerPaper::from_rotation(&self.rotation);
        let p = self.position;
        [p.x, p.y, p.z, e.roll_deg, e.pitch_deg, e.yaw_deg]
    }
}

/// Checks one sample. `last_sensor_ns` is the previous accepted sample's sensor time.
pub fn check(
    s: &PoseSample,
    robot_id: u32,
    last_sensor_ns: Option<u64>,
) -> Result<Measurement, Reject> {
    if s.robot_id != robot_id {
        return Err(Reject::WrongRobot);
    }
    let finite = s
        .position_mm
        .iter()
        .chain(&s.orientation_wxyz)
        .all(|v| v.is_finite());
    let has_joints = s.flags & flags::JOINTS_VALID != 0;
    if !finite || (has_joints && !s.joints_deg.iter().all(|v| v.is_finite())) {
        return Err(Reject::NonFinite);
    }
    let [w, x, y, z] = s.orientation_wxyz;
    let norm = (w * w + x * x + y * y + z * z).sqrt();
    if (norm - 1.0).abs() > 1e-3 {
        return Err(Reject::BadQuaternion);
    }
    let position = Vector3::from(s.position_mm);
    if position.norm() > MAX_REACH_MM
        || (has_joints && s.joints_deg.iter().any(|v| v.abs() > MAX_JOINT_DEG))
    {
        return Err(Reject::OutOfRange);
    }
    let torques = s.flags & flags::TORQUES_VALID != 0;
    let payload = s.flags & flags::PAYLOAD_VALID != 0;
    let temperatures = s.flags & flags::TEMPERATURES_VALID != 0;
    let payload_numbers = std::iter::once(&s.payload_kg).chain(&s.payload_cog_mm);
    if (torques && !s.joint_torques_nm.iter().all(|v| v.is_finite()))
        || (payload && !payload_numbers.clone().all(|v| v.is_finite()))
        || (temperatures && !s.joint_temperatures_c.iter().all(|v| v.is_finite()))
    {
        return Err(Reject::NonFinite);
    }
    let (t_min, t_max) = TEMPERATURE_RANGE_C;
    if (torques && s.joint_torques_nm.iter().any(|v| v.abs() > MAX_TORQUE_NM))
        || (temperatures
            && s.joint_temperatures_c
                .iter()
                .any(|v| !(t_min..=t_max).contains(v)))
        || (payload
            && (!(0.0..=MAX_PAYLOAD_KG).contains(&s.payload_kg)
                || s.payload_cog_mm.iter().any(|v| v.abs() > MAX_COG_MM)))
    {
        return Err(Reject::OutOfRange);
    }
    if last_sensor_ns.is_some_and(|t| s.sensor_time_ns < t) {
        return Err(Reject::TimeBackwards);
    }
    let inv = 1.0 / norm;
    let rotation = rotation_of_unit_quaternion(w * inv, x * inv, y * inv, z * inv);
    Ok(Measurement {
        seq: s.seq,
        sensor_time_ns: s.sensor_time_ns,
        publish_time_ns: s.publish_time_ns,
        position,
        rotation,
        joints: has_joints.then_some(s.joints_deg),
        joints_time_ns: if s.joints_time_ns == 0 {
            s.sensor_time_ns
        } else {
            s.joints_time_ns
        },
        torques_nm: torques.then_some(s.joint_torques_nm),
        payload: payload.then_some(Payload {
            mass_kg: s.payload_kg,
            cog_mm: s.payload_cog_mm,
        }),
        temperatures_c: temperatures.then_some(s.joint_temperatures_c),
    })
}

/// The rotation matrix of the unit quaternion `w + x i + y j + z k`: nalgebra's
/// `UnitQuaternion::to_rotation_matrix`, operation for operation (the same bits; a test checks),
/// written out so that it inlines into the hot path (nalgebra's generic one stays a call).
#[inline(always)]
fn rotation_of_unit_quaternion(w: f64, i: f64, j: f64, k: f64) -> Rotation3<f64> {
    let (ww, ii, jj, kk) = (w * w, i * i, j * j, k * k);
    let ij = i * j * 2.0;
    let wk = w * k * 2.0;
    let wj = w * j * 2.0;
    let ik = i * k * 2.0;
    let jk = j * k * 2.0;
    let wi = w * i * 2.0;
    #[rustfmt::skip]
    let m = Matrix3::new(
        ww + ii - jj - kk, ij - wk, wj + ik,
        wk + ij, ww - ii + jj - kk, jk - wi,
        ik - wj, wi + jk, ww - ii - jj + kk,
    );
    Rotation3::from_matrix_unchecked(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Quaternion, UnitQuaternion};
    use rand::{RngExt, SeedableRng};

    #[test]
    fn the_rotation_of_a_quaternion_is_nalgebras_bit_for_bit() {
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(9);
        for _ in 0..10_000 {
            let mut next = || rng.random_range(-1.0..1.0);
            let q = UnitQuaternion::new_normalize(Quaternion::new(next(), next(), next(), next()));
            let (w, i, j, k) = (q.w, q.i, q.j, q.k);
            assert_eq!(
                rotation_of_unit_quaternion(w, i, j, k),
                q.to_rotation_matrix()
            );
        }
    }

    pub(crate) fn sample() -> PoseSample {
        PoseSample {
            robot_id: 7,
            flags: flags::JOINTS_VALID,
            seq: 1,
            sensor_time_ns: 100,
            publish_time_ns: 110,
            joints_time_ns: 0,
            position_mm: [612.0, -256.1, 815.3],
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            joints_deg: [0.0, -90.0, 90.0, 0.0, 0.0, 0.0],
            ..PoseSample::default()
        }
    }

    #[test]
    fn good_and_bad_samples() {
        let m = check(&sample(), 7, Some(50)).unwrap();
        assert_eq!(m.pose6()[0], 612.0);
        assert!(m.joints.is_some());
        let mut s = sample();
        s.position_mm[1] = f64::NAN;
        assert_eq!(check(&s, 7, None), Err(Reject::NonFinite));
        let mut s = sample();
        s.orientation_wxyz = [0.9, 0.0, 0.0, 0.0];
        assert_eq!(check(&s, 7, None), Err(Reject::BadQuaternion));
        let mut s = sample();
        s.position_mm[0] = 1e6;
        assert_eq!(check(&s, 7, None), Err(Reject::OutOfRange));
        assert_eq!(check(&sample(), 7, Some(200)), Err(Reject::TimeBackwards));
        assert_eq!(check(&sample(), 8, None), Err(Reject::WrongRobot));
        // Joint columns are ignored when the flag says they are not valid.
        let mut s = sample();
        s.flags = 0;
        s.joints_deg[0] = f64::NAN;
        assert!(check(&s, 7, None).unwrap().joints.is_none());
    }
}
