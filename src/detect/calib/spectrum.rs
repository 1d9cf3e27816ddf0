//! What a recording can identify: the eigen-decomposition of the column-scaled normal matrix
//! (eigenvalues below [`RANK_TOL`] of the largest are dependent directions), the same on
//! generic configurations for the dependencies no recording resolves, the groups of parameters
//! those couple, the joints behind a direction, and how uncertain a fitted model's pose is
//! where the arm works.

use nalgebra::{DMatrix, DVector, Matrix6, SymmetricEigen, Vector6};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

use super::ident::jacobian;
use super::params::Param;
use super::track::JointTrack;
use jointwatch_kin::gravity::gravity_torques;
use jointwatch_kin::{Joints, LinkMasses, Payload, RobotModel};

/// Gravity's torque on each joint at `q` with the UR10's published masses carrying `payload`:
/// the loads a compliance column is scaled by where only configurations are drawn.
fn nominal_load(model: &RobotModel, q: &Joints, payload: &Payload) -> Joints {
    gravity_torques(&model.frames(q), &LinkMasses::ur10(), payload)
}

/// Eigenvalues of the scaled normal matrix below this share of the largest are dependent
/// directions.
pub(crate) const RANK_TOL: f64 = 1e-10;
/// Two parameters are reported as one dependent group when the projector onto the unidentified
/// directions couples them by more than this.
const COUPLING: f64 = 0.05;

/// The column-scaled normal matrix's eigen-decomposition.
pub(super) struct Spectrum {
    scale: DVector<f64>,
    pub(super) eig: SymmetricEigen<f64, nalgebra::Dyn>,
    lambda_max: f64,
}

impl Spectrum {
    pub(super) fn of(a: &DMatrix<f64>) -> Self {
        let np = a.nrows();
        let scale = DVector::from_fn(np, |i, _| {
            let d = a[(i, i)];
            if d > 0.0 { d.sqrt() } else { 1.0 }
        });
        let scaled = DMatrix::from_fn(np, np, |i, j| a[(i, j)] / (scale[i] * scale[j]));
        let eig = SymmetricEigen::new(scaled);
        let lambda_max = eig.eigenvalues.iter().copied().fold(0.0, f64::max);
        Spectrum {
            scale,
            eig,
            lambda_max,
        }
    }

    pub(super) fn identified(&self, k: usize) -> bool {
        self.eig.eigenvalues[k] > RANK_TOL * self.lambda_max
    }

    pub(super) fn rank(&self) -> usize {
        (0..self.eig.eigenvalues.len())
            .filter(|&k| self.identified(k))
            .count()
    }

    /// The damped step in the identified directions.
    pub(super) fn step(&self, b: &DVector<f64>, mu: f64) -> DVector<f64> {
        let bs = b.component_div(&self.scale);
        let mut d = DVector::zeros(b.len());
        for k in 0..self.eig.eigenvalues.len() {
            if !self.identified(k) {
                continue;
            }
            let v = self.eig.eigenvectors.column(k);
            d += v * (v.dot(&bs) / (self.eig.eigenvalues[k] + mu * self.lambda_max));
        }
        d.component_div(&self.scale)
    }

    /// The covariance of the estimate (whitened residuals: unit noise).
    pub(super) fn covariance(&self) -> DMatrix<f64> {
        let np = self.scale.len();
        let mut c = DMatrix::zeros(np, np);
        for k in 0..np {
            if !self.identified(k) {
                continue;
            }
            let v = self.eig.eigenvectors.column(k);
            c += v * v.transpose() / self.eig.eigenvalues[k];
        }
        DMatrix::from_fn(np, np, |i, j| c[(i, j)] / (self.scale[i] * self.scale[j]))
    }

    /// The projector onto the unidentified directions (scaled space).
    pub(super) fn null_projector(&self) -> DMatrix<f64> {
        let np = self.scale.len();
        let mut p = DMatrix::zeros(np, np);
        for k in 0..np {
            if self.identified(k) {
                continue;
            }
            let v = self.eig.eigenvectors.column(k);
            p += v * v.transpose();
        }
        p
    }
}

