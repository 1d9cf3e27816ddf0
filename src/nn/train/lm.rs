//! Levenberg-Marquardt (MATLAB's `trainlm`): Gauss-Newton steps `(J^T J + mu I) dx = -J^T e`
//! with adaptive damping.
//!
//! `J^T J` is accumulated per sample from its structure rather than from the explicit
//! Jacobian: the hidden-hidden block of one sample is `(sum_o u_o u_o^T) (x) (x~ x~^T)` (a
//! Kronecker product, u_o the output error signal back-propagated to the hidden units), the
//! hidden-output block of output o is `g_o (u_o (x) x~) h~^T`, and the output blocks are
//! `g_o^2 h~ h~^T` (outputs do not share weights). That is about six times fewer operations
//! than a rank-6 update with the dense Jacobian rows.

use nalgebra::{DMatrix, DVector};

use super::{Epoch, Samples, Step, StopReason, TrainOptions};
use crate::mlp::{Dims, forward_with};

pub(crate) struct Lm<'a> {
    d: Dims,
    data: &'a Samples,
    mu: f64,
    mu_dec: f64,
    mu_inc: f64,
    mu_max: f64,
    min_grad: f64,
    jtj: Vec<f64>,
    jte: Vec<f64>,
}

impl<'a> Lm<'a> {
    pub(crate) fn new(d: Dims, data: &'a Samples, opts: &TrainOptions) -> Self {
        let p = d.params();
        let [mu, mu_dec, mu_inc, mu_max] = opts.lm_mu;
        Lm {
            d,
            data,
            mu,
            mu_dec,
            mu_inc,
            mu_max,
            min_grad: opts.min_grad,
            jtj: vec![0.0; p * p],
            jte: vec![0.0; p],
        }
    }

    /// Fills (at least) the upper triangle of `J^T J` and `J^T e`; returns the sum of squared
    /// errors. Samples are taken in chunks; each block of `J^T J` is then one matrix product
    /// over the chunk (fast GEMM) instead of per-sample loops.
    // Long (133 lines): one chunked pass over the samples fills the GEMM block buffers and J^T e,
    // then scatters the blocks into J^T J; buffers and index layout are shared
    fn accumulate(&mut self, params: &[f64]) -> f64 {
        const CHUNK: usize = 256;
        let d = self.d;
        let (ni, nh, no) = (d.inputs, d.hidden, d.outputs);
        let (nx, nhh) = (ni + 1, nh + 1);
        let p_all = d.params();
        let p1 = d.hidden_params();
        let w2 = &params[p1..];
        let n_uu = nh * (nh + 1) / 2;
        self.jtj.iter_mut().for_each(|v| *v = 0.0);
        self.jte.iter_mut().for_each(|v| *v = 0.0);
        let mut m_a = DMatrix::<f64>::zeros(n_uu, nx * nx);
        let mut m_b: Vec<DMatrix<f64>> = (0..no).map(|_| DMatrix::zeros(nh * nx, nhh)).collect();
        let mut m_c: Vec<DMatrix<f64>> = (0..no).map(|_| DMatrix::zeros(nhh, nhh)).collect();
        let mut ua = DMatrix::<f64>::zeros(n_uu, CHUNK);
        let mut xa = DMatrix::<f64>::zeros(nx * nx, CHUNK);
        let mut qv: Vec<DMatrix<f64>> = (0..no).map(|_| DMatrix::zeros(nh * nx, CHUNK)).collect();
        let mut cv: Vec<DMatrix<f64>> = (0..no).map(|_| DMatrix::zeros(nhh, CHUNK)).collect();
        let mut h = vec![0.0; nh];
        let mut y = vec![0.0; no];
        let mut xt = vec![1.0; nx];
        let mut ht = vec![1.0; nhh];
        let mut u = vec![0.0; no * nh];
        let mut eu = vec![0.0; nh];
        let mut g = vec![0.0; no];
        let mut sse = 0.0;
        let n = self.data.len();
        let mut start = 0;
        while start < n {
            let len = CHUNK.min(n - start);
            if len < CHUNK {
                ua.fill(0.0);
                xa.fill(0.0);
                qv.iter_mut().for_each(|q| q.fill(0.0));
                cv.iter_mut().for_each(|c| c.fill(0.0));
            }
            for c in 0..len {
                let s = start + c;
                let x = self.data.x(s);
                let t = self.data.t(s);
                forward_with(params, d, x, &mut h, &mut y);
                xt[..ni].copy_from_slice(x);
                ht[..nh].copy_from_slice(&h);
                eu.iter_mut().for_each(|v| *v = 0.0);
                for o in 0..no {
                    g[o] = y[o] * (1.0 - y[o]);
                    let e = y[o] - t[o];
                    sse += e * e;
                    for k in 0..nh {
                        let uo = g[o] * w2[o * nhh + k] * h[k] * (1.0 - h[k]);
                        u[o * nh + k] = uo;
                        eu[k] += e * uo;
                    }
                    let off = p1 + o * nhh;
                    let mut col = cv[o].column_mut(c);
                    for m in 0..nhh {
                        self.jte[off + m] += e * g[o] * ht[m];
                        col[m] = g[o] * ht[m];
                    }
                }
                for k in 0..nh {
                    for i in 0..nx {
                        self.jte[k * nx + i] += eu[k] * xt[i];
                    }
                }
                let mut col = ua.column_mut(c);
                let mut idx = 0;
                for k in 0..nh {
                    for k2 in k..nh {
                        let mut acc = 0.0;
                        for o in 0..no {
                            acc += u[o * nh + k] * u[o * nh + k2];
                        }
                        col[idx] = acc;
                        idx += 1;
                    }
                }
                let mut col = xa.column_mut(c);
                for i in 0..nx {
                    for i2 in 0..nx {
                        col[i * nx + i2] = xt[i] * xt[i2];
                    }
                }
                // q_o = u_o (x) x~, so that B_o = sum_s q_o (g_o h~)^T.
                for o in 0..no {
                    let mut col = qv[o].column_mut(c);
                    for k in 0..nh {
                        let uo = u[o * nh + k];
                        for i in 0..nx {
                            col[k * nx + i] = uo * xt[i];
                        }
                    }
                }
            }
            m_a.gemm(1.0, &ua, &xa.transpose(), 1.0);
            for o in 0..no {
                let cvt = cv[o].transpose();
                m_b[o].gemm(1.0, &qv[o], &cvt, 1.0);
                m_c[o].gemm(1.0, &cv[o], &cvt, 1.0);
            }
            start += len;
        }
        // Scatter the blocks into J^T J (row-major, upper triangle complete).
        let mut idx = 0;
        for k in 0..nh {
            for k2 in k..nh {
                for i in 0..nx {
                    let row = (k * nx + i) * p_all + k2 * nx;
                    for i2 in 0..nx {
                        self.jtj[row + i2] = m_a[(idx, i * nx + i2)];
                    }
                }
                idx += 1;
            }
        }
        for o in 0..no {
            let off = p1 + o * nhh;
            for k in 0..nh {
                for i in 0..nx {
                    let row = (k * nx + i) * p_all + off;
                    for m in 0..nhh {
                        self.jtj[row + m] = m_b[o][(k * nx + i, m)];
                    }
                }
            }
            for m in 0..nhh {
                for m2 in m..nhh {
                    self.jtj[(off + m) * p_all + off + m2] = m_c[o][(m, m2)];
                }
            }
        }
        sse
    }

