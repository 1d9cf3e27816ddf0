//! From a feed row (Euler angles, seconds) to the wire sample (quaternions, nanoseconds,
//! joints in the UR controller's convention). The replay producer and `diagnose` use the same
//! conversion, so that the daemon sees exactly what the offline twin sees.

use jointwatch_ipc::{PoseSample, flags};
use nalgebra::{Rotation3, UnitQuaternion};

use crate::{ControllerSignals, FeedRow};
use jointwatch_kin::{EulerPaper, ToUr};

/// Unit quaternion (w, x, y, z) of a rotation, w >= 0.
pub fn quaternion_wxyz(r: &Rotation3<f64>) -> [f64; 4] {
    jointwatch_kin::rotation::quaternion_wxyz(r)
}

/// Rotation of a unit quaternion (w, x, y, z).
pub(crate) fn rotation_from_wxyz(q: &[f64; 4]) -> Rotation3<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
        .to_rotation_matrix()
}

/// Sample times on the wire: the pose's and, when the source stamps them apart, the joints'
/// (CLOCK_MONOTONIC ns; 0 for "the same as the pose's").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamps {
    /// The pose's time.
    pub sensor_ns: u64,
    /// The joints' time, or 0.
    pub joints_ns: u64,
}

impl Stamps {
    /// One time for both.
    pub fn same(t_ns: u64) -> Self {
        Stamps {
            sensor_ns: t_ns,
            joints_ns: 0,
        }
    }

    /// Times `t0_ns + t / speed` for a row or frame at `t_s` whose joints may have their own
    /// time `joints_t_s` (seconds on the same clock).
    pub fn of(t0_ns: u64, speed: f64, t_s: f64, joints_t_s: Option<f64>, t_base_s: f64) -> Self {
        let at = |t: f64| t0_ns.saturating_add_signed(((t - t_base_s) / speed * 1e9) as i64);
        Stamps {
            sensor_ns: at(t_s),
            joints_ns: joints_t_s.map_or(0, |t| at(t).max(1)),
        }
    }
}

/// The wire sample of a feed row, its joints converted to the UR controller's convention.
pub fn sample_from_row(
    row: &FeedRow,
    robot_id: u32,
    seq: u64,
    stamps: Stamps,
    publish_time_ns: u64,
    to_ur: &ToUr,
) -> PoseSample {
    let r = EulerPaper {
        roll_deg: row.pose[3],
        pitch_deg: row.pose[4],
        yaw_deg: row.pose[5],
    }
    .to_rotation();
    let mut s = PoseSample {
        robot_id,
        flags: flags::REPLAYED
            | if row.q.is_some() {
                flags::JOINTS_VALID
            } else {
                0
            },
        seq,
        sensor_time_ns: stamps.sensor_ns,
        publish_time_ns,
        joints_time_ns: stamps.joints_ns,
        position_mm: [row.pose[0], row.pose[1], row.pose[2]],
        orientation_wxyz: quaternion_wxyz(&r),
        joints_deg: row.q.map_or([0.0; 6], |q| to_ur.apply(&q)),
        ..PoseSample::default()
    };
    row.signals.put_into(&mut s);
    s
}

/// The feed row of a wire sample (the other way): times in seconds from `first_ns`, the
/// orientation as the paper's Euler angles, the joints as the wire has them (UR convention),
/// no ground truth. What a recorder of the wire writes.
pub fn row_from_sample(s: &PoseSample, first_ns: u64) -> FeedRow {
    let since = |t: u64| (t as i128 - first_ns as i128) as f64 * 1e-9;
    let e = EulerPaper::from_rotation(&rotation_from_wxyz(&s.orientation_wxyz));
    FeedRow {
        t_s: since(s.sensor_time_ns),
        pose: [
            s.position_mm[0],
            s.position_mm[1],
            s.position_mm[2],
            e.roll_deg,
            e.pitch_deg,
            e.yaw_deg,
        ],
        q: (s.flags & flags::JOINTS_VALID != 0).then_some(s.joints_deg),
        joints_t_s: (s.joints_time_ns != 0).then(|| since(s.joints_time_ns)),
        label: None,
        fault_deg: None,
        signals: ControllerSignals::of_sample(s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_survives_the_wire() {
        let row = FeedRow {
            t_s: 1.0,
            pose: [572.7, 59.837, 473.358, 165.557, 64.975, 121.313],
            q: Some([30.0; 6]),
            joints_t_s: None,
            label: Some(2),
            fault_deg: Some(0.5),
            signals: ControllerSignals {
                torques_nm: Some([0.0, -120.5, -40.25, 3.0, 0.5, 0.0]),
                temperatures_c: None,
                payload: Some(jointwatch_kin::Payload {
                    mass_kg: 5.0,
                    cog_mm: [0.0, 0.0, 60.0],
                }),
            },
        };
        let s = sample_from_row(&row, 9, 4, Stamps::same(1_000), 1_100, &ToUr::IDENTITY);
        assert_eq!(s.flags & flags::JOINTS_VALID, flags::JOINTS_VALID);
        assert_eq!(s.joints_deg, [30.0; 6]);
        assert_eq!(
            s.flags & (flags::TORQUES_VALID | flags::TEMPERATURES_VALID | flags::PAYLOAD_VALID),
            flags::TORQUES_VALID | flags::PAYLOAD_VALID
        );
        assert_eq!(row_from_sample(&s, 0).signals, row.signals);
        let paper = jointwatch_kin::RobotModel::ur10_paper().to_ur().unwrap();
        let s = sample_from_row(&row, 9, 4, Stamps::same(1_000), 1_100, &paper);
        assert_eq!(s.joints_deg, [30.0, -60.0, 30.0, -60.0, 30.0, 30.0]);
        let back = EulerPaper::from_rotation(&rotation_from_wxyz(&s.orientation_wxyz));
        assert!((back.roll_deg - 165.557).abs() < 1e-9 && (back.yaw_deg - 121.313).abs() < 1e-9);
    }
}
