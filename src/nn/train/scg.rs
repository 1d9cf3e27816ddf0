//! Scaled conjugate gradient (Moller 1993; MATLAB's `trainscg`): conjugate directions with a
//! Levenberg-Marquardt-like scale instead of a line search; two gradient evaluations per
//! iteration, no Hessian.

use super::{Epoch, Samples, Step, StopReason, TrainOptions};
use crate::mlp::{Dims, Scratch, backprop_into};

/// Mean squared error over all rows and outputs, and its gradient (written to `grad`).
pub(crate) fn mse_and_gradient(
    data: &Samples,
    d: Dims,
    params: &[f64],
    grad: &mut [f64],
    s: &mut Scratch,
) -> f64 {
    grad.iter_mut().for_each(|g| *g = 0.0);
    let mut sse = 0.0;
    for i in 0..data.len() {
        sse += backprop_into(params, d, data.x(i), data.t(i), s, grad);
    }
    let norm = (data.len() * d.outputs).max(1) as f64;
    grad.iter_mut().for_each(|g| *g *= 2.0 / norm);
    sse / norm
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

pub(crate) struct Scg<'a> {
    d: Dims,
    data: &'a Samples,
    min_grad: f64,
    scratch: Scratch,
    sigma0: f64,
    lambda: f64,
    lambda_bar: f64,
    success: bool,
    k: usize,
    perf: f64,
    r: Vec<f64>,
    p: Vec<f64>,
    s: Vec<f64>,
    delta: f64,
    grad: Vec<f64>,
    trial: Vec<f64>,
}

impl<'a> Scg<'a> {
    pub(crate) fn new(d: Dims, data: &'a Samples, opts: &TrainOptions, params: &[f64]) -> Self {
        let n = d.params();
        let mut scratch = Scratch::new(d);
        let mut grad = vec![0.0; n];
        let perf = mse_and_gradient(data, d, params, &mut grad, &mut scratch);
        let r: Vec<f64> = grad.iter().map(|g| -g).collect();
        Scg {
            d,
            data,
            min_grad: opts.min_grad,
            scratch,
            sigma0: 5e-5,
            lambda: 5e-7,
            lambda_bar: 0.0,
            success: true,
            k: 0,
            perf,
            p: r.clone(),
            r,
            s: vec![0.0; n],
            delta: 0.0,
            grad,
            trial: vec![0.0; n],
        }
    }
}

impl Epoch for Scg<'_> {
    fn epoch(&mut self, w: &mut [f64]) -> Step {
        let n = w.len();
        self.k += 1;
        let r_norm = dot(&self.r, &self.r).sqrt();
        if r_norm < self.min_grad {
            return Step::Stop(StopReason::MinGradient, self.perf);
        }
        let p2 = dot(&self.p, &self.p);
        if self.success {
            // Second-order information along p from a finite difference of gradients.
            let sigma = self.sigma0 / p2.sqrt();
            for i in 0..n {
                self.trial[i] = w[i] + sigma * self.p[i];
            }
            mse_and_gradient(
                self.data,
                self.d,
                &self.trial,
                &mut self.grad,
                &mut self.scratch,
            );
            for i in 0..n {
                // r = -E'(w), so E'(w + sigma p) - E'(w) = grad + r.
                self.s[i] = (self.grad[i] + self.r[i]) / sigma;
            }
            self.delta = dot(&self.p, &self.s);
        }
        let mut delta = self.delta + (self.lambda - self.lambda_bar) * p2;
        if delta <= 0.0 {
            self.lambda_bar = 2.0 * (self.lambda - delta / p2);
            delta = -delta + self.lambda * p2;
            self.lambda = self.lambda_bar;
        }
        let mu = dot(&self.p, &self.r);
        let alpha = mu / delta;
        for i in 0..n {
            self.trial[i] = w[i] + alpha * self.p[i];
        }
        let perf_new = self.data.mse(&self.trial, self.d);
        let big_delta = 2.0 * delta * (self.perf - perf_new) / (mu * mu);
        if big_delta >= 0.0 && perf_new.is_finite() {
            w.copy_from_slice(&self.trial);
            self.perf = mse_and_gradient(self.data, self.d, w, &mut self.grad, &mut self.scratch);
            let r_new: Vec<f64> = self.grad.iter().map(|g| -g).collect();
            self.lambda_bar = 0.0;
            self.success = true;
            if self.k % n == 0 {
                self.p.copy_from_slice(&r_new);
            } else {
                let beta = (dot(&r_new, &r_new) - dot(&r_new, &self.r)) / mu;
                for i in 0..n {
                    self.p[i] = r_new[i] + beta * self.p[i];
                }
            }
            self.r = r_new;
            if big_delta >= 0.75 {
                self.lambda *= 0.25;
            }
        } else {
            self.lambda_bar = self.lambda;
            self.success = false;
        }
        if big_delta < 0.25 {
            self.lambda += delta * (1.0 - big_delta) / p2;
        }
        self.lambda = self.lambda.clamp(1e-15, 1e100);
        Step::Continue(self.perf)
    }
}
