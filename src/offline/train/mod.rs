//! From labelled feed rows to a trained model file: fit the features and scaling on the
//! training part of a seeded 70/15/15 split, train, score every part. The paper's pose network
//! (`pose`) and the residual-window network ([`residual`]) share the split, the scaling and
//! the restarts kept here; [`evaluate`] scores either kind.

mod evaluate;
mod pose;
pub mod residual;

pub use evaluate::evaluate;
pub use pose::fit_pose_model;

use jointwatch_detect::model_file::{ModelFile, Training};
use jointwatch_nn::train::{EpochInfo, TrainOptions, TrainOutcome, train};
use jointwatch_nn::{Dims, MinMax, Samples, Split};

/// What to train.
#[derive(Debug, Clone)]
pub struct FitConfig {
    /// Model name.
    pub name: String,
    /// Hidden units (13 in the paper).
    pub hidden: usize,
    /// Trainer settings.
    pub options: TrainOptions,
    /// Seed of the initial weights.
    pub seed: u64,
    /// Seed of the split.
    pub split_seed: u64,
    /// Initialisations to try (seeds `seed`, `seed + 1`, ...); the one with the lowest
    /// validation error is kept. At least 1.
    pub restarts: usize,
    /// Stop trying further initialisations once the validation MSE is at or below this.
    pub good_enough_val_mse: f64,
}

/// Why fitting cannot start.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// Rows without labels cannot be trained on.
    #[error(
        "training data has no 'label' column (row {0}); train needs labelled data, e.g. from `jointwatch dataset`"
    )]
    Unlabelled(usize),
    /// Too few rows for a 70/15/15 split.
    #[error("training data has {0} rows; at least 20 are needed")]
    TooFew(usize),
    /// The features cannot be computed from this data.
    #[error("features: {0}")]
    Features(String),
    /// An input took one value over all training rows: its scaling would be degenerate and
    /// the network could not learn from it.
    #[error(
        "input {0} of the features has the same value ({1}) in every training row; the network cannot learn from it (record a program that moves the arm through more of its range)"
    )]
    ConstantInput(usize, f64),
}

/// A trained model with the split it was trained on.
#[derive(Debug, Clone)]
pub struct Fitted {
    /// The model file, metrics filled in.
    pub model: ModelFile,
    /// The row split.
    pub split: Split,
    /// The training loop's result (kept initialisation).
    pub outcome: TrainOutcome,
    /// Wall time of all initialisations, s.
    pub seconds: f64,
}

/// Where the training rows came from, for the model file.
pub(crate) struct Provenance<'a> {
    /// The data file's name.
    pub source: &'a str,
    /// SHA-256 of its bytes.
    pub sha256: &'a str,
    /// Rows it had.
    pub rows: usize,
}

/// What [`train_scaled`] gave.
pub(crate) struct Trained {
    /// Input scaling, fitted on the training split.
    pub scaling: MinMax,
    /// The best initialisation's network.
    pub net: jointwatch_nn::Mlp,
    /// Its training run.
    pub outcome: TrainOutcome,
    /// The record for the model file.
    pub training: Training,
}

/// [`train_scaled`], then the model file of the kept network with `features` (its metrics
/// still empty), and the kept training run.
pub(crate) fn train_model(
    raw: &mut Samples,
    split: &Split,
    cfg: &FitConfig,
    provenance: Provenance<'_>,
    features: jointwatch_detect::features::FeatureSpec,
    kin_model: &str,
    progress: &mut dyn FnMut(&EpochInfo),
) -> Result<(ModelFile, TrainOutcome), FitError> {
    let Trained {
        scaling,
        net,
        outcome,
        training,
    } = train_scaled(raw, split, cfg, provenance, progress)?;
    let model = ModelFile::new(&cfg.name, &net, scaling, features, kin_model, training);
    Ok((model, outcome))
}

/// Scales `raw`'s inputs to [-1, 1] from the training split (in place), trains `cfg.restarts`
/// initialisations on the training and validation splits, and keeps the one with the lowest
/// validation error. Both model kinds train through here.
pub(crate) fn train_scaled(
    raw: &mut Samples,
    split: &Split,
    cfg: &FitConfig,
    provenance: Provenance<'_>,
    progress: &mut dyn FnMut(&EpochInfo),
) -> Result<Trained, FitError> {
    let dim = raw.inputs;
    let scaling = MinMax::fit(dim, split.train.iter().map(|&i| raw.x(i)));
    if let Some(i) = scaling.degenerate_input() {
        return Err(FitError::ConstantInput(i, scaling.min[i]));
    }
    let (gain, offset) = scaling.gain_offset();
    for row in raw.x.chunks_mut(dim) {
        for c in 0..dim {
            row[c] = row[c] * gain[c] + offset[c];
        }
    }
    let (tr, va) = (raw.subset(&split.train), raw.subset(&split.val));
    let dims = Dims {
        inputs: dim,
        hidden: cfg.hidden,
        outputs: 6,
    };
    let mut tried = Vec::new();
    let mut best: Option<(u64, TrainOutcome)> = None;
    for r in 0..cfg.restarts.max(1) {
        let seed = cfg.seed.wrapping_add(r as u64);
        let outcome = train(dims, &tr, &va, &cfg.options, seed, progress);
        tried.push((seed, outcome.val_mse));
        let better = best
            .as_ref()
            .is_none_or(|(_, b)| outcome.val_mse < b.val_mse);
        let done = outcome.val_mse <= cfg.good_enough_val_mse;
        if better {
            best = Some((seed, outcome));
        }
        if done {
            break;
        }
    }
    let (seed, outcome) = best.expect("at least one initialisation");
    let net = outcome.net.clone().expect("training returns a network");
    let training = Training {
        options: cfg.options.clone(),
        seed,
        initialisations: tried,
        split_seed: cfg.split_seed,
        data_source: provenance.source.into(),
        data_sha256: provenance.sha256.into(),
        data_rows: provenance.rows,
        outcome: (&outcome).into(),
    };
    Ok(Trained {
        scaling,
        net,
        outcome,
        training,
    })
}
