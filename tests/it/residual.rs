//! The residual-window model on trajectories it never saw: each joint's offset raised on that
//! joint by the network and the GLRT, the refined offset estimate, and commissioning: a camera
//! misregistration looks like a joint-1 fault until the cell is commissioned.

use std::sync::Arc;

use jointwatch_detect::baseline::{Baseline, CommissionOptions};
use jointwatch_detect::calib::Scope;
use jointwatch_detect::commission;
use jointwatch_detect::engine::{DecisionConfig, Detector};
use jointwatch_detect::model_file::{ModelFile, sha256_hex};
use jointwatch_feed::{FeedColumns, FeedMeta, FeedReader, FeedRow, FeedWriter};
use jointwatch_ipc::EventKind;
use jointwatch_kin::{FrameSpec, RobotModel, ToUr};
use jointwatch_offline::diagnose::{Diagnosis, diagnose};
use jointwatch_offline::emulated_dataset::{EmulatedDatasetSpec, ProgramSpec};
use jointwatch_rig::emulator::row_from_frame;
use jointwatch_rig::emulator::{
    ArmSpec, CellSpec, Emulator, EmulatorConfig, FaultSpec, OrientationSource, Program,
};
use jointwatch_rig::sensors::imu::ImuNoise;
use jointwatch_rig::sensors::optitrack::OpticalNoise;

fn record(seed: u64, seconds: f64, faults: Vec<FaultSpec>, yaw_error_deg: f64) -> Vec<FeedRow> {
    let cell = CellSpec {
        camera_error: FrameSpec {
            xyz_mm: [0.0; 3],
            rotvec_deg: [0.0, 0.0, yaw_error_deg],
        },
        ..CellSpec::default()
    };
    record_cell(seed, seconds, faults, cell)
}

fn record_cell(seed: u64, seconds: f64, faults: Vec<FaultSpec>, cell: CellSpec) -> Vec<FeedRow> {
    let model = RobotModel::ur10();
    let cfg = EmulatorConfig {
        faults,
        cell,
        ..EmulatorConfig::realistic(model.clone(), 250.0, seed)
    };
    let mut e = Emulator::new(cfg, Program::random(&model, seed, 60.0)).unwrap();
    let mut rows = Vec::new();
    loop {
        let f = e.next_frame();
        if f.t_s >= seconds {
            return rows;
        }
        rows.push(row_from_frame(&f));
    }
}

fn run(rows: &[FeedRow], baseline: Option<&Baseline>, detector: Detector) -> Diagnosis {
    let mut meta = FeedMeta::default();
    meta.push("model", "ur10");
    let mut w = FeedWriter::new(Vec::new(), &meta, FeedColumns::LABELLED).unwrap();
    for r in rows {
        w.write_row(r).unwrap();
    }
    let bytes = w.finish().unwrap();
    let mut feed = FeedReader::new(bytes.as_slice(), "mem").unwrap();
    let model = Arc::new(jointwatch_detect::registry::load_model("builtin:residual").unwrap());
    diagnose(
        &mut feed,
        model,
        DecisionConfig::default(),
        baseline,
        detector,
        jointwatch_feed::RowPolicy::default(),
        None,
    )
    .unwrap()
}

#[test]
fn every_joint_is_raised_on_an_unseen_trajectory_by_network_glrt_and_sequential_test() {
    // Seed 4242: no training set uses it. Offsets of 0.2 deg in turn, 2 s each, 2 s apart.
    let faults: Vec<FaultSpec> = (1..=6)
        .map(|j| FaultSpec {
            joint: j,
            deg: if j % 2 == 0 { -0.2 } else { 0.2 },
            at_s: 4.0 * j as f64 - 2.0,
            until_s: Some(4.0 * j as f64),
            ramp_s: 0.0,
        })
        .collect();
    let rows = record(4242, 25.0, faults, 0.0);
    let mut median_latency = Vec::new();
    for detector in [Detector::Network, Detector::Glrt, Detector::Sequential] {
        let d = run(&rows, None, detector);
        let s = d.scores.expect("labelled");
        assert!(
            d.events
                .iter()
                .all(|e| e.event.kind != EventKind::Reassigned),
            "{detector:?}: {:?}",
            d.events
        );
        median_latency.push(s.median_latency_s.unwrap());
        assert_eq!(s.detected, 6, "{detector:?}: {:?}", s.episodes);
        assert_eq!(s.false_raises, 0, "{detector:?}");
        assert!(
            s.max_latency_s.unwrap() < 0.3,
            "{detector:?}: {:?}",
            s.max_latency_s
        );
        for e in d
            .events
            .iter()
            .filter(|e| e.event.kind == EventKind::Estimate)
        {
            let truth = if e.event.joint % 2 == 0 { -0.2 } else { 0.2 };
            assert!(
                (e.event.offset_deg.unwrap() - truth).abs() < 0.02,
                "{detector:?}: {e:?}"
            );
        }
    }
    // The sequential test raises sooner than the window on the same samples.
    assert!(
        median_latency[2] < median_latency[1],
        "median latency: {median_latency:?}"
    );
}

