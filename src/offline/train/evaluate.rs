//! Scoring a trained model on labelled rows, for either model kind.

use super::residual::extract;
use jointwatch_detect::features::FeatureSpec;
use jointwatch_detect::model_file::ModelFile;
use jointwatch_detect::score::{Evaluation, Scorer};
use jointwatch_feed::FeedRow;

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
        if let Ok(ex) = extract(&rows, &model.features, 1) {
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
