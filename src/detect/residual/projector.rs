//! The per-sample projections as the daemon computes them: the information matrix factored once
//! (`D W D = L L^T`, with `D` the mm-per-rad to mm-per-deg scaling of the Jacobian's linear
//! rows folded in), so that a sample costs seven upper-triangular products `U = L^T` instead of
//! a full `W J` (`J_j^T W r = (U J_j) . (U r)`, `J_j^T W J_j = |U J_j|^2`). Agrees with the
//! textbook form, [`super::project`], to rounding. It takes the Jacobian's columns straight from
//! the frames, without building the matrix.

use nalgebra::{Matrix6, Rotation3, Vector3, Vector6};

use super::{Projection, residual};
use crate::kin::fk::ChainFrames;

/// One sample's terms of a uniform growth of the links, with `g` the tool's motion per unit
/// of scale (mm): the flange's position from the base, rotations unchanged.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GrowthTerms {
    /// `g^T W r`.
    pub gr: f64,
    /// `g^T W g`.
    pub gg: f64,
    /// `g^T W J_j` per joint (deg^-1).
    pub ga: [f64; 6],
}

impl GrowthTerms {
    /// The scale's least-squares terms `[g^T W r, g^T W g]`.
    #[inline]
    pub fn alone(&self) -> [f64; 2] {
        [self.gr, self.gg]
    }

    /// The terms with joint `j`'s offset estimated beside the scale in this sample (`p` the
    /// sample's projections): the scale's information orthogonal to joint `j`'s column, so
    /// that an offset of that joint, whatever its size, moves the scale not at all.
    #[inline]
    pub fn beside_joint(&self, j: usize, p: &Projection) -> [f64; 2] {
        if p.i[j] <= 0.0 {
            return self.alone();
        }
        let k = self.ga[j] / p.i[j];
        [self.gr - k * p.s[j], self.gg - k * self.ga[j]]
    }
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

    /// `U x` (`u` for the residual: it is not scaled, so `D` is undone on it).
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

    /// [`Self::project`], and the terms of a uniform growth of the links ([`GrowthTerms`]).
    #[inline]
    pub fn project_growing(
        &self,
        frames: &ChainFrames,
        position: &Vector3<f64>,
        rotation: &Rotation3<f64>,
    ) -> (Projection, GrowthTerms) {
        self.project_with::<true>(frames, position, rotation)
    }

    #[inline(always)]
    fn project_with<const GROWTH: bool>(
        &self,
        frames: &ChainFrames,
        position: &Vector3<f64>,
        rotation: &Rotation3<f64>,
    ) -> (Projection, GrowthTerms) {
        let r = residual(position, rotation, &frames.tool);
        // U D^-1 r: the residual's linear rows are already mm, not mm/rad.
        let k_inv = 180.0 / std::f64::consts::PI;
        let rs = [r[0] * k_inv, r[1] * k_inv, r[2] * k_inv, r[3], r[4], r[5]];
        let ur = self.mul(&rs);
        let mut growth = GrowthTerms::default();
        let ug = if GROWTH {
            let g = frames.joint[6].translation.vector - frames.joint[0].translation.vector;
            let ug = self.mul(&[g.x * k_inv, g.y * k_inv, g.z * k_inv, 0.0, 0.0, 0.0]);
            let dot = |a: &[f64; 6], b: &[f64; 6]| (0..6).map(|i| a[i] * b[i]).sum::<f64>();
            growth.gr = dot(&ug, &ur);
            growth.gg = dot(&ug, &ug);
            ug
        } else {
            [0.0; 6]
        };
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
            if GROWTH {
                for j in 0..6 {
                    growth.ga[j] += v[j] * ug[row];
                }
            }
        }
        (p, growth)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::residual::{NoiseModel, project};
    use crate::kin::RobotModel;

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
        }
        assert!(Projector::new(&Matrix6::zeros()).is_none());
    }

    #[test]
    fn the_growth_beside_a_joint_ignores_that_joints_offset() {
        let m = RobotModel::ur10();
        let w = NoiseModel::isotropic(0.2, 0.05).information().unwrap();
        let projector = Projector::new(&w).unwrap();
        let q = [10.0, -100.0, 80.0, -60.0, 70.0, 20.0];
        let mut grown = m.clone();
        let scale = 3e-4;
        for j in &mut grown.joints {
            j.a_mm *= 1.0 + scale;
            j.d_mm *= 1.0 + scale;
        }
        for joint in 0..6 {
            let mut qt = q;
            qt[joint] += 0.1;
            let truth = grown.fk(&qt);
            let (p, g) = projector.project_growing(
                &m.frames(&q),
                &truth.translation.vector,
                &truth.rotation,
            );
            // Beside its joint, the scale's step is the growth (to the first order of the
            // two); taken alone, an offset of joint 2 or 3 (which moves the tool partly along
            // its reach) biases it.
            let [gr, gg] = g.beside_joint(joint, &p);
            assert!(
                (gr / gg - scale).abs() < 0.03 * scale,
                "joint {}: {}",
                joint + 1,
                gr / gg
            );
            let [ar, ag] = g.alone();
            if joint == 1 || joint == 2 {
                assert!((ar / ag - scale).abs() > 0.3 * scale, "joint {}", joint + 1);
            }
        }
    }
}
