//! An emulated frame in the two forms the rest of the system reads: the wire sample a producer
//! publishes and the feed row a recording holds (with its ground truth), and a ready-made
//! healthy stream of wire samples.

use jointwatch_ipc::{PoseSample, flags};

use super::{EmulatedFrame, Emulator, EmulatorConfig, Program};
use jointwatch_feed::FeedRow;
use jointwatch_feed::wire::{Stamps, quaternion_wxyz};
use jointwatch_kin::{EulerPaper, RobotModel, ToUr};

/// The wire sample of an emulated frame, its joints converted to the UR controller's
/// convention.
pub fn sample_from_frame(
    f: &EmulatedFrame,
    robot_id: u32,
    seq: u64,
    stamps: Stamps,
    publish_time_ns: u64,
    orientation_flag: u32,
    to_ur: &ToUr,
) -> PoseSample {
    let mut s = PoseSample {
        robot_id,
        flags: flags::JOINTS_VALID | orientation_flag,
        seq,
        sensor_time_ns: stamps.sensor_ns,
        publish_time_ns,
        joints_time_ns: stamps.joints_ns,
        position_mm: f.position_mm,
        orientation_wxyz: quaternion_wxyz(&f.rotation),
        joints_deg: to_ur.apply(&f.q_reported),
        ..PoseSample::default()
    };
    f.signals.put_into(&mut s);
    s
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
        joints_t_s: f.joints_t_s,
        label: Some(f.label),
        fault_deg: Some(f.fault_deg),
        signals: f.signals,
    }
}

/// `n` healthy samples of the emulated rig (random program, default noise, 250 Hz, seed 1),
/// computed ahead so that producing them costs nothing while measuring: the benchmarks' and
/// the engine tests' standard input.
pub fn healthy_samples(n: usize, robot_id: u32) -> Vec<PoseSample> {
    let model = RobotModel::ur10();
    let cfg = EmulatorConfig::realistic(model.clone(), 250.0, 1);
    let mut e = Emulator::new(cfg, Program::random(&model, 1, 60.0)).expect("a nominal cell");
    (0..n)
        .map(|k| {
            let f = e.next_frame();
            let t = 1_000_000_000 + k as u64 * 4_000_000;
            sample_from_frame(
                &f,
                robot_id,
                k as u64,
                Stamps::same(t),
                t,
                0,
                &ToUr::IDENTITY,
            )
        })
        .collect()
}
