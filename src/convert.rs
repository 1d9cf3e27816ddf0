//! Conversions between the forms a sample takes: feed rows (Euler angles, seconds), emulated
//! frames, and wire samples (quaternions, nanoseconds). The replay producer and `diagnose` use
//! the same conversion, so that the daemon sees exactly what the offline twin sees.

use jointwatch_ipc::{PoseSample, flags};
use nalgebra::{Rotation3, UnitQuaternion};

use crate::emulator::EmulatedFrame;
use crate::feed::FeedRow;
use crate::kin::EulerPaper;

/// Unit quaternion (w, x, y, z) of a rotation, w >= 0.
pub fn quaternion_wxyz(r: &Rotation3<f64>) -> [f64; 4] {
    crate::kin::rotation::quaternion_wxyz(r)
}

/// Rotation of a unit quaternion (w, x, y, z).
pub fn rotation_from_wxyz(q: &[f64; 4]) -> Rotation3<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
        .to_rotation_matrix()
}

/// The wire sample of a feed row. `sensor_time_ns` is usually `t0 + t_s`.
pub fn sample_from_row(
    row: &FeedRow,
    robot_id: u32,
    seq: u64,
    sensor_time_ns: u64,
    publish_time_ns: u64,
) -> PoseSample {
    let r = EulerPaper {
        roll_deg: row.pose[3],
        pitch_deg: row.pose[4],
        yaw_deg: row.pose[5],
    }
    .to_rotation();
    PoseSample {
        robot_id,
        flags: flags::REPLAYED
            | if row.q.is_some() {
                flags::JOINTS_VALID
            } else {
                0
            },
        seq,
        sensor_time_ns,
        publish_time_ns,
        position_mm: [row.pose[0], row.pose[1], row.pose[2]],
        orientation_wxyz: quaternion_wxyz(&r),
        joints_deg: row.q.unwrap_or([0.0; 6]),
    }
}

/// The wire sample of an emulated frame.
pub fn sample_from_frame(
    f: &EmulatedFrame,
    robot_id: u32,
    seq: u64,
    sensor_time_ns: u64,
    publish_time_ns: u64,
    orientation_flag: u32,
) -> PoseSample {
    PoseSample {
        robot_id,
        flags: flags::JOINTS_VALID | orientation_flag,
        seq,
        sensor_time_ns,
        publish_time_ns,
        position_mm: f.position_mm,
        orientation_wxyz: quaternion_wxyz(&f.rotation),
        joints_deg: f.q_reported,
    }
}

/// The feed row of an emulated frame (with ground truth), as `produce emulate --record` and
/// `dataset --program` write it.
pub fn row_from_frame(f: &EmulatedFrame) -> FeedRow {
    let e = EulerPaper::from_rotation(&f.rotation);
    FeedRow {
        t_s: f.t_s,
        pose: [
            f.position_mm[0],
            f.position_mm[1],
            f.position_mm[2],
            e.roll_deg,
            e.pitch_deg,
            e.yaw_deg,
        ],
        q: Some(f.q_reported),
        label: Some(f.label),
        fault_deg: Some(f.fault_deg),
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
            label: Some(2),
            fault_deg: Some(0.5),
        };
        let s = sample_from_row(&row, 9, 4, 1_000, 1_100);
        assert_eq!(s.flags & flags::JOINTS_VALID, flags::JOINTS_VALID);
        let back = EulerPaper::from_rotation(&rotation_from_wxyz(&s.orientation_wxyz));
        assert!((back.roll_deg - 165.557).abs() < 1e-9 && (back.yaw_deg - 121.313).abs() < 1e-9);
    }
}
