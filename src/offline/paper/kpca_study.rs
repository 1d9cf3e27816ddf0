//! Fig. 7 re-run: kernel PCA fitted on healthy poses, each joint's contribution when each joint
//! carries a 1 deg offset, beside the network, on the same test rows (250 Hz).
//!
//! The paper does not say how its KPCA turns into a per-joint "comprehensive contribution
//! rate". Here it is the reconstruction-based contribution of each joint's fault direction
//! (the pose change a unit offset of that joint causes at the commanded configuration),
//! normalised to sum to one. The KPCA is fitted on the healthy rows of the network's training
//! part, its SPE limit (99%) set on the healthy rows of the validation part, and both methods are
//! scored on the test part.

use serde::Serialize;

use crate::kpca::Kpca;
use crate::paper::table4::{Table4Options, fit_cell};
use crate::train::evaluate;
use jointwatch_detect::features::FeatureSpec;
use jointwatch_detect::score::Evaluation;
use jointwatch_feed::FeedRow;
use jointwatch_kin::{EulerPaper, RobotModel};
use jointwatch_nn::TrainerKind;

/// The study's figures.
#[derive(Debug, Clone, Serialize)]
pub struct KpcaStudy {
    /// Frequency, Hz.
    pub freq_hz: f64,
    /// Fault size, deg.
    pub fault_deg: f64,
    /// Healthy rows the KPCA was fitted on.
    pub(crate) fit_rows: usize,
    /// Principal components kept (99% of kernel variance).
    pub(crate) components: usize,
    /// Kernel width relative to the median squared distance.
    pub(crate) width_factor: f64,
    /// `contribution[j][k]`: mean contribution rate of joint k+1 with joint j+1 faulty.
    pub contribution: [[f64; 6]; 6],
    /// Joint (1..6) of the largest mean contribution, per faulty joint.
    pub kpca_decision: [u8; 6],
    /// Share of faulty test rows whose largest contribution is the faulty joint.
    pub kpca_top1_faulty: f64,
    /// Share of test rows of each class (0 = healthy) with SPE above the 99% limit.
    pub spe_detection: [f64; 7],
    /// The network on the same test rows.
    pub network: Evaluation,
    /// Network top-1 over the faulty test rows only (comparable to `kpca_top1_faulty`).
    pub network_top1_faulty: f64,
    /// Wall time, s.
    pub seconds: f64,
}

fn features(
    spec: &FeatureSpec,
    pose: &jointwatch_kin::Pose,
    mean: &[f64; 6],
    sd: &[f64; 6],
) -> Vec<f64> {
    let e = EulerPaper::from_rotation(&pose.rotation);
    let t = pose.translation.vector;
    let row = FeedRow {
        t_s: 0.0,
        pose: [t.x, t.y, t.z, e.roll_deg, e.pitch_deg, e.yaw_deg],
        q: None,
        joints_t_s: None,
        label: None,
        fault_deg: None,
        signals: jointwatch_feed::ControllerSignals::NONE,
    };
    let mut f = vec![0.0; 6];
    spec.compute(&row, &mut f);
    (0..6).map(|i| (f[i] - mean[i]) / sd[i]).collect()
}

fn row_features(spec: &FeatureSpec, row: &FeedRow, mean: &[f64; 6], sd: &[f64; 6]) -> Vec<f64> {
    let mut f = vec![0.0; 6];
    spec.compute(row, &mut f);
    (0..6).map(|i| (f[i] - mean[i]) / sd[i]).collect()
}

