//! The residual view of a joint offset (docs/detection.md): the measured pose minus the
//! model's pose at the reported joints is, to first order, the Jacobian column of the faulty
//! joint times the offset. Per sample this module computes that residual and its projections
//! `J_j^T W r` and `J_j^T W J_j` on every joint's column; summed over a window they give the
//! generalized likelihood ratio statistic `T_j = (sum J_j^T W r)^2 / sum J_j^T W J_j` and the
//! offset estimate `(sum J_j^T W r) / (sum J_j^T W J_j)`.

pub mod projector;
pub mod sequential;
pub mod threshold;
pub mod wander;

use nalgebra::{Matrix6, Rotation3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use jointwatch_kin::rotation::rotation_log_deg;
use jointwatch_kin::{Joints, RobotModel};

/// The residual noise: a 6x6 covariance over (x, y, z mm; rx, ry, rz deg) in the base frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseModel {
    /// Covariance, row-major.
    pub covariance: [[f64; 6]; 6],
}

impl NoiseModel {
    /// Independent noise: `pos_sd_mm` on each position axis, `rot_sd_deg` on each rotation axis.
    pub fn isotropic(pos_sd_mm: f64, rot_sd_deg: f64) -> Self {
        let mut c = [[0.0; 6]; 6];
        for i in 0..3 {
            c[i][i] = pos_sd_mm * pos_sd_mm;
            c[i + 3][i + 3] = rot_sd_deg * rot_sd_deg;
        }
        NoiseModel { covariance: c }
    }

    /// The information matrix W (inverse covariance); `None` when singular.
    pub fn information(&self) -> Option<Matrix6<f64>> {
        let m = Matrix6::from_fn(|r, c| self.covariance[r][c]);
        m.try_inverse()
    }
}

/// One sample's projections on the six joint columns.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Projection {
    /// `J_j^T W r` per joint (deg^-1).
    pub s: [f64; 6],
    /// `J_j^T W J_j` per joint (deg^-2).
    pub i: [f64; 6],
    /// `J_a^T W J_b` per pair of joints, in `PAIRS` order (deg^-2): what two joints' offsets
    /// fitted together need beside `s` and `i`.
    pub c: [f64; 15],
}

/// The 15 pairs of joints (0-based, `a < b`), in the order of [`Projection::c`].
pub(crate) const PAIRS: [(usize, usize); 15] = {
    let mut out = [(0, 0); 15];
    let (mut a, mut k) = (0, 0);
    while a < 6 {
        let mut b = a + 1;
        while b < 6 {
            out[k] = (a, b);
            k += 1;
            b += 1;
        }
        a += 1;
    }
    out
};

impl Projection {
    /// `J_m^T W J_n`: `i` on the diagonal, `c` (in `PAIRS` order) off it.
    #[inline]
    pub fn cross(&self, m: usize, n: usize) -> f64 {
        if m == n {
            return self.i[m];
        }
        let (a, b) = (m.min(n), m.max(n));
        // The pairs of every joint before `a` (5, 4, ... of them), then `a`'s up to `b`.
        self.c[a * (11 - a) / 2 + b - a - 1]
    }

    /// Adds another projection.
    #[inline]
    pub fn add(&mut self, o: &Projection) {
        for j in 0..6 {
            self.s[j] += o.s[j];
            self.i[j] += o.i[j];
        }
        for k in 0..PAIRS.len() {
            self.c[k] += o.c[k];
        }
    }

    /// Subtracts another projection.
    #[inline]
    pub fn sub(&mut self, o: &Projection) {
        for j in 0..6 {
            self.s[j] -= o.s[j];
            self.i[j] -= o.i[j];
        }
        for k in 0..PAIRS.len() {
            self.c[k] -= o.c[k];
        }
    }

    /// The z-scores and offset estimates together, one square root and one division per
    /// joint (`r = 1 / sqrt(i)`, `z = s r`, offset `= z r`).
    #[inline]
    pub fn scores(&self) -> Scores {
        let mut sc = Scores {
            z: [0.0; 6],
            offsets: [0.0; 6],
        };
        for j in 0..6 {
            if self.i[j] > 0.0 {
                let r = 1.0 / self.i[j].sqrt();
                sc.z[j] = self.s[j] * r;
                sc.offsets[j] = sc.z[j] * r;
            }
        }
        sc
    }

    /// Signed GLRT z-scores `s_j / sqrt(i_j)` (so `T_j = z_j^2`).
    #[inline]
    pub fn z(&self) -> [f64; 6] {
        self.scores().z
    }

    /// Offset estimates `s_j / i_j`, deg.
    #[inline]
    pub fn offsets(&self) -> [f64; 6] {
        self.scores().offsets
    }

