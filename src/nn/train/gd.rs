//! The paper's training rule (eqs. 7-8): plain gradient-descent back-propagation, one update
//! per sample, samples visited in a seeded random order each epoch, fixed learning rate, no
//! momentum.

use rand::RngExt;
use rand::rngs::ChaCha8Rng;

use super::{Epoch, Samples, Step, TrainOptions};
use crate::mlp::{Dims, Scratch, backprop_into};

pub(crate) struct Gd<'a> {
    d: Dims,
    data: &'a Samples,
    lr: f64,
    rng: ChaCha8Rng,
    order: Vec<usize>,
    grad: Vec<f64>,
    scratch: Scratch,
}

impl<'a> Gd<'a> {
    pub(crate) fn new(d: Dims, data: &'a Samples, opts: &TrainOptions, rng: ChaCha8Rng) -> Self {
        Gd {
            d,
            data,
            lr: opts.gd_learning_rate,
            rng,
            order: (0..data.len()).collect(),
            grad: vec![0.0; d.params()],
            scratch: Scratch::new(d),
        }
    }
}

impl Epoch for Gd<'_> {
    fn epoch(&mut self, params: &mut [f64]) -> Step {
        for i in (1..self.order.len()).rev() {
            let j = self.rng.random_range(0..=i);
            self.order.swap(i, j);
        }
        for &s in &self.order {
            self.grad.iter_mut().for_each(|g| *g = 0.0);
            backprop_into(
                params,
                self.d,
                self.data.x(s),
                self.data.t(s),
                &mut self.scratch,
                &mut self.grad,
            );
            for (p, g) in params.iter_mut().zip(&self.grad) {
                *p -= self.lr * g;
            }
        }
        Step::Continue(self.data.mse(params, self.d))
    }
}