#[test]
fn commissioning_removes_a_camera_misregistration() {
    let healthy = record(5151, 120.0, vec![], 0.2);
    let baseline = commission::commission(
        &healthy,
        &ToUr::IDENTITY,
        &RobotModel::ur10(),
        CommissionOptions::default(),
        "mem",
        "-",
    )
    .unwrap();
    let with_fault = record(
        5252,
        12.0,
        vec![FaultSpec {
            joint: 5,
            deg: 0.1,
            at_s: 8.0,
            until_s: None,
            ramp_s: 0.0,
        }],
        0.2,
    );
    let before = run(&with_fault, None, Detector::Network);
    let first = &before.events[0];
    assert_eq!(
        (first.event.kind.to_string().as_str(), first.event.joint),
        ("raised", 1),
        "the misregistration looks like joint 1: {:?}",
        before.events
    );
    assert!(
        (first.event.offset_deg.unwrap() - 0.2).abs() < 0.03,
        "{first:?}"
    );
    let after = run(&with_fault, Some(&baseline), Detector::Network);
    let s = after.scores.unwrap();
    assert_eq!(s.false_raises, 0, "{:?}", after.events);
    assert_eq!(
        s.detected, 1,
        "the real joint-5 offset is still seen: {:?}",
        after.events
    );
}

#[test]
fn the_builtin_residual_model_was_trained_on_the_documented_database() {
    let m = ModelFile::from_json(
        jointwatch_detect::registry::BUILTIN_RESIDUAL_MODEL,
        "builtin",
    )
    .unwrap();
    assert_eq!((m.dims.inputs, m.dims.hidden, m.dims.outputs), (7, 13, 6));
    let spec = EmulatedDatasetSpec {
        program: ProgramSpec::Random { speed_deg_s: 60.0 },
        model: "ur10".into(),
        rate_hz: 250.0,
        duration_s: 6.0,
        fault_deg: [0.1, 0.2, 0.5, 1.0].repeat(9),
        onset_s: Some((1.0, 3.0)),
        optical: OpticalNoise::default(),
        imu: ImuNoise::default(),
        orientation: OrientationSource::Optical,
        cell: Default::default(),
        seed: 11,
    };
    assert_eq!(
        m.training.data_sha256,
        sha256_hex(&spec.to_feed_bytes().unwrap())
    );
}

/// An arm 2 mm / 0.1 deg off its table whose camera lags 6 ms: a baseline that only registers
/// base and tool leaves structure the detectors read as faults; the full commissioning
/// (kinematics and delay) leaves the noise, and a real 0.1 deg offset is still raised.
#[test]
fn commissioning_the_arm_and_the_delay_quiets_a_real_cell() {
    let cell = CellSpec {
        arm: ArmSpec::DhError {
            mm: 2.0,
            deg: 0.1,
            seed: 7,
        },
        stream_delay_ms: 6.0,
        ..CellSpec::default()
    };
    let healthy = record_cell(6161, 120.0, vec![], cell.clone());
    let commission = |scope, delay| {
        commission::commission(
            &healthy,
            &ToUr::IDENTITY,
            &RobotModel::ur10(),
            CommissionOptions {
                scope,
                delay,
                compliance: true,
            },
            "mem",
            "-",
        )
        .unwrap()
    };
    let registration = commission(Scope::Registration, false);
    let full = commission(Scope::Full, true);
    assert!(
        (full.stream_delay_ms - 6.0).abs() < 0.1,
        "{}",
        full.stream_delay_ms
    );
    let with_fault = record_cell(
        6262,
        20.0,
        vec![FaultSpec {
            joint: 4,
            deg: -0.1,
            at_s: 15.0,
            until_s: None,
            ramp_s: 0.0,
        }],
        cell,
    );
    let loose = run(&with_fault, Some(&registration), Detector::Network);
    assert!(
        loose.scores.unwrap().false_raises > 0,
        "registration alone leaves the arm's own errors: {:?}",
        loose.events
    );
    let tight = run(&with_fault, Some(&full), Detector::Network);
    let s = tight.scores.unwrap();
    assert_eq!(s.false_raises, 0, "{:?}", tight.events);
    assert_eq!(s.detected, 1, "{:?}", tight.events);
}

