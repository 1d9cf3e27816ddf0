//! Training the residual-window model: the engine's own residual features over a labelled
//! recording, window labels from what an ideal detector could know, and the same trainers.
//!
//! A window's label is the newest sample's fault joint when the offset is detectable in that
//! window, i.e. the expected GLRT statistic `(delta * sum_faulty i_j)^2 / sum i_j` reaches the
//! threshold; windows of an onset too young to be seen are labelled healthy, and windows that
//! still hold a fault that has just ended are left out. The network thus learns to raise as
//! soon as the evidence is there, and not before.

use super::{FitConfig, FitError, Fitted, Provenance, train_model};
use jointwatch_detect::engine::model::residual_features;
use jointwatch_detect::engine::residual_state::ResidualState;
use jointwatch_detect::engine::sample::check;
use jointwatch_detect::features::{FeatureSpec, target};
use jointwatch_detect::residual::{NoiseModel, noise_from_rows, threshold::threshold_for};
use jointwatch_feed::FeedRow;
use jointwatch_feed::wire::{Stamps, sample_from_row};
use jointwatch_kin::RobotModel;
use jointwatch_nn::train::EpochInfo;
use jointwatch_nn::{Samples, Split};

/// Residual-specific training settings.
#[derive(Debug, Clone)]
pub struct ResidualSettings {
    /// Samples per window.
    pub window: usize,
    /// Use every k-th window (consecutive windows overlap almost entirely).
    pub stride: usize,
    /// False-alarm target the GLRT threshold is set for, events per hour.
    pub false_alarms_per_hour: f64,
}

impl Default for ResidualSettings {
    fn default() -> Self {
        ResidualSettings {
            window: 50,
            stride: 5,
            false_alarms_per_hour: 0.125,
        }
    }
}

/// Feature rows and labels extracted from a recording.
#[derive(Debug, Clone, Default)]
pub(crate) struct Examples {
    /// Features per window.
    pub x: Vec<[f64; 7]>,
    /// Label per window.
    pub labels: Vec<u8>,
    /// Windows left out because a fault had just ended inside them.
    pub(crate) skipped_mixed: usize,
    /// Continuous segments found (a joint jump over 5 deg, a time gap over 1 s, or a fault label
    /// changing from one joint to another starts one).
    pub segments: usize,
}

/// Extracts window examples. `spec` must be a residual-window spec.
// Long (92 lines): one pass over the rows owns the residual state, the label ring, the segment
// boundary and the stride count that every step reads and writes
pub(crate) fn extract(
    rows: &[FeedRow],
    spec: &FeatureSpec,
    stride: usize,
) -> Result<Examples, FitError> {
    let FeatureSpec::ResidualWindow {
        window,
        kin_model,
        noise,
        threshold,
    } = spec
    else {
        return Err(FitError::Features(
            "extract needs residual-window features".into(),
        ));
    };
    let mut state = ResidualState::new(kin_model, *window, noise, None)
        .map_err(|e| FitError::Features(e.to_string()))?;
    // The state takes joints as the wire carries them, in the UR controller's convention.
    let to_ur = RobotModel::resolve(kin_model)
        .and_then(|m| m.to_ur())
        .map_err(|e| FitError::Features(e.to_string()))?;
    let mut ex = Examples::default();
    let mut ring: std::collections::VecDeque<(u8, f64, [f64; 6])> =
        std::collections::VecDeque::with_capacity(*window);
    let mut last: Option<&FeedRow> = None;
    let mut last_ns: Option<u64> = None;
    let mut count = 0usize;
    for (k, row) in rows.iter().enumerate() {
        let Some(q) = row.q else { continue };
        let new_segment = match last {
            None => true,
            Some(p) => {
                // A fault cannot move to another joint from one sample to the next: that is the
                // boundary between two recordings (classes of a database) laid end to end.
                let relabelled = matches!((p.label, row.label), (Some(a), Some(b)) if a != 0 && b != 0 && a != b);
                row.t_s - p.t_s > 1.0
                    || relabelled
                    || p.q
                        .is_none_or(|pq| pq.iter().zip(&q).any(|(a, b)| (a - b).abs() > 5.0))
            }
        };
        if new_segment {
            state.clear();
            ring.clear();
            last_ns = None;
            ex.segments += 1;
        }
        last = Some(row);
        let t_ns = 1_000_000_000 + (row.t_s * 1e9) as u64;
        let sample = sample_from_row(row, 1, k as u64, Stamps::same(t_ns), t_ns, &to_ur);
        let Ok(m) = check(&sample, 1, last_ns) else {
            continue;
        };
        last_ns = Some(t_ns);
        let Some((p, window_sum)) = state.push(&m) else {
            continue;
        };
        if ring.len() == *window {
            ring.pop_front();
        }
        ring.push_back((row.label.unwrap_or(0), row.fault_deg.unwrap_or(0.0), p.i));
        let Some(sum) = window_sum else { continue };
        count += 1;
        if count % stride.max(1) != 0 {
            continue;
        }
        let newest = row.label.unwrap_or(0);
        let label = if newest == 0 {
            if ring.iter().any(|r| r.0 != 0) {
                ex.skipped_mixed += 1;
                continue;
            }
            0
        } else {
            let j = newest as usize - 1;
            let s: f64 = ring
                .iter()
                .filter(|r| r.0 == newest)
                .map(|r| r.1 * r.2[j])
                .sum();
            if sum.i[j] > 0.0 && s * s / sum.i[j] >= *threshold {
                newest
            } else {
                0
            }
        };
        ex.x.push(residual_features(&sum, *threshold));
        ex.labels.push(label);
    }
    Ok(ex)
}