/// Joints (1-based) sorted by their share of the given directions (scaled-space vectors),
/// the leading ones that make up most of it, as "2, 3".
pub(super) fn joints_of(params: &[Param], dirs: &[DVector<f64>]) -> String {
    let mut share = [0.0f64; 7];
    for v in dirs {
        for (k, p) in params.iter().enumerate() {
            share[p.joint().unwrap_or(0)] += v[k] * v[k];
        }
    }
    let total: f64 = share[1..].iter().sum();
    let mut idx: Vec<usize> = (1..=6).collect();
    idx.sort_by(|a, b| share[*b].total_cmp(&share[*a]));
    let mut out = Vec::new();
    let mut acc = 0.0;
    for j in idx {
        if acc >= 0.7 * total || share[j] <= 0.0 {
            break;
        }
        acc += share[j];
        out.push(j.to_string());
    }
    if out.is_empty() {
        "none (base and tool)".into()
    } else {
        out.join(", ")
    }
}

/// Generic configurations (the arm's every joint anywhere): what no recording can identify.
pub(super) fn structural_spectrum(
    model: &RobotModel,
    params: &[Param],
    u: &Matrix6<f64>,
) -> Spectrum {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_ca11);
    // Every other configuration with a 5 kg payload off the flange's axis.
    let load = Payload {
        mass_kg: 5.0,
        cog_mm: [20.0, 30.0, 80.0],
    };
    let obs: Vec<(Joints, Joints)> = (0..400)
        .map(|k| {
            let q: Joints = std::array::from_fn(|_| rng.random_range(-175.0..175.0));
            let p = if k % 2 == 0 { Payload::NONE } else { load };
            (q, nominal_load(model, &q, &p))
        })
        .collect();
    spectrum_at(model, params, u, obs.into_iter())
}

/// The scaled normal matrix's spectrum of a set of configurations with their joints' loads
/// (no delay column).
pub(super) fn spectrum_at(
    model: &RobotModel,
    params: &[Param],
    u: &Matrix6<f64>,
    configs: impl Iterator<Item = (Joints, Joints)>,
) -> Spectrum {
    let np = params.len();
    let mut a = DMatrix::<f64>::zeros(np, np);
    let mut cols = vec![[0.0; 6]; np];
    let mut h = DMatrix::<f64>::zeros(6, np);
    for (q, load) in configs {
        jacobian(model, &q, &[0.0; 6], &load, params, &mut cols);
        for (c, col) in cols.iter().enumerate() {
            h.set_column(c, &(u * Vector6::from_column_slice(col)));
        }
        a += h.transpose() * &h;
    }
    Spectrum::of(&a)
}

/// Groups of parameters coupled by a null projector.
pub(super) fn groups(params: &[Param], p: &DMatrix<f64>) -> Vec<Vec<String>> {
    let np = params.len();
    let mut group: Vec<Option<usize>> = vec![None; np];
    let mut out: Vec<Vec<usize>> = Vec::new();
    for i in 0..np {
        if p[(i, i)] <= COUPLING || group[i].is_some() {
            continue;
        }
        let g = out.len();
        let mut members = vec![i];
        group[i] = Some(g);
        let mut k = 0;
        while k < members.len() {
            let m = members[k];
            for j in 0..np {
                if group[j].is_none() && p[(j, j)] > COUPLING && p[(m, j)].abs() > COUPLING {
                    group[j] = Some(g);
                    members.push(j);
                }
            }
            k += 1;
        }
        members.sort_unstable();
        out.push(members);
    }
    out.into_iter()
        .map(|g| g.into_iter().map(|i| params[i].name()).collect())
        .collect()
}

/// The largest standard deviation (noise sigmas) of the fitted model's pose over
/// configurations drawn within each joint's recorded range, carrying `payload` (the heaviest
/// the recording carried).
pub(super) fn worst_prediction(
    model: &RobotModel,
    params: &[Param],
    u: &Matrix6<f64>,
    cov: &DMatrix<f64>,
    track: &JointTrack,
    payload: &Payload,
) -> f64 {
    let bounds = track.bounds();
    let mut rng = ChaCha8Rng::seed_from_u64(0x9e7d_1c70);
    let np = params.len();
    let mut cols = vec![[0.0; 6]; np];
    let mut h = DMatrix::<f64>::zeros(6, np);
    let mut worst: f64 = 0.0;
    for _ in 0..300 {
        let q: Joints = std::array::from_fn(|i| {
            let (lo, hi) = bounds[i];
            if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            }
        });
        let load = nominal_load(model, &q, payload);
        jacobian(model, &q, &[0.0; 6], &load, params, &mut cols);
        for (c, col) in cols.iter().enumerate() {
            let col = if params[c] == Param::Delay {
                [0.0; 6]
            } else {
                *col
            };
            h.set_column(c, &(u * Vector6::from_column_slice(&col)));
        }
        let v = &h * cov * h.transpose();
        for r in 0..6 {
            worst = worst.max(v[(r, r)].max(0.0).sqrt());
        }
    }
    worst
}