/// The `combined` cell of `study mismatch` (DH error, misregistration, anisotropic noise, a
/// 4 ms delay) through the study's own path: commissioned, every joint's 0.1 and 0.5 deg
/// offsets raised right by both detectors, healthy running quiet.
#[test]
fn the_combined_mismatch_cell_meets_the_targets_in_a_short_study() {
    use jointwatch_offline::study::Setup;
    use jointwatch_offline::study::mismatch::{MismatchSettings, conditions, run_cell};
    let setup = Setup {
        model: Arc::new(jointwatch_detect::registry::load_model("builtin:residual").unwrap()),
        decision: DecisionConfig::default(),
        optical: OpticalNoise::default(),
        rate_hz: 250.0,
        baseline: None,
        threads: 2,
        cell: CellSpec::default(),
        commission: CommissionOptions::default(),
    };
    let combined = conditions()
        .into_iter()
        .find(|c| c.name == "combined")
        .unwrap();
    let settings = MismatchSettings {
        runs: 2,
        hours: 0.1,
        commission_s: 120.0,
        seed: 3,
    };
    let r = run_cell(&setup, combined, settings, 8).unwrap();
    assert!(
        (r.commissioned.delay_ms - 4.0).abs() < 0.1,
        "{:?}",
        r.commissioned
    );
    assert_eq!(
        (r.network.runs, r.network.right),
        (24, 1.0),
        "{:?}",
        r.network
    );
    assert_eq!(r.glrt.right, 1.0, "{:?}", r.glrt);
    let h = r.healthy.unwrap();
    assert_eq!((h.network_false, h.glrt_false), (0, 0), "{h:?}");
}