/// Runs the study at 250 Hz with 1 deg offsets (the paper's Fig. 7 uses 1 deg).
// Long (103 lines): one pipeline over the shared split, scaling and fitted KPCA: fit, SPE limit,
// the test loop accumulating contributions and hits, then the network on the same rows
pub fn run(o: &Table4Options) -> KpcaStudy {
    let started = std::time::Instant::now();
    let (freq, fault) = (250.0, 1.0);
    let (fitted, rows) = fit_cell(freq, fault, TrainerKind::Lm, o);
    let split = &fitted.split;
    let healthy_fit: Vec<&FeedRow> = split
        .train
        .iter()
        .map(|&i| &rows[i])
        .filter(|r| r.label == Some(0))
        .collect();
    let spec = FeatureSpec::fit_pose_euler(healthy_fit.iter().copied());
    let raw: Vec<Vec<f64>> = healthy_fit
        .iter()
        .map(|r| row_features(&spec, r, &[0.0; 6], &[1.0; 6]))
        .collect();
    let mean: [f64; 6] =
        std::array::from_fn(|c| raw.iter().map(|v| v[c]).sum::<f64>() / raw.len() as f64);
    let sd: [f64; 6] = std::array::from_fn(|c| {
        (raw.iter().map(|v| (v[c] - mean[c]).powi(2)).sum::<f64>() / raw.len() as f64)
            .sqrt()
            .max(1e-9)
    });
    let fit_x: Vec<Vec<f64>> = healthy_fit
        .iter()
        .map(|r| row_features(&spec, r, &mean, &sd))
        .collect();
    let width_factor = 0.05;
    let width = Kpca::median_sq_distance(&fit_x) * width_factor;
    let kpca = Kpca::fit(fit_x, width, 0.99);
    let mut limit_spe: Vec<f64> = split
        .val
        .iter()
        .map(|&i| &rows[i])
        .filter(|r| r.label == Some(0))
        .map(|r| kpca.spe(&row_features(&spec, r, &mean, &sd)))
        .collect();
    limit_spe.sort_by(f64::total_cmp);
    let limit = limit_spe[((limit_spe.len() as f64 * 0.99) as usize).min(limit_spe.len() - 1)];
    let kin = RobotModel::ur10_paper();
    let mut contribution = [[0.0; 6]; 6];
    let mut counts = [0usize; 7];
    let mut detected = [0usize; 7];
    let (mut hits, mut faulty) = (0usize, 0usize);
    for &i in &split.test {
        let row = &rows[i];
        let class = row.label.unwrap_or(0) as usize;
        let x = row_features(&spec, row, &mean, &sd);
        counts[class] += 1;
        if kpca.spe(&x) > limit {
            detected[class] += 1;
        }
        if class == 0 {
            continue;
        }
        let q = row.q.expect("generated rows carry joints");
        let rbc: [f64; 6] = std::array::from_fn(|j| {
            let (mut qp, mut qm) = (q, q);
            qp[j] += 0.5;
            qm[j] -= 0.5;
            let fp = features(&spec, &kin.fk(&qp), &mean, &sd);
            let fm = features(&spec, &kin.fk(&qm), &mean, &sd);
            let xi: Vec<f64> = fp.iter().zip(&fm).map(|(a, b)| a - b).collect();
            kpca.rbc(&x, &xi, 3.0)
        });
        let total: f64 = rbc.iter().sum::<f64>().max(1e-300);
        for k in 0..6 {
            contribution[class - 1][k] += rbc[k] / total;
        }
        let best = (0..6)
            .max_by(|&a, &b| rbc[a].total_cmp(&rbc[b]))
            .unwrap_or(0);
        hits += usize::from(best + 1 == class);
        faulty += 1;
    }
    for j in 0..6 {
        for k in 0..6 {
            contribution[j][k] /= counts[j + 1].max(1) as f64;
        }
    }
    let kpca_decision: [u8; 6] = std::array::from_fn(|j| {
        (0..6)
            .max_by(|&a, &b| contribution[j][a].total_cmp(&contribution[j][b]))
            .unwrap_or(0) as u8
            + 1
    });
    let network = evaluate(&fitted.model, split.test.iter().map(|&i| &rows[i]));
    let net_hits: u64 = (1..7).map(|c| network.confusion[c][c]).sum();
    KpcaStudy {
        freq_hz: freq,
        fault_deg: fault,
        fit_rows: healthy_fit.len(),
        components: kpca.components,
        width_factor,
        contribution,
        kpca_decision,
        kpca_top1_faulty: hits as f64 / faulty.max(1) as f64,
        spe_detection: std::array::from_fn(|c| detected[c] as f64 / counts[c].max(1) as f64),
        network_top1_faulty: net_hits as f64 / faulty.max(1) as f64,
        network,
        seconds: started.elapsed().as_secs_f64(),
    }
}
