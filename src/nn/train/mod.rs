//! Supervised training of an [`Mlp`]: samples, the seeded 70/15/15 split, and the loop every
//! trainer shares (validation after each epoch, stop after `max_fail` rises in a row, keep the
//! best-validation weights). The trainers themselves are in `gd`, `lm` and `scg`.

mod gd;
mod lm;
mod scg;

use std::time::Instant;

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use super::mlp::{Dims, Mlp, forward_with};

/// Rows of inputs (already scaled) and targets, row-major.
#[derive(Debug, Clone, Default)]
pub struct Samples {
    /// Inputs per row.
    pub inputs: usize,
    /// Targets per row.
    pub outputs: usize,
    /// `n x inputs`.
    pub x: Vec<f64>,
    /// `n x outputs`.
    pub t: Vec<f64>,
}

impl Samples {
    /// Empty samples of the given widths.
    pub fn new(inputs: usize, outputs: usize) -> Self {
        Samples {
            inputs,
            outputs,
            x: Vec::new(),
            t: Vec::new(),
        }
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.x.len() / self.inputs.max(1)
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Appends one row.
    pub fn push(&mut self, x: &[f64], t: &[f64]) {
        self.x.extend_from_slice(x);
        self.t.extend_from_slice(t);
    }

    /// Inputs of row `i`.
    pub fn x(&self, i: usize) -> &[f64] {
        &self.x[i * self.inputs..(i + 1) * self.inputs]
    }

    /// Targets of row `i`.
    pub fn t(&self, i: usize) -> &[f64] {
        &self.t[i * self.outputs..(i + 1) * self.outputs]
    }

    /// The rows at `idx`, in that order.
    pub fn subset(&self, idx: &[usize]) -> Samples {
        let mut s = Samples::new(self.inputs, self.outputs);
        for &i in idx {
            s.push(self.x(i), self.t(i));
        }
        s
    }

    /// Mean squared error of a parameter vector over all rows (mean over rows and outputs).
    pub fn mse(&self, params: &[f64], d: Dims) -> f64 {
        let mut h = vec![0.0; d.hidden];
        let mut y = vec![0.0; d.outputs];
        let mut sse = 0.0;
        for i in 0..self.len() {
            forward_with(params, d, self.x(i), &mut h, &mut y);
            sse += y
                .iter()
                .zip(self.t(i))
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>();
        }
        sse / (self.len() * self.outputs).max(1) as f64
    }
}

/// Row indices of the training, validation and test parts.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Split {
    /// Training rows.
    pub train: Vec<usize>,
    /// Validation rows (early stopping).
    pub val: Vec<usize>,
    /// Test rows (never seen by training).
    pub test: Vec<usize>,
}

impl Split {
    /// A seeded random split of `n` rows, 70 / 15 / 15 (MATLAB's `dividerand` proportions).
    pub fn random(n: usize, seed: u64) -> Self {
        let mut idx: Vec<usize> = (0..n).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for i in (1..n).rev() {
            let j = rng.random_range(0..=i);
            idx.swap(i, j);
        }
        let n_train = (n as f64 * 0.70).round() as usize;
        let n_val = (n as f64 * 0.15).round() as usize;
        let test = idx.split_off(n_train + n_val);
        let val = idx.split_off(n_train);
        Split {
            train: idx,
            val,
            test,
        }
    }
}

/// Which optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrainerKind {
    /// Levenberg-Marquardt (MATLAB's `trainlm`).
    Lm,
    /// Scaled conjugate gradient (MATLAB's `trainscg`).
    Scg,
    /// The paper's plain gradient-descent back-propagation, per sample (eqs. 7-8).
    Gd,
}

impl jointwatch_util::named::Named for TrainerKind {
    const ALL: &'static [Self] = &[TrainerKind::Lm, TrainerKind::Scg, TrainerKind::Gd];

    fn name(self) -> &'static str {
        match self {
            TrainerKind::Lm => "lm",
            TrainerKind::Scg => "scg",
            TrainerKind::Gd => "gd",
        }
    }
}

/// Training settings. Defaults follow MATLAB's where the paper is silent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    /// The optimiser.
    pub trainer: TrainerKind,
    /// Epoch limit.
    pub max_epochs: usize,
    /// Stop after this many validation rises in a row.
    pub max_fail: usize,
    /// Stop when the gradient norm falls below this.
    pub(crate) min_grad: f64,
    /// Stop when the training MSE reaches this.
    pub(crate) goal: f64,
    /// Levenberg-Marquardt initial damping, decrease and increase factors, and limit.
    pub(crate) lm_mu: [f64; 4],
    /// Learning rate of plain gradient descent.
    pub gd_learning_rate: f64,
}

impl TrainOptions {
    /// Defaults for a trainer.
    pub fn new(trainer: TrainerKind) -> Self {
        TrainOptions {
            trainer,
            max_epochs: match trainer {
                TrainerKind::Lm => 1000,
                TrainerKind::Scg => 5000,
                TrainerKind::Gd => 2000,
            },
            max_fail: 6,
            min_grad: match trainer {
                TrainerKind::Lm => 1e-7,
                _ => 1e-9,
            },
            goal: 0.0,
            lm_mu: [1e-3, 0.1, 10.0, 1e10],
            gd_learning_rate: 0.5,
        }
    }
}

/// Why training ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The epoch limit was reached.
    MaxEpochs,
    /// Validation error rose `max_fail` times in a row.
    ValidationStop,
    /// The gradient became too small.
    MinGradient,
    /// Levenberg-Marquardt damping exceeded its limit.
    MuLimit,
    /// The performance goal was met.
    Goal,
}

