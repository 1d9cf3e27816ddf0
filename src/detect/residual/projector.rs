//! The per-sample projections as the daemon computes them: the information matrix factored once
//! (`D W D = L L^T`, with `D` the mm-per-rad to mm-per-deg scaling of the Jacobian's linear
//! rows folded in), so that a sample costs seven upper-triangular products `U = L^T` instead of
//! a full `W J` (`J_j^T W r = (U J_j) . (U r)`, `J_j^T W J_j = |U J_j|^2`). Agrees with the
//! textbook form, [`super::project`], to rounding. It takes the Jacobian's columns straight from
//! the frames, without building the matrix.

use nalgebra::{Matrix6, Rotation3, Vector3, Vector6};

use super::{PAIRS, Projection, residual};
use jointwatch_kin::fk::ChainFrames;

/// One sample in the projector's whitened coordinates: `U D^-1 r` of its residual and
/// `U J_j` of each joint's column, so that any other direction `c` (mm, deg) whitened by
/// [`Projector::whiten`] gives `c^T W r` and `c^T W J_j` as dot products.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Whitened {
    /// `U D^-1 r`.
    pub residual: [f64; 6],
    /// `U J_j` per joint (`joints[j]`), per degree.
    pub joints: [[f64; 6]; 6],
}

/// The dot product of two whitened vectors (a residual, a column, a direction).
#[inline(always)]
pub fn dot(a: &[f64; 6], b: &[f64; 6]) -> f64 {
    (0..6).map(|i| a[i] * b[i]).sum()
}

/// `U` with `U^T U = D W D`, row-major, zero below the diagonal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projector {
    u: [[f64; 6]; 6],
}

impl Projector {
    /// Factors `w`; `None` unless it is symmetric positive definite.
    pub fn new(w: &Matrix6<f64>) -> Option<Self> {
        let k = std::f64::consts::PI / 180.0;
        let d = Matrix6::from_diagonal(&Vector6::new(k, k, k, 1.0, 1.0, 1.0));
        let l = (d * w * d).cholesky()?.unpack();
        Some(Projector {
            u: std::array::from_fn(|r| {
                std::array::from_fn(|c| if c >= r { l[(c, r)] } else { 0.0 })
            }),
        })
    }

    /// `U D^-1 c` of a direction `c` (linear rows mm, angular rows deg per unit of whatever
    /// moves along it): its dot product with [`Whitened::residual`] is `c^T W r`.
    #[inline]
    pub(crate) fn whiten(&self, c: &[f64; 6]) -> [f64; 6] {
        let k_inv = 180.0 / std::f64::consts::PI;
        self.mul(&[c[0] * k_inv, c[1] * k_inv, c[2] * k_inv, c[3], c[4], c[5]])
    }

    /// `U x`.
    #[inline(always)]
    fn mul(&self, x: &[f64; 6]) -> [f64; 6] {
        std::array::from_fn(|r| {
            let mut acc = 0.0;
            for c in r..6 {
                acc += self.u[r][c] * x[c];
            }
            acc
        })
    }

    /// One sample's projections from the frames at its reported joints and its measured pose.
    /// The six Jacobian columns are laid out joint-minor (`jac[row][joint]`) so that every
    /// step below runs across the joints at once; each joint's arithmetic is the same as one
    /// column at a time.
    #[inline]
    pub fn project(
        &self,
        frames: &ChainFrames,
        position: &Vector3<f64>,
        rotation: &Rotation3<f64>,
    ) -> Projection {
        self.project_with::<false>(frames, position, rotation).0
    }

    /// [`Self::project`], and the sample whitened ([`Whitened`]).
    #[inline]
    pub(crate) fn project_whitened(
        &self,
        frames: &ChainFrames,
        position: &Vector3<f64>,
        rotation: &Rotation3<f64>,
    ) -> (Projection, Whitened) {
        self.project_with::<true>(frames, position, rotation)
    }

