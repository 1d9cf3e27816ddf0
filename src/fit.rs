//! From labelled feed rows to a trained model file: fit the features and scaling on the
//! training part of a seeded 70/15/15 split, train, score every part.

use crate::features::{FeatureSpec, target};
use crate::feed::FeedRow;
use crate::metrics::{Evaluation, Scorer};
use crate::model_file::{ModelFile, Training};
use crate::nn::train::{EpochInfo, TrainOptions, TrainOutcome, train};
use crate::nn::{Dims, MinMax, Samples, Split};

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

/// Scores a model on rows (which must carry labels).
///
/// Pose models score every row. Residual-window models score every window of consecutive rows
/// (labelled as in training; windows in which a fault has just ended are left out).
pub fn evaluate<'a>(model: &ModelFile, rows: impl IntoIterator<Item = &'a FeedRow>) -> Evaluation {
    if let FeatureSpec::ResidualWindow { .. } = &model.features {
        let rows: Vec<FeedRow> = rows.into_iter().copied().collect();
        let mut scorer = Scorer::default();
        let net = model.mlp();
        let (g, o) = model.input_scaling.gain_offset();
        if let Ok(ex) = crate::fit_residual::extract(&rows, &model.features, 1) {
            for (x, &l) in ex.x.iter().zip(&ex.labels) {
                let xs: Vec<f64> = (0..7).map(|i| x[i] * g[i] + o[i]).collect();
                scorer.add(&net.forward(&xs), l);
            }
        }
        return scorer.finish();
    }
    let net = model.mlp();
    let mut scorer = Scorer::default();
    let mut x = vec![0.0; model.dims.inputs];
    let mut h = vec![0.0; model.dims.hidden];
    let mut y = vec![0.0; model.dims.outputs];
    for r in rows {
        model.inputs(r, &mut x);
        net.forward_into(&x, &mut h, &mut y);
        scorer.add(&y, r.label.unwrap_or(0));
    }
    scorer.finish()
}

/// Trains the paper's pose network on `rows`.
pub fn fit_pose_model(
    rows: &[FeedRow],
    data_source: &str,
    data_sha256: &str,
    kin_model: &str,
    cfg: &FitConfig,
    progress: &mut dyn FnMut(&EpochInfo),
) -> Result<Fitted, FitError> {
    if let Some(i) = rows.iter().position(|r| r.label.is_none()) {
        return Err(FitError::Unlabelled(i + 1));
    }
    if rows.len() < 20 {
        return Err(FitError::TooFew(rows.len()));
    }
    let split = Split::random(rows.len(), cfg.split_seed);
    let features = FeatureSpec::fit_pose_euler(split.train.iter().map(|&i| &rows[i]));
    let dim = features.dim();
    let mut raw = Samples::new(dim, 6);
    let mut x = vec![0.0; dim];
    for r in rows {
        features.compute(r, &mut x);
        raw.push(&x, &target(r.label.unwrap_or(0)));
    }
    let started = std::time::Instant::now();
    let Trained {
        scaling,
        net,
        outcome,
        training,
    } = train_scaled(
        &mut raw,
        &split,
        cfg,
        Provenance {
            source: data_source,
            sha256: data_sha256,
            rows: rows.len(),
        },
        progress,
    )?;
    let mut model = ModelFile::new(&cfg.name, &net, scaling, features, kin_model, training);
    for (part, idx) in [
        ("train", &split.train),
        ("val", &split.val),
        ("test", &split.test),
    ] {
        let e = evaluate(&model, idx.iter().map(|&i| &rows[i]));
        model.metrics.insert(part.into(), e);
    }
    Ok(Fitted {
        model,
        split,
        outcome,
        seconds: started.elapsed().as_secs_f64(),
    })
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
    pub net: crate::nn::Mlp,
    /// Its training run.
    pub outcome: TrainOutcome,
    /// The record for the model file.
    pub training: Training,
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