/// One epoch's figures, for progress output.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct EpochInfo {
    /// Epoch number (1-based).
    pub epoch: usize,
    /// Training MSE after the epoch.
    pub train_mse: f64,
    /// Validation MSE after the epoch.
    pub val_mse: f64,
}

/// What a trainer's epoch reports to the loop.
pub(crate) enum Step {
    /// Training MSE after the step.
    Continue(f64),
    /// Stop before or after a step, with the training MSE at that point.
    Stop(StopReason, f64),
}

/// A trainer: one epoch at a time on the training rows.
pub(crate) trait Epoch {
    fn epoch(&mut self, params: &mut [f64]) -> Step;
}

/// The result of training.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainOutcome {
    /// The best-validation network.
    #[serde(skip)]
    pub net: Option<Mlp>,
    /// Epoch of the best validation error (0 = the initial weights).
    pub best_epoch: usize,
    /// Epochs run.
    pub epochs: usize,
    /// Why it stopped.
    pub stop: StopReason,
    /// Training MSE at the best epoch.
    pub train_mse: f64,
    /// Validation MSE at the best epoch.
    pub val_mse: f64,
    /// Wall time of the training loop.
    pub seconds: f64,
}

/// Trains a freshly initialised network of `dims` (seeded) on `train`, early-stopping on `val`.
pub fn train(
    dims: Dims,
    train: &Samples,
    val: &Samples,
    opts: &TrainOptions,
    seed: u64,
    progress: &mut dyn FnMut(&EpochInfo),
) -> TrainOutcome {
    let started = Instant::now();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut net = Mlp::init(dims, &mut rng);
    let mut trainer: Box<dyn Epoch + '_> = match opts.trainer {
        TrainerKind::Lm => Box::new(lm::Lm::new(dims, train, opts)),
        TrainerKind::Scg => Box::new(scg::Scg::new(dims, train, opts, &net.params)),
        TrainerKind::Gd => Box::new(gd::Gd::new(dims, train, opts, rng)),
    };
    let mut best = net.params.clone();
    let mut best_val = val.mse(&net.params, dims);
    let mut best_train = train.mse(&net.params, dims);
    let mut best_epoch = 0;
    let mut fails = 0;
    let mut stop = StopReason::MaxEpochs;
    let mut epochs = 0;
    for epoch in 1..=opts.max_epochs {
        let (train_mse, halt) = match trainer.epoch(&mut net.params) {
            Step::Continue(m) => (m, None),
            Step::Stop(r, m) => (m, Some(r)),
        };
        epochs = epoch;
        let val_mse = if val.is_empty() {
            train_mse
        } else {
            val.mse(&net.params, dims)
        };
        progress(&EpochInfo {
            epoch,
            train_mse,
            val_mse,
        });
        if val_mse < best_val {
            best_val = val_mse;
            best_train = train_mse;
            best.copy_from_slice(&net.params);
            best_epoch = epoch;
            fails = 0;
        } else if val_mse > best_val {
            // As MATLAB: an unchanged validation error is not a failure.
            fails += 1;
        }
        if let Some(r) = halt {
            stop = r;
            break;
        }
        if fails >= opts.max_fail {
            stop = StopReason::ValidationStop;
            break;
        }
        if train_mse <= opts.goal {
            stop = StopReason::Goal;
            break;
        }
    }
    net.params = best;
    TrainOutcome {
        net: Some(net),
        best_epoch,
        epochs,
        stop,
        train_mse: best_train,
        val_mse: best_val,
        seconds: started.elapsed().as_secs_f64(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small two-class problem every trainer must learn.
    fn toy() -> (Samples, Samples) {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut tr = Samples::new(2, 1);
        let mut va = Samples::new(2, 1);
        for i in 0..400 {
            let x = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            let t = [if x[0] * x[0] + x[1] * x[1] < 0.5 {
                1.0
            } else {
                0.0
            }];
            if i % 5 == 0 {
                va.push(&x, &t)
            } else {
                tr.push(&x, &t)
            }
        }
        (tr, va)
    }

    #[test]
    fn split_is_seeded_and_complete() {
        let a = Split::random(1000, 1);
        assert_eq!(a, Split::random(1000, 1));
        assert_ne!(a, Split::random(1000, 2));
        assert_eq!((a.train.len(), a.val.len(), a.test.len()), (700, 150, 150));
        let mut all: Vec<usize> = a
            .train
            .iter()
            .chain(&a.val)
            .chain(&a.test)
            .copied()
            .collect();
        all.sort();
        assert_eq!(all, (0..1000).collect::<Vec<_>>());
    }

    #[test]
    fn every_trainer_learns_a_disc_and_is_deterministic() {
        let (tr, va) = toy();
        let dims = Dims {
            inputs: 2,
            hidden: 8,
            outputs: 1,
        };
        for kind in [TrainerKind::Lm, TrainerKind::Scg, TrainerKind::Gd] {
            let mut opts = TrainOptions::new(kind);
            opts.max_epochs = if kind == TrainerKind::Gd { 400 } else { 200 };
            opts.max_fail = 50;
            let a = train(dims, &tr, &va, &opts, 11, &mut |_| {});
            let b = train(dims, &tr, &va, &opts, 11, &mut |_| {});
            assert_eq!(a.net, b.net, "{kind:?} is not deterministic");
            let start = va.mse(
                &Mlp::init(dims, &mut ChaCha8Rng::seed_from_u64(11)).params,
                dims,
            );
            assert!(
                a.val_mse < 0.05 && a.val_mse < start / 3.0,
                "{kind:?}: val mse {} (start {start})",
                a.val_mse
            );
        }
    }
}