/// The residual-window feature spec for a recording: noise estimated from its healthy rows,
/// the threshold from the false-alarm target at the recording's sample rate.
pub(crate) fn spec_for(
    rows: &[FeedRow],
    kin_model: &str,
    s: &ResidualSettings,
) -> Result<FeatureSpec, FitError> {
    let model = RobotModel::resolve(kin_model).map_err(|e| FitError::Features(e.to_string()))?;
    let noise: NoiseModel = noise_from_rows(&model, rows.iter()).ok_or_else(|| {
        FitError::Features(
            "need at least 50 healthy rows with joint angles to estimate the noise".into(),
        )
    })?;
    let mut dts: Vec<f64> = rows
        .windows(2)
        .map(|w| w[1].t_s - w[0].t_s)
        .filter(|d| *d > 0.0 && *d < 1.0)
        .collect();
    dts.sort_by(f64::total_cmp);
    let rate = dts.get(dts.len() / 2).map_or(250.0, |d| 1.0 / d);
    Ok(FeatureSpec::ResidualWindow {
        window: s.window,
        kin_model: kin_model.into(),
        noise,
        threshold: threshold_for(s.false_alarms_per_hour, rate),
    })
}

/// Trains the residual-window network on a labelled recording with reported joints.
pub fn fit_residual_model(
    rows: &[FeedRow],
    data_source: &str,
    data_sha256: &str,
    kin_model: &str,
    cfg: &FitConfig,
    settings: &ResidualSettings,
    progress: &mut dyn FnMut(&EpochInfo),
) -> Result<Fitted, FitError> {
    if let Some(i) = rows.iter().position(|r| r.label.is_none()) {
        return Err(FitError::Unlabelled(i + 1));
    }
    if rows.iter().all(|r| r.q.is_none()) {
        return Err(FitError::Features(
            "residual features need the q1_deg..q6_deg columns".into(),
        ));
    }
    let spec = spec_for(rows, kin_model, settings)?;
    let ex = extract(rows, &spec, settings.stride)?;
    if ex.x.len() < 20 {
        return Err(FitError::TooFew(ex.x.len()));
    }
    let mut raw = Samples::new(7, 6);
    for (x, &l) in ex.x.iter().zip(&ex.labels) {
        raw.push(x, &target(l));
    }
    let split = Split::random(raw.len(), cfg.split_seed);
    let started = std::time::Instant::now();
    let provenance = Provenance {
        source: data_source,
        sha256: data_sha256,
        rows: rows.len(),
    };
    let (mut model, outcome) =
        train_model(&mut raw, &split, cfg, provenance, spec, kin_model, progress)?;
    let eval = |idx: &[usize]| {
        let mut sc = jointwatch_detect::score::Scorer::default();
        let mlp = model.mlp();
        for &i in idx {
            sc.add(&mlp.forward(raw.x(i)), ex.labels[i]);
        }
        sc.finish()
    };
    let metrics = [
        ("train", eval(&split.train)),
        ("val", eval(&split.val)),
        ("test", eval(&split.test)),
    ];
    for (k, v) in metrics {
        model.metrics.insert(k.into(), v);
    }
    Ok(Fitted {
        model,
        split,
        outcome,
        seconds: started.elapsed().as_secs_f64(),
    })
}