    #[inline(always)]
    fn project_with<const WHITENED: bool>(
        &self,
        frames: &ChainFrames,
        position: &Vector3<f64>,
        rotation: &Rotation3<f64>,
    ) -> (Projection, Whitened) {
        let r = residual(position, rotation, &frames.tool);
        // U D^-1 r: the residual's linear rows are already mm, not mm/rad.
        let ur = self.whiten(&[r[0], r[1], r[2], r[3], r[4], r[5]]);
        let mut whitened = Whitened::default();
        // The geometric Jacobian's columns (as `jacobian_from_frames`): `z_j x (p - o_j)` over
        // `z_j`.
        let p_end = frames.tool.translation.vector;
        let mut jac = [[0.0f64; 6]; 6];
        for j in 0..6 {
            let z = frames.joint[j].rotation.matrix().column(2);
            let d = p_end - frames.joint[j].translation.vector;
            jac[0][j] = z[1] * d[2] - z[2] * d[1];
            jac[1][j] = z[2] * d[0] - z[0] * d[2];
            jac[2][j] = z[0] * d[1] - z[1] * d[0];
            jac[3][j] = z[0];
            jac[4][j] = z[1];
            jac[5][j] = z[2];
        }
        // `v = U J_j` row by row, and its products, for all joints together.
        let mut p = Projection::default();
        for row in 0..6 {
            let mut v = [0.0f64; 6];
            for c in row..6 {
                for j in 0..6 {
                    v[j] += self.u[row][c] * jac[c][j];
                }
            }
            for j in 0..6 {
                p.s[j] += v[j] * ur[row];
                p.i[j] += v[j] * v[j];
            }
            for (k, &(a, b)) in PAIRS.iter().enumerate() {
                p.c[k] += v[a] * v[b];
            }
            if WHITENED {
                for j in 0..6 {
                    whitened.joints[j][row] = v[j];
                }
            }
        }
        if WHITENED {
            whitened.residual = ur;
        }
        (p, whitened)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::residual::{NoiseModel, project};
    use jointwatch_kin::RobotModel;

    #[test]
    fn agrees_with_the_textbook_form_for_a_full_covariance() {
        let m = RobotModel::ur10();
        // A correlated covariance like a commissioned baseline's.
        let mut noise = NoiseModel::isotropic(0.2, 0.05);
        noise.covariance[0][1] = 0.01;
        noise.covariance[1][0] = 0.01;
        noise.covariance[2][4] = 0.002;
        noise.covariance[4][2] = 0.002;
        noise.covariance[3][5] = -0.0006;
        noise.covariance[5][3] = -0.0006;
        let w = noise.information().unwrap();
        let projector = Projector::new(&w).unwrap();
        for k in 0..50 {
            let q: [f64; 6] = std::array::from_fn(|i| ((k * 53 + i * 71) % 300) as f64 - 150.0);
            let mut qt = q;
            qt[k % 6] += 0.3;
            let truth = m.fk(&qt);
            let (pos, rot) = (truth.translation.vector, truth.rotation);
            let want = project(&m, &w, &q, &pos, &rot);
            let got = projector.project(&m.frames(&q), &pos, &rot);
            for j in 0..6 {
                let tol = |x: f64| 1e-9 * x.abs().max(1.0);
                assert!(
                    (got.s[j] - want.s[j]).abs() < tol(want.s[j]),
                    "{got:?} {want:?}"
                );
                assert!(
                    (got.i[j] - want.i[j]).abs() < tol(want.i[j]),
                    "{got:?} {want:?}"
                );
            }
            for k in 0..PAIRS.len() {
                let tol = 1e-9 * want.i.iter().fold(1.0f64, |m, x| m.max(*x));
                assert!((got.c[k] - want.c[k]).abs() < tol, "{got:?} {want:?}");
            }
        }
        assert!(Projector::new(&Matrix6::zeros()).is_none());
    }

    #[test]
    fn the_whitened_sample_gives_the_projections_and_any_directions_terms() {
        let m = RobotModel::ur10();
        let mut noise = NoiseModel::isotropic(0.2, 0.05);
        noise.covariance[0][2] = 0.01;
        noise.covariance[2][0] = 0.01;
        let w = noise.information().unwrap();
        let projector = Projector::new(&w).unwrap();
        let q = [10.0, -100.0, 80.0, -60.0, 70.0, 20.0];
        let mut qt = q;
        qt[2] += 0.1;
        let truth = m.fk(&qt);
        let frames = m.frames(&q);
        let (pos, rot) = (truth.translation.vector, truth.rotation);
        let (p, wh) = projector.project_whitened(&frames, &pos, &rot);
        assert_eq!(p, projector.project(&frames, &pos, &rot));
        let dot = |a: &[f64; 6], b: &[f64; 6]| (0..6).map(|i| a[i] * b[i]).sum::<f64>();
        // A direction (mm, deg) against the textbook c^T W r.
        let c = [0.3, -1.0, 0.7, 0.02, 0.0, -0.01];
        let r = residual(&pos, &rot, &frames.tool);
        let cv = nalgebra::Vector6::from_column_slice(&c);
        let want = (cv.transpose() * w * r)[0];
        let got = dot(&projector.whiten(&c), &wh.residual);
        assert!(
            (got - want).abs() < 1e-9 * want.abs().max(1.0),
            "{got} {want}"
        );
        for j in 0..6 {
            assert!(
                (dot(&wh.joints[j], &wh.residual) - p.s[j]).abs() < 1e-9 * p.s[j].abs().max(1.0)
            );
            assert!((dot(&wh.joints[j], &wh.joints[j]) - p.i[j]).abs() < 1e-9 * p.i[j]);
        }
    }
}
