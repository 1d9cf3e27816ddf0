//! `jointwatch train`: trains the paper's network on a labelled feed and writes a model file.

use jointwatch_util::named::Named;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::Args;
use jointwatch_nn::{TrainOptions, TrainerKind};
use jointwatch_offline::train::residual::{ResidualSettings, fit_residual_model};
use jointwatch_offline::train::{FitConfig, fit_pose_model};

use super::{Progress, load_feed};

/// Feature families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FeatureKind {
    /// The measured end pose.
    Pose,
    /// The residual window.
    Residual,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Labelled feed CSV (e.g. from `jointwatch dataset`).
    #[arg(long)]
    data: PathBuf,
    /// Optimiser: lm (Levenberg-Marquardt), scg (scaled conjugate gradient), gd (the paper's
    /// plain per-sample back-propagation).
    #[arg(long, value_parser = super::named::<TrainerKind>(), default_value = "lm")]
    trainer: TrainerKind,
    /// What the network sees: `pose` (the paper's raw end pose, one trajectory only) or
    /// `residual` (GLRT scores of a residual window against the kinematic model: any
    /// trajectory; needs the q columns).
    #[arg(long, value_enum, default_value_t = FeatureKind::Pose)]
    features: FeatureKind,
    /// Residual features: samples per window.
    #[arg(long, default_value_t = 50)]
    window: usize,
    /// Residual features: use every k-th window.
    #[arg(long, default_value_t = 5)]
    stride: usize,
    /// Residual features: false-alarm target the detection threshold is set for, per hour.
    #[arg(long, default_value_t = 0.125)]
    false_alarms_per_hour: f64,
    /// Hidden units.
    #[arg(long, default_value_t = 13)]
    hidden: usize,
    /// Epoch limit (default: lm 1000, scg 5000, gd 2000).
    #[arg(long)]
    max_epochs: Option<usize>,
    /// Validation rises in a row that stop training.
    #[arg(long, default_value_t = 6)]
    max_fail: usize,
    /// Learning rate of the gd trainer.
    #[arg(long, default_value_t = 0.5)]
    learning_rate: f64,
    /// Seed of the initial weights; also of the split unless --split-seed is given.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Seed of the 70/15/15 split.
    #[arg(long)]
    split_seed: Option<u64>,
    /// Initialisations to try (seeds S, S+1, ...); the lowest validation error is kept.
    #[arg(long, default_value_t = 1)]
    restarts: usize,
    /// With --restarts: stop once the validation MSE is at or below this.
    #[arg(long, default_value_t = 0.0)]
    good_enough_val_mse: f64,
    /// Model name (default: the output file's stem).
    #[arg(long)]
    name: Option<String>,
    #[command(flatten)]
    rows: super::RowArgs,
    /// No per-epoch progress.
    #[arg(long, short)]
    quiet: bool,
    /// Where to write the model JSON.
    #[arg(short, long)]
    output: PathBuf,
}

pub fn run(a: TrainArgs) -> Result<ExitCode> {
    if a.hidden == 0 || a.hidden > 1024 {
        bail!("--hidden must be between 1 and 1024, got {}", a.hidden);
    }
    if !(a.learning_rate.is_finite() && a.learning_rate > 0.0) {
        bail!("--learning-rate must be a positive number");
    }
    let loaded = load_feed(&a.data, &a.rows)?;
    let mut options = TrainOptions::new(a.trainer);
    if let Some(m) = a.max_epochs {
        options.max_epochs = m;
    }
    options.max_fail = a.max_fail;
    options.gd_learning_rate = a.learning_rate;
    let name = a.name.clone().unwrap_or_else(|| {
        a.output
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "model".into())
    });
    let cfg = FitConfig {
        name,
        hidden: a.hidden,
        options,
        seed: a.seed,
        split_seed: a.split_seed.unwrap_or(a.seed),
        restarts: a.restarts.max(1),
        good_enough_val_mse: a.good_enough_val_mse,
    };
    let kin_model = loaded.feed.meta.model().unwrap_or("ur10").to_string();
    eprintln!(
        "training 6-{}-6 with {} on {} rows of {} (seed {}, split seed {})",
        a.hidden,
        a.trainer.name(),
        loaded.feed.rows.len(),
        a.data.display(),
        cfg.seed,
        cfg.split_seed
    );
    let fitted = fit(&a, &loaded, &cfg, &kin_model)?;
    fitted.model.save(&a.output)?;
    let o = &fitted.outcome;
    eprintln!(
        "stopped after {} epochs ({:?}); kept epoch {}; {:.1} s; train mse {:.3e}, val mse {:.3e}",
        o.epochs, o.stop, o.best_epoch, o.seconds, o.train_mse, o.val_mse
    );
    let test = &fitted.model.metrics["test"];
    eprintln!("test split ({} rows):", test.samples);
    eprint!("{}", test.to_text());
    eprintln!("wrote {}", a.output.display());
    Ok(ExitCode::SUCCESS)
}

/// Fits the network the flags name on the loaded feed.
fn fit(
    a: &TrainArgs,
    loaded: &jointwatch_offline::loaded_feed::LoadedFeed,
    cfg: &FitConfig,
    kin_model: &str,
) -> Result<jointwatch_offline::train::Fitted> {
    let mut progress = Progress::new(a.trainer.name(), a.quiet);
    Ok(match a.features {
        FeatureKind::Pose => fit_pose_model(
            &loaded.feed.rows,
            &a.data.display().to_string(),
            &loaded.sha256,
            kin_model,
            cfg,
            &mut |e| progress.epoch(e),
        )?,
        FeatureKind::Residual => {
            if !(a.false_alarms_per_hour.is_finite() && a.false_alarms_per_hour > 0.0) {
                bail!("--false-alarms-per-hour must be a positive number");
            }
            let s = ResidualSettings {
                window: a.window,
                stride: a.stride.max(1),
                false_alarms_per_hour: a.false_alarms_per_hour,
            };
            fit_residual_model(
                &loaded.feed.rows,
                &a.data.display().to_string(),
                &loaded.sha256,
                kin_model,
                cfg,
                &s,
                &mut |e| progress.epoch(e),
            )?
        }
    })
}
