//! Section 4.2 re-run (Figs. 8-12): the inverse-kinematics method against the network, without
//! measurement error, with a constant +0.5 deg error on the third attitude angle (gamma), and
//! with random N(0.5, 0.1) error on all six pose numbers; 250 Hz, 0.5 deg faults.
//!
//! IK method: solve the analytic IK of every 10th measured pose (100 of 1000 per class), take
//! the branch nearest the commanded configuration, subtract the commanded joint angles, and
//! call the joint with the largest mean deviation faulty.

use serde::Serialize;

use crate::dataset::{DatasetSpec, MeasurementErrors};
use crate::paper::table4::{Table4Options, fit_cell};
use crate::train::evaluate;
use jointwatch_detect::score::Evaluation;
use jointwatch_feed::FeedRow;
use jointwatch_kin::rotation::wrap_deg;
use jointwatch_kin::{EulerPaper, RobotModel};
use jointwatch_nn::TrainerKind;

/// One measurement-error case.
#[derive(Debug, Clone, Serialize)]
pub struct IkCase {
    /// Short name: `none`, `gamma`, `random`.
    pub name: String,
    /// What was added to the measured poses.
    pub description: String,
    /// `mean_deviation_deg[j][k]`: with joint j+1 faulty, mean of (IK - commanded) on joint k+1.
    pub(crate) mean_deviation_deg: [[f64; 6]; 6],
    /// Joint (1..6) the IK method names for each faulty joint (largest |mean deviation|).
    pub(crate) ik_decision: [u8; 6],
    /// Faulty joints the IK method names correctly (of 6).
    pub ik_correct_joints: usize,
    /// Per-sample IK top-1 over the faulty samples (joint of the largest |deviation|).
    pub ik_sample_top1: f64,
    /// Mean deviation with the arm healthy (what measurement error alone does to IK).
    pub(crate) healthy_mean_deviation_deg: [f64; 6],
    /// Poses IK could not solve.
    pub(crate) ik_failures: usize,
    /// The network (trained on the clean database) on all rows of this case.
    pub network: Evaluation,
    /// Outputs for the joint 1 and joint 5 faults, in time order (Figs. 11, 12).
    #[serde(skip)]
    pub(crate) outputs_j1_j5: [Vec<[f64; 6]>; 2],
}

/// The whole comparison.
#[derive(Debug, Clone, Serialize)]
pub struct IkCompare {
    /// Frequency, Hz.
    pub freq_hz: f64,
    /// Fault size, deg.
    pub fault_deg: f64,
    /// Samples per class; IK uses every 10th.
    pub samples_per_class: usize,
    /// The three cases.
    pub cases: Vec<IkCase>,
    /// Mean |gamma (yaw column) deviation| caused by a joint 5 fault without measurement error,
    /// deg (the paper's Fig. 10 reports 1.95 deg).
    pub(crate) joint5_gamma_deviation_deg: f64,
    /// Seed of the noise and of the network.
    pub seed: u64,
    /// Wall time, s.
    pub seconds: f64,
}

fn pose_of(row: &FeedRow) -> jointwatch_kin::Pose {
    let p = row.pose;
    let r = EulerPaper {
        roll_deg: p[3],
        pitch_deg: p[4],
        yaw_deg: p[5],
    }
    .to_rotation();
    jointwatch_kin::Pose::from_parts(nalgebra::Translation3::new(p[0], p[1], p[2]), r)
}

