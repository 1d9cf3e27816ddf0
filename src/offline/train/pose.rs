//! Training the paper's pose network: features of the pose, one example per row.

use super::{FitConfig, FitError, Fitted, Provenance, evaluate, train_model};
use jointwatch_detect::features::{FeatureSpec, target};
use jointwatch_feed::FeedRow;
use jointwatch_nn::Samples;
use jointwatch_nn::Split;
use jointwatch_nn::train::EpochInfo;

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
    let provenance = Provenance {
        source: data_source,
        sha256: data_sha256,
        rows: rows.len(),
    };
    let (mut model, outcome) = train_model(
        &mut raw, &split, cfg, provenance, features, kin_model, progress,
    )?;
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