/// The controller's own calibration as a starting point and a check: on a cell whose arm is the
/// one `calibration.conf` describes, holding that calibration and fitting only the registration
/// explains the recording down to the noise, holding the nominal table does not, and a full
/// commissioning from the nominal table gets there by itself.
#[test]
fn the_factory_calibration_explains_its_own_arm() {
    use jointwatch_detect::calib::ur_calibration::UrCalibration;
    let conf = crate::support::repo_path("tests/data/ur10_calibration.conf");
    let factory = UrCalibration::load(&conf)
        .unwrap()
        .apply(&RobotModel::ur10(), "ur10_calibration.conf");
    let dir = std::env::temp_dir().join(format!("jw-factory-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let arm = dir.join("factory.toml");
    std::fs::write(&arm, factory.to_toml()).unwrap();
    let cell = CellSpec {
        arm: ArmSpec::Model(arm.display().to_string()),
        ..CellSpec::default()
    };
    let rows = record_cell(7171, 120.0, vec![], cell);
    let fit = |start: &RobotModel, scope| {
        let opts = CommissionOptions {
            scope,
            delay: false,
            compliance: true,
        };
        commission::commission(&rows, &ToUr::IDENTITY, start, opts, "mem", "-").unwrap()
    };
    let held_factory = fit(&factory, Scope::Registration);
    let held_nominal = fit(&RobotModel::ur10(), Scope::Registration);
    let full = fit(&RobotModel::ur10(), Scope::Full);
    let norm = |r: &[f64; 6]| (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    let (a, b, c) = (
        norm(&held_factory.rms_after),
        norm(&held_nominal.rms_after),
        norm(&full.rms_after),
    );
    assert!((a / c - 1.0).abs() < 0.02, "factory held {a}, full {c}");
    assert!(b > 1.5 * c, "nominal held {b}, full {c}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `study limit` as a user runs it on the nominal cell: each step run's oracle (the CUSUM that
/// knows the joint and the size) beside the detectors. The oracle crosses within 2 s for every
/// offset of 0.05 deg and up; the decision-maker's (the network on the sequential statistics,
/// first in the JSON) median delay for 0.1 deg is within 2x of the oracle's on the same runs
/// (the target), and its first raise never names the wrong joint from 0.02 deg up. The report, its figures and the JSON are written; an unknown
/// cell is a usage error naming the cells there are.
#[test]
fn the_limit_study_puts_each_detector_beside_the_oracle() {
    use crate::cli::{TempDir, jw};
    let dir = TempDir::new("limit");
    let (out, json) = (dir.file("report"), dir.file("limit.json"));
    let args = [
        "study",
        "limit",
        "--cells",
        "nominal",
        // 24 runs a size: a median of 12 is too coarse for the ratio to the oracle's.
        "--runs",
        "4",
        "--pair-runs",
        "3",
        "--triple-runs",
        "2",
        "--ramp-runs",
        "0",
        "--seed",
        "41",
        "--out",
        &out,
        "--json",
        &json,
    ];
    let run = jw(&args, "");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let report = std::fs::read_to_string(format!("{out}/report.md")).unwrap();
    assert!(report.contains("## Targets, per cell") && report.contains("| nominal |"));
    for svg in ["limit_latency.svg", "limit_smallest.svg"] {
        assert!(
            std::path::Path::new(&format!("{out}/{svg}")).exists(),
            "{svg}"
        );
    }
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r["detectors"][0], "network-sequential");
    let steps = r["cells"][0]["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 5 * 6 * 4);
    assert_eq!(r["cells"][0]["pairs"].as_array().unwrap().len(), 3);
    for s in steps {
        let deg = s["deg"].as_f64().unwrap().abs();
        let decider = &s["detectors"][0];
        if deg >= 0.05 {
            assert!(s["oracle_s"].as_f64().is_some_and(|t| t <= 2.0), "{s}");
        }
        if deg >= 0.02 {
            assert_eq!(decider["wrong_first"], false, "{s}");
            assert_eq!(decider["early_raises"], 0, "{s}");
        }
        // One joint off: no second joint named beside it.
        assert_eq!(decider["wrong_drifts"], 0, "{s}");
    }
    // Two or three joints off at once: the decision-maker names each within a second, with
    // its offset (each fitted beside the others', not alone).
    assert_eq!(r["cells"][0]["triples"].as_array().unwrap().len(), 2);
    let cell = &r["cells"][0];
    let sets = cell["pairs"].as_array().unwrap().iter();
    for p in sets.chain(cell["triples"].as_array().unwrap()) {
        let all = p["detectors"][0]["all_s"].as_f64();
        assert!(all.is_some_and(|t| t <= 1.0), "{p}");
        assert_eq!(p["detectors"][0]["other_joint"], 0, "{p}");
        for (x, want) in p["detectors"][0]["offsets_deg"]
            .as_array()
            .unwrap()
            .iter()
            .zip(p["deg"].as_array().unwrap())
        {
            let (x, want) = (x.as_f64().unwrap(), want.as_f64().unwrap());
            assert!((x - want).abs() <= 0.02, "{p}");
        }
    }
    let tenth = r["figures"][0]["sizes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|z| z["deg"] == 0.1)
        .unwrap();
    let over = tenth["over_oracle"][0].as_f64().unwrap();
    assert!((0.5..=2.0).contains(&over), "{tenth}");
    // Run by run too (each delay at least one sample interval).
    let per_run = tenth["per_run_over_oracle"][0].as_f64().unwrap();
    assert!((0.5..=2.0).contains(&per_run), "{tenth}");
    assert!(report.contains("0.1 deg per run / oracle (median)"));

    let bad = jw(&["study", "limit", "--cells", "nominal,wobbly"], "");
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("wobbly") && err.contains("softer-creep"),
        "{err}"
    );
}

/// `study magnitude --healthy-hours 0` (no healthy running) is a study without a healthy
/// target, not a panic.
#[test]
fn the_magnitude_study_runs_without_healthy_running() {
    let run = crate::cli::jw(
        &[
            "study",
            "magnitude",
            "--runs",
            "1",
            "--healthy-hours",
            "0",
            "--seed",
            "43",
        ],
        "",
    );
    let (out, err) = (
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr),
    );
    assert!(run.status.success(), "{err}");
    assert!(
        out.contains("target 0.5 deg") && !out.contains("target healthy"),
        "{out}"
    );
}