// Long (83 lines): one pass over the classes accumulates the IK deviations and per-sample hits
// that the decision and the case's fields then read
fn run_case(
    name: &str,
    description: &str,
    errors: MeasurementErrors,
    seed: u64,
    model: &jointwatch_detect::model_file::ModelFile,
) -> IkCase {
    let mut spec = DatasetSpec::paper(250.0, 0.5, seed);
    spec.errors = errors;
    let rows = spec.generate().expect("valid spec");
    let n = spec.samples_per_class();
    let kin = RobotModel::ur10_paper();
    let mut mean = [[0.0; 6]; 6];
    let mut healthy = [0.0; 6];
    let mut failures = 0;
    let (mut sample_hits, mut sample_total) = (0usize, 0usize);
    for class in 0..=6usize {
        let mut sum = [0.0; 6];
        let mut count = 0usize;
        for k in (0..n).step_by(10) {
            let row = &rows[class * n + k];
            let q_cmd = row.q.expect("generated rows carry joints");
            match kin
                .ik_nearest(&pose_of(row), &q_cmd)
                .expect("ur10-paper is UR-structured")
            {
                Some(q) => {
                    let dev: [f64; 6] = std::array::from_fn(|i| wrap_deg(q[i] - q_cmd[i]));
                    for i in 0..6 {
                        sum[i] += dev[i];
                    }
                    count += 1;
                    if class > 0 {
                        let best = (0..6)
                            .max_by(|&a, &b| dev[a].abs().total_cmp(&dev[b].abs()))
                            .unwrap_or(0);
                        sample_total += 1;
                        sample_hits += usize::from(best + 1 == class);
                    }
                }
                None => failures += 1,
            }
        }
        let m: [f64; 6] = std::array::from_fn(|i| sum[i] / count.max(1) as f64);
        if class == 0 {
            healthy = m;
        } else {
            mean[class - 1] = m;
        }
    }
    let decision: [u8; 6] = std::array::from_fn(|j| {
        (0..6)
            .max_by(|&a, &b| mean[j][a].abs().total_cmp(&mean[j][b].abs()))
            .unwrap_or(0) as u8
            + 1
    });
    let net = model.mlp();
    let outputs = |class: usize| -> Vec<[f64; 6]> {
        rows[class * n..(class + 1) * n]
            .iter()
            .map(|r| {
                let y = model.predict(&net, r);
                std::array::from_fn(|k| y[k])
            })
            .collect()
    };
    IkCase {
        name: name.into(),
        description: description.into(),
        mean_deviation_deg: mean,
        ik_correct_joints: decision
            .iter()
            .enumerate()
            .filter(|(j, d)| **d as usize == j + 1)
            .count(),
        ik_decision: decision,
        ik_sample_top1: sample_hits as f64 / sample_total.max(1) as f64,
        healthy_mean_deviation_deg: healthy,
        ik_failures: failures,
        network: evaluate(model, &rows),
        outputs_j1_j5: [outputs(1), outputs(5)],
    }
}

/// Runs the comparison; the network is trained as Table IV trains its 250 Hz / 0.5 deg cell.
pub fn run(o: &Table4Options) -> IkCompare {
    let started = std::time::Instant::now();
    let (fitted, clean) = fit_cell(250.0, 0.5, TrainerKind::Lm, o);
    let n = clean.len() / 7;
    let gamma_dev = (0..n)
        .map(|k| wrap_deg(clean[5 * n + k].pose[5] - clean[k].pose[5]).abs())
        .sum::<f64>()
        / n as f64;
    let cases = vec![
        run_case(
            "none",
            "no measurement error",
            MeasurementErrors::default(),
            o.seed,
            &fitted.model,
        ),
        run_case(
            "gamma",
            "constant +0.5 deg on the third attitude angle (yaw_deg column)",
            MeasurementErrors {
                gamma_error_deg: 0.5,
                ..Default::default()
            },
            o.seed,
            &fitted.model,
        ),
        run_case(
            "random",
            "random N(0.5, 0.1) on all six pose numbers (mm, deg)",
            MeasurementErrors {
                random_error: Some((0.5, 0.1)),
                ..Default::default()
            },
            o.seed,
            &fitted.model,
        ),
    ];
    IkCompare {
        freq_hz: 250.0,
        fault_deg: 0.5,
        samples_per_class: n,
        cases,
        joint5_gamma_deviation_deg: gamma_dev,
        seed: o.seed,
        seconds: started.elapsed().as_secs_f64(),
    }
}
