//! Kernel principal component analysis with a Gaussian kernel, as a fault detector: fitted on
//! healthy samples, it scores a new sample by its squared prediction error (SPE) in feature
//! space, and attributes a fault to a direction by reconstruction-based contribution (RBC):
//! how much of the SPE disappears when the sample is moved back along that direction.

use nalgebra::{DMatrix, SymmetricEigen};

/// A fitted KPCA model.
#[derive(Debug, Clone)]
pub struct Kpca {
    train: Vec<Vec<f64>>,
    width: f64,
    /// N x l normalised coefficients of the kept principal axes.
    alphas: DMatrix<f64>,
    col_mean: Vec<f64>,
    all_mean: f64,
    /// Components kept.
    pub(crate) components: usize,
}

fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

impl Kpca {
    /// Fits on `train` with kernel `exp(-|x - y|^2 / width)`, keeping the leading components
    /// that explain `variance_kept` of the (centred) kernel variance.
    pub fn fit(train: Vec<Vec<f64>>, width: f64, variance_kept: f64) -> Self {
        let n = train.len();
        let mut k = DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            for j in i..n {
                let v = (-sq_dist(&train[i], &train[j]) / width).exp();
                k[(i, j)] = v;
                k[(j, i)] = v;
            }
        }
        let col_mean: Vec<f64> = (0..n).map(|j| k.column(j).sum() / n as f64).collect();
        let all_mean = col_mean.iter().sum::<f64>() / n as f64;
        let mut kc = k;
        for i in 0..n {
            for j in 0..n {
                kc[(i, j)] += all_mean - col_mean[i] - col_mean[j];
            }
        }
        let eig = SymmetricEigen::new(kc);
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let total: f64 = eig.eigenvalues.iter().filter(|v| **v > 0.0).sum();
        let mut kept = Vec::new();
        let mut acc = 0.0;
        for &i in &order {
            let lambda = eig.eigenvalues[i];
            if lambda <= 1e-12 * total || acc >= variance_kept * total {
                break;
            }
            acc += lambda;
            kept.push(i);
        }
        let mut alphas = DMatrix::<f64>::zeros(n, kept.len());
        for (c, &i) in kept.iter().enumerate() {
            let s = 1.0 / eig.eigenvalues[i].sqrt();
            for r in 0..n {
                alphas[(r, c)] = eig.eigenvectors[(r, i)] * s;
            }
        }
        Kpca {
            train,
            width,
            components: kept.len(),
            alphas,
            col_mean,
            all_mean,
        }
    }

    /// The median squared distance between samples: a usual scale for the kernel width.
    pub(crate) fn median_sq_distance(x: &[Vec<f64>]) -> f64 {
        let mut d: Vec<f64> = Vec::new();
        for i in 0..x.len() {
            for j in (i + 1)..x.len() {
                d.push(sq_dist(&x[i], &x[j]));
            }
        }
        d.sort_by(f64::total_cmp);
        d.get(d.len() / 2).copied().unwrap_or(1.0).max(1e-12)
    }

    /// Squared prediction error of `x` in feature space.
    pub(crate) fn spe(&self, x: &[f64]) -> f64 {
        let n = self.train.len();
        let kt: Vec<f64> = self
            .train
            .iter()
            .map(|t| (-sq_dist(x, t) / self.width).exp())
            .collect();
        let mean_kt = kt.iter().sum::<f64>() / n as f64;
        let norm2 = 1.0 - 2.0 * mean_kt + self.all_mean;
        let mut explained = 0.0;
        for c in 0..self.components {
            let mut t = 0.0;
            for i in 0..n {
                t += self.alphas[(i, c)] * (kt[i] - self.col_mean[i] - mean_kt + self.all_mean);
            }
            explained += t * t;
        }
        (norm2 - explained).max(0.0)
    }

    /// Reconstruction-based contribution of direction `xi`: `SPE(x) - min_f SPE(x - f xi)`,
    /// the minimum searched for f in [-f_max, f_max] (a grid, then golden-section refinement).
    pub(crate) fn rbc(&self, x: &[f64], xi: &[f64], f_max: f64) -> f64 {
        let at = |f: f64| {
            let moved: Vec<f64> = x.iter().zip(xi).map(|(a, b)| a - f * b).collect();
            self.spe(&moved)
        };
        let base = at(0.0);
        let steps = 24;
        let (mut best_f, mut best) = (0.0, base);
        for s in 0..=steps {
            let f = -f_max + 2.0 * f_max * s as f64 / steps as f64;
            let v = at(f);
            if v < best {
                best = v;
                best_f = f;
            }
        }
        let h = 2.0 * f_max / steps as f64;
        let (mut a, mut b) = (best_f - h, best_f + h);
        let g = 0.618_033_988_749_895;
        for _ in 0..30 {
            let c = b - g * (b - a);
            let d = a + g * (b - a);
            if at(c) < at(d) { b = d } else { a = c }
        }
        (base - at(0.5 * (a + b)).min(best)).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spe_grows_off_the_training_curve_and_rbc_finds_the_direction() {
        // Training: points on a line y = 0 in 2-D.
        let train: Vec<Vec<f64>> = (0..100).map(|i| vec![i as f64 / 50.0 - 1.0, 0.0]).collect();
        let w = Kpca::median_sq_distance(&train) * 0.1;
        let k = Kpca::fit(train, w, 0.999);
        let on = k.spe(&[0.3, 0.0]);
        let off = k.spe(&[0.3, 0.3]);
        assert!(off > 10.0 * on.max(1e-9), "on {on} off {off}");
        let along_y = k.rbc(&[0.3, 0.3], &[0.0, 1.0], 1.0);
        let along_x = k.rbc(&[0.3, 0.3], &[1.0, 0.0], 1.0);
        assert!(
            along_y > 0.9 * off && along_x < 0.5 * along_y,
            "y {along_y} x {along_x} spe {off}"
        );
    }
}
