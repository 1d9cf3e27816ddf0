//! The model embedded in the binary is what models/README.md says it is, and the engine
//! survives any input.

use jointwatch_detect::model_file::{ModelFile, sha256_hex};
use jointwatch_offline::emulated_dataset::{EmulatedDatasetSpec, ProgramSpec};
use jointwatch_rig::emulator::OrientationSource;
use jointwatch_rig::sensors::imu::ImuNoise;
use jointwatch_rig::sensors::optitrack::OpticalNoise;

#[test]
fn the_builtin_model_was_trained_on_the_documented_database() {
    let m =
        ModelFile::from_json(jointwatch_detect::registry::BUILTIN_PAPER_MODEL, "builtin").unwrap();
    assert_eq!((m.dims.inputs, m.dims.hidden, m.dims.outputs), (6, 13, 6));
    let spec = EmulatedDatasetSpec {
        program: ProgramSpec::Paper,
        model: "ur10".into(),
        rate_hz: 250.0,
        duration_s: 16.0,
        fault_deg: vec![0.5],
        onset_s: None,
        optical: OpticalNoise::default(),
        imu: ImuNoise::default(),
        orientation: OrientationSource::Optical,
        cell: Default::default(),
        seed: 1,
    };
    let bytes = spec.to_feed_bytes().unwrap();
    assert_eq!(
        m.training.data_sha256,
        sha256_hex(&bytes),
        "regenerated database differs from the one the model was trained on"
    );
    assert_eq!(m.training.seed, 1);
    assert!(m.metrics["test"].top1 > 0.99);
}

mod engine_fuzz {
    use std::sync::Arc;

    use jointwatch_detect::engine::{DecisionConfig, RobotEngine};
    use jointwatch_ipc::PoseSample;
    use proptest::prelude::*;

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            any::<f64>(),
            -1e4f64..1e4,
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(0.0)
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        #[test]
        fn no_sample_can_crash_the_engine(
            seqs in prop::collection::vec(any::<u64>(), 1..20),
            flags in any::<u32>(),
            t in any::<u64>(),
            pos in prop::array::uniform3(any_f64()),
            quat in prop::array::uniform4(any_f64()),
            joints in prop::array::uniform6(any_f64()),
            joint_times in prop::collection::vec(any::<u64>(), 20),
            residual in any::<bool>(),
        ) {
            let name = if residual { "builtin:residual" } else { "builtin:paper" };
            let model = Arc::new(jointwatch_detect::registry::load_model(name).unwrap());
            let mut e = RobotEngine::new(1, model, DecisionConfig::default());
            for (i, &seq) in seqs.iter().enumerate() {
                let s = PoseSample { robot_id: if i % 7 == 6 { 2 } else { 1 }, flags, seq, sensor_time_ns: t.wrapping_add(i as u64), publish_time_ns: t, joints_time_ns: joint_times[i], position_mm: pos, orientation_wxyz: quat, joints_deg: joints, ..PoseSample::default() };
                let _ = e.process(&s, t, &mut |_| {});
            }
            let c = e.counters();
            // Every sample is a sample, whatever its flags say (a session ends on the session
            // service, not in the pose stream).
            prop_assert_eq!(c.sessions_ended, 0);
            prop_assert_eq!(c.samples_in, seqs.len() as u64);
            prop_assert!(c.rejected + c.inferences + c.unpaired <= c.samples_in);
        }
    }
}
