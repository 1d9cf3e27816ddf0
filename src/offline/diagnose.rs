//! The daemon's offline twin: the same conversion to wire samples, the same engine (window,
//! features, network, decision) over a recorded feed, and, when the feed carries labels, how
//! fast and how right the raised faults were.

use std::io::BufRead;
use std::sync::Arc;

use jointwatch_ipc::EventKind;
use jointwatch_ipc::record::EventRecord;
use serde::Serialize;

use jointwatch_detect::engine::nuisance::TrackedState;
use jointwatch_detect::engine::{
    DecisionConfig, Detector, EngineSetupError, InferenceModel, RobotEngine,
};
use jointwatch_feed::FeedReader;
use jointwatch_feed::wire::{Stamps, sample_from_row};
use jointwatch_util::table::TableError;

/// Why a diagnosis could not run.
#[derive(Debug, thiserror::Error)]
pub enum DiagnoseError {
    /// The feed is unreadable.
    #[error(transparent)]
    Feed(#[from] TableError),
    /// Model, baseline and detector do not fit together.
    #[error(transparent)]
    Setup(#[from] EngineSetupError),
    /// The feed's joints cannot be converted to the UR controller's convention.
    #[error(transparent)]
    Convention(#[from] jointwatch_feed::FeedModelError),
    /// Too few of the feed's rows are good.
    #[error(transparent)]
    Unusable(#[from] jointwatch_feed::FeedError),
}

/// One event the daemon would raise: the event's one JSON form ([`EventRecord`],
/// `docs/events.md`) and the feed time of the row that triggered it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DiagnosedEvent {
    /// Time of the triggering row (its `t_s`).
    pub t_s: f64,
    /// The event (its `trigger_seq` is the one the replay producer gives that row).
    #[serde(flatten)]
    pub event: EventRecord,
}

/// One labelled fault episode and what happened to it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Episode {
    /// Faulty joint.
    pub joint: u8,
    pub onset_s: f64,
    /// End (first row after it), s.
    pub end_s: f64,
    /// Time from onset to the first raise of the right joint, s (`None`: never raised).
    pub latency_s: Option<f64>,
    /// Raises of other joints during the episode.
    pub wrong_raises: usize,
}

/// Scores against the labels.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelScores {
    /// Fault episodes in the feed.
    pub episodes: Vec<Episode>,
    /// Episodes raised with the right joint.
    pub detected: usize,
    /// Median detection latency over detected episodes, s.
    pub median_latency_s: Option<f64>,
    /// Largest detection latency, s.
    pub max_latency_s: Option<f64>,
    /// Raises while the label was healthy.
    pub false_raises: usize,
    /// Healthy time in the feed, s.
    pub healthy_s: f64,
    /// Share of rows whose per-sample decision equals the label.
    pub sample_top1: f64,
}

/// What a diagnosis of a feed found.
#[derive(Debug, Clone, Serialize)]
pub struct Diagnosis {
    /// Raised / cleared events.
    pub events: Vec<DiagnosedEvent>,
    /// Counters of the engine.
    pub counters: jointwatch_detect::engine::Counters,
    /// Bad feed rows skipped.
    pub bad_rows: usize,
    /// Scores, when the feed has labels.
    pub scores: Option<LabelScores>,
    /// The slow change tracked at the end (with a baseline), to go on from.
    #[serde(skip)]
    pub tracked: Option<TrackedState>,
}

/// Runs the engine over a feed. Samples are numbered and timed as `produce replay` numbers and
/// times them (skipped bad rows take no number). A feed with no good row, or with more than
/// `rows.max_bad_share` of its rows bad, is an error, and so is any bad row when `rows.bad` is
/// strict. With `resume`, the engine goes on tracking the slow change from a saved state
/// (the tracking needs a baseline).
pub fn diagnose<R: BufRead>(
    feed: &mut FeedReader<R>,
    model: Arc<InferenceModel>,
    decision: DecisionConfig,
    baseline: Option<&jointwatch_detect::baseline::Baseline>,
    detector: Detector,
    rows_policy: jointwatch_feed::RowPolicy,
    resume: Option<&TrackedState>,
) -> Result<Diagnosis, DiagnoseError> {
    const T0_NS: u64 = 1_000_000_000;
    let robot_id = 1;
    let to_ur = feed.to_ur()?;
    let mut engine = RobotEngine::with_baseline(robot_id, model, decision, baseline, detector)?;
    if let Some(saved) = resume {
        engine.resume_tracking(saved);
    }
    let mut events = Vec::new();
    let mut rows: Vec<(f64, u8)> = Vec::new();
    let mut hits = 0usize;
    let has_labels = feed.has_labels();
    let mut t_first: Option<f64> = None;
    let mut seq = 0u64;
    while let Some(next) = feed.next_row() {
        let row = match next {
            Ok(r) => r,
            Err(TableError::Row(e)) if rows_policy.bad == jointwatch_feed::BadRows::Strict => {
                return Err(TableError::Row(e).into());
            }
            Err(TableError::Row(_)) => continue,
            Err(e) => return Err(e.into()),
        };
        let first = *t_first.get_or_insert(row.t_s);
        let stamps = Stamps::of(T0_NS, 1.0, row.t_s, row.joints_t_s, first);
        let t_ns = stamps.sensor_ns;
        let sample = sample_from_row(&row, robot_id, seq, stamps, t_ns, &to_ur);
        seq += 1;
        let before = engine.counters().inferences;
        let _ = engine.process(&sample, t_ns, &mut |e| {
            // The triggering sample's own time (a pose that waited for its joints is older
            // than the row that released it).
            let t_s = first + (e.trigger_sensor_time_ns.saturating_sub(T0_NS)) as f64 / 1e9;
            events.push(DiagnosedEvent {
                t_s,
                event: EventRecord::from(&e),
            });
        });
        if let Some(label) = row.label {
            rows.push((row.t_s, label));
            if engine.counters().inferences > before {
                hits += usize::from(engine.last_decision().label() == label);
            }
        }
    }
    feed.check_usable(rows_policy.max_bad_share)?;
    let scores = has_labels.then(|| score(&rows, &events, hits));
    Ok(Diagnosis {
        events,
        counters: engine.counters(),
        bad_rows: feed.bad_rows(),
        scores,
        tracked: engine.tracked_state(),
    })
}

/// How long after an episode's end a raise still counts for it, s.
const GRACE_S: f64 = 1.0;

fn score(rows: &[(f64, u8)], events: &[DiagnosedEvent], hits: usize) -> LabelScores {
    let mut episodes: Vec<Episode> = Vec::new();
    let mut healthy_s = 0.0;
    for (i, &(t, label)) in rows.iter().enumerate() {
        let next_t = rows.get(i + 1).map_or(t, |r| r.0);
        let prev = if i > 0 { rows[i - 1].1 } else { 0 };
        if label == 0 {
            healthy_s += next_t - t;
        } else if label != prev || episodes.is_empty() {
            episodes.push(Episode {
                joint: label,
                onset_s: t,
                end_s: next_t,
                latency_s: None,
                wrong_raises: 0,
            });
        }
        if label != 0
            && let Some(ep) = episodes.last_mut()
        {
            ep.end_s = next_t;
        }
    }
    let mut false_raises = 0;
    for e in events
        .iter()
        .filter(|e| e.event.kind == EventKind::Raised || e.event.kind == EventKind::Reassigned)
    {
        // A raise up to GRACE_S after an episode ended still belongs to it (debounce).
        match episodes
            .iter_mut()
            .rev()
            .find(|ep| e.t_s >= ep.onset_s && e.t_s <= ep.end_s + GRACE_S)
        {
            Some(ep) if ep.joint as u32 == e.event.joint => {
                if ep.latency_s.is_none() {
                    ep.latency_s = Some(e.t_s - ep.onset_s);
                }
            }
            Some(ep) => ep.wrong_raises += 1,
            None => false_raises += 1,
        }
    }
    let mut lat: Vec<f64> = episodes.iter().filter_map(|e| e.latency_s).collect();
    lat.sort_by(f64::total_cmp);
    LabelScores {
        detected: lat.len(),
        median_latency_s: (!lat.is_empty()).then(|| lat[lat.len() / 2]),
        max_latency_s: lat.last().copied(),
        episodes,
        false_raises,
        healthy_s,
        sample_top1: hits as f64 / rows.len().max(1) as f64,
    }
}

impl std::fmt::Display for Diagnosis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for e in &self.events {
            let deg = e
                .event
                .offset_deg
                .map(|v| format!(", offset {v:+.3} deg"))
                .unwrap_or_default();
            writeln!(
                f,
                "t={:>10.3} s  {:<7} joint {}{deg}  (sample {})",
                e.t_s,
                e.event.kind.to_string(),
                e.event.joint,
                e.event.trigger_seq
            )?;
        }
        let c = &self.counters;
        writeln!(
            f,
            "{} samples, {} rejected, {} bad rows skipped, {} events",
            c.samples_in,
            c.rejected,
            self.bad_rows,
            self.events.len()
        )?;
        if let Some(s) = &self.scores {
            writeln!(
                f,
                "fault episodes: {}; raised with the right joint: {}",
                s.episodes.len(),
                s.detected
            )?;
            for ep in &s.episodes {
                let lat = ep.latency_s.map_or("not raised".to_string(), |l| {
                    format!("raised after {:.0} ms", 1e3 * l)
                });
                writeln!(
                    f,
                    "  joint {} from t={:.3} s to {:.3} s: {lat}{}",
                    ep.joint,
                    ep.onset_s,
                    ep.end_s,
                    if ep.wrong_raises > 0 {
                        format!(", {} wrong raises", ep.wrong_raises)
                    } else {
                        String::new()
                    }
                )?;
            }
            if let (Some(m), Some(x)) = (s.median_latency_s, s.max_latency_s) {
                writeln!(
                    f,
                    "detection latency: median {:.0} ms, max {:.0} ms",
                    1e3 * m,
                    1e3 * x
                )?;
            }
            writeln!(
                f,
                "false raises while healthy: {} in {:.1} s; per-sample decisions right: {:.2}%",
                s.false_raises,
                s.healthy_s,
                100.0 * s.sample_top1
            )?;
        }
        Ok(())
    }
}

/// A line of `jointwatch diagnose --json` (`docs/events.md`): each event, then the summary.
#[derive(Debug, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum DiagnoseLine<'a> {
    Event(&'a DiagnosedEvent),
    Summary {
        counters: &'a jointwatch_detect::engine::Counters,
        bad_rows: usize,
        scores: &'a Option<LabelScores>,
    },
}

impl Diagnosis {
    /// Its `--json` lines: the events in order, then the summary.
    pub fn lines(&self) -> impl Iterator<Item = DiagnoseLine<'_>> {
        self.events
            .iter()
            .map(DiagnoseLine::Event)
            .chain(std::iter::once(DiagnoseLine::Summary {
                counters: &self.counters,
                bad_rows: self.bad_rows,
                scores: &self.scores,
            }))
    }
}