    /// The joint (0-based) with the largest statistic, and that statistic.
    #[inline]
    pub fn best(&self) -> (usize, f64) {
        best_of(&self.z())
    }
}

/// A projection's z-scores and offset estimates (0 for a joint without information).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scores {
    /// `s_j / sqrt(i_j)`.
    pub z: [f64; 6],
    /// `s_j / i_j`, deg.
    pub offsets: [f64; 6],
}

/// The joint (0-based) with the largest `z_j^2`, and that statistic.
#[inline]
pub fn best_of(z: &[f64; 6]) -> (usize, f64) {
    let mut best = (0, 0.0);
    for (j, v) in z.iter().enumerate() {
        if v * v > best.1 {
            best = (j, v * v);
        }
    }
    best
}

/// The pose residual: measured minus predicted, position in mm and rotation as the log map of
/// `R_measured R_predicted^T` in deg, both in the base frame.
#[inline]
pub fn residual(
    position: &Vector3<f64>,
    rotation: &Rotation3<f64>,
    predicted: &jointwatch_kin::Pose,
) -> Vector6<f64> {
    let dp = position - predicted.translation.vector;
    let dr = rotation_log_deg(rotation, &predicted.rotation);
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// Projects one sample: residual against `model` at the reported joints `q`, information `w`.
#[inline]
pub fn project(
    model: &RobotModel,
    w: &Matrix6<f64>,
    q: &Joints,
    position: &Vector3<f64>,
    rotation: &Rotation3<f64>,
) -> Projection {
    project_frames(&model.frames(q), w, position, rotation)
}

/// [`project`] from the frames at the reported joints: the textbook form, `(D J)^T W r` with
/// the full `W J` product (the daemon uses the factored [`projector::Projector`]).
#[inline]
pub(crate) fn project_frames(
    frames: &jointwatch_kin::fk::ChainFrames,
    w: &Matrix6<f64>,
    position: &Vector3<f64>,
    rotation: &Rotation3<f64>,
) -> Projection {
    let r = residual(position, rotation, &frames.tool);
    let mut jac = jointwatch_kin::jacobian::jacobian_from_frames(frames);
    let k = std::f64::consts::PI / 180.0;
    for c in 0..6 {
        for row in 0..3 {
            jac[(row, c)] *= k;
        }
    }
    let wr = w * r;
    let wj = w * jac;
    let mut p = Projection::default();
    for j in 0..6 {
        let col = jac.column(j);
        p.s[j] = col.dot(&wr);
        p.i[j] = col.dot(&wj.column(j));
    }
    for (k, &(a, b)) in PAIRS.iter().enumerate() {
        p.c[k] = jac.column(a).dot(&wj.column(b));
    }
    p
}

/// The residual noise of healthy rows (with joints) against `model`: their sample covariance.
/// `None` with fewer than 50 such rows.
pub fn noise_from_rows<'a>(
    model: &RobotModel,
    rows: impl IntoIterator<Item = &'a jointwatch_feed::FeedRow>,
) -> Option<NoiseModel> {
    let mut rs: Vec<Vector6<f64>> = Vec::new();
    for row in rows {
        let (Some(q), Some(0)) = (row.q, row.label.or(Some(0))) else {
            continue;
        };
        let rot = jointwatch_kin::EulerPaper {
            roll_deg: row.pose[3],
            pitch_deg: row.pose[4],
            yaw_deg: row.pose[5],
        }
        .to_rotation();
        let pos = Vector3::new(row.pose[0], row.pose[1], row.pose[2]);
        rs.push(residual(&pos, &rot, &model.fk(&q)));
    }
    if rs.len() < 50 {
        return None;
    }
    let n = rs.len() as f64;
    let mean = rs.iter().fold(Vector6::zeros(), |a, r| a + r) / n;
    let mut c = [[0.0; 6]; 6];
    for r in &rs {
        let d = r - mean;
        for a in 0..6 {
            for b in 0..6 {
                c[a][b] += d[a] * d[b] / (n - 1.0);
            }
        }
    }
    Some(NoiseModel { covariance: c })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_known_offset_is_recovered_on_its_joint() {
        let m = RobotModel::ur10();
        let w = NoiseModel::isotropic(0.2, 0.05).information().unwrap();
        let q = [10.0, -70.0, 80.0, -100.0, 70.0, 30.0];
        for j in 0..6 {
            let mut qt = q;
            qt[j] += 0.1;
            let truth = m.fk(&qt);
            let p = project(&m, &w, &q, &truth.translation.vector, &truth.rotation);
            let (best, t) = p.best();
            assert_eq!(best, j, "joint {}: z {:?}", j + 1, p.z());
            assert!(
                (p.offsets()[j] - 0.1).abs() < 2e-3,
                "joint {}: {}",
                j + 1,
                p.offsets()[j]
            );
            assert!(t > 1.0);
        }
    }
}