    fn sse(&self, params: &[f64]) -> f64 {
        self.data.mse(params, self.d) * (self.data.len() * self.d.outputs) as f64
    }
}

impl Epoch for Lm<'_> {
    fn epoch(&mut self, params: &mut [f64]) -> Step {
        let p = self.d.params();
        let norm = (self.data.len() * self.d.outputs).max(1) as f64;
        let sse = self.accumulate(params);
        let grad = 2.0 * self.jte.iter().map(|v| v * v).sum::<f64>().sqrt() / norm;
        if grad < self.min_grad {
            return Step::Stop(StopReason::MinGradient, sse / norm);
        }
        let mut a = DMatrix::<f64>::zeros(p, p);
        for r in 0..p {
            for c in r..p {
                let v = self.jtj[r * p + c];
                a[(r, c)] = v;
                a[(c, r)] = v;
            }
        }
        let rhs = -DVector::from_column_slice(&self.jte);
        let mut trial = params.to_vec();
        loop {
            let mut damped = a.clone();
            for i in 0..p {
                damped[(i, i)] += self.mu;
            }
            if let Some(ch) = damped.cholesky() {
                let dx = ch.solve(&rhs);
                for i in 0..p {
                    trial[i] = params[i] + dx[i];
                }
                let sse2 = self.sse(&trial);
                if sse2 < sse {
                    params.copy_from_slice(&trial);
                    self.mu = (self.mu * self.mu_dec).max(1e-20);
                    return Step::Continue(sse2 / norm);
                }
            }
            self.mu *= self.mu_inc;
            if self.mu > self.mu_max {
                return Step::Stop(StopReason::MuLimit, sse / norm);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::{Mlp, Scratch, backprop_into};
    use rand::SeedableRng;
    use rand::rngs::ChaCha8Rng;

    /// The structured J^T J equals the one built from explicit Jacobian rows, and J^T e equals
    /// the back-propagated gradient.
    #[test]
    fn structured_gauss_newton_matches_the_dense_jacobian() {
        let d = Dims {
            inputs: 3,
            hidden: 4,
            outputs: 2,
        };
        let net = Mlp::init(d, &mut ChaCha8Rng::seed_from_u64(1));
        let mut data = Samples::new(3, 2);
        data.push(&[0.1, -0.4, 0.8], &[1.0, 0.0]);
        data.push(&[-0.9, 0.3, 0.2], &[0.0, 1.0]);
        let mut lm = Lm::new(d, &data, &TrainOptions::new(super::super::TrainerKind::Lm));
        lm.accumulate(&net.params);
        let p = d.params();
        // Dense Jacobian of the outputs by finite differences.
        let mut dense = vec![0.0; p * p];
        let mut grad = vec![0.0; p];
        let mut scratch = Scratch::new(d);
        for s in 0..data.len() {
            backprop_into(
                &net.params,
                d,
                data.x(s),
                data.t(s),
                &mut scratch,
                &mut grad,
            );
            let mut rows = vec![vec![0.0; p]; d.outputs];
            for j in 0..p {
                let (mut a, mut b) = (net.params.clone(), net.params.clone());
                a[j] += 1e-6;
                b[j] -= 1e-6;
                let (ya, yb) = (
                    Mlp { dims: d, params: a }.forward(data.x(s)),
                    Mlp { dims: d, params: b }.forward(data.x(s)),
                );
                for o in 0..d.outputs {
                    rows[o][j] = (ya[o] - yb[o]) / 2e-6;
                }
            }
            for r in &rows {
                for i in 0..p {
                    for j in 0..p {
                        dense[i * p + j] += r[i] * r[j];
                    }
                }
            }
        }
        for i in 0..p {
            assert!((lm.jte[i] - grad[i]).abs() < 1e-12, "J^T e[{i}]");
            for j in i..p {
                let (got, want) = (lm.jtj[i * p + j], dense[i * p + j]);
                assert!((got - want).abs() < 1e-8, "J^T J[{i},{j}]: {got} vs {want}");
            }
        }
    }
}
