//! `jointwatch diagnose`: the daemon's windowing, features, network and decision over a
//! recorded feed; the events it would raise, and (with labels) latency and accuracy.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Result;
use clap::Args;
use jointwatch_detect::baseline::Baseline;
use jointwatch_detect::engine::nuisance::TrackedState;
use jointwatch_detect::engine::{DecisionConfig, Detector};
use jointwatch_detect::registry::load_model;
use jointwatch_detect::tracked_file::{self, Resume};
use jointwatch_feed::FeedReader;
use jointwatch_offline::diagnose::diagnose;

#[derive(Debug, Args)]
pub struct DiagnoseArgs {
    /// The recorded feed.
    file: PathBuf,
    /// Model JSON, or builtin:residual / builtin:paper.
    #[arg(long, default_value = jointwatch_detect::registry::DEFAULT_MODEL)]
    model: String,
    /// Consecutive decisions for one joint that raise a fault (as the daemon).
    #[arg(long, default_value_t = DecisionConfig::default().raise_after)]
    raise_after: u32,
    /// Consecutive healthy decisions that clear it (as the daemon).
    #[arg(long, default_value_t = DecisionConfig::default().clear_after)]
    clear_after: u32,
    /// Which detector decides: the model's network on the sequential test's statistics (the
    /// daemon's default), the network on the residual window gated by the GLRT, the reference
    /// GLRT, or the sequential test alone (residual models; docs/detection.md).
    #[arg(long, value_parser = super::named::<Detector>(), default_value = "network-sequential")]
    detector: Detector,
    /// A commissioned baseline (from `jointwatch commission`) for residual models.
    #[arg(long)]
    baseline: Option<PathBuf>,
    /// Go on from the slow change (the links' growth, the registrations' creep) tracked on the
    /// same commissioning and saved in FILE, by the daemon or an earlier `diagnose`, and save
    /// it there at the end: a cell's recordings diagnosed in turn, as the daemon would have
    /// run through them. A file that does not exist yet, or one saved on another
    /// commissioning, starts from the commissioned arm. Needs `--baseline`.
    #[arg(long, value_name = "FILE", requires = "baseline")]
    tracked_state: Option<PathBuf>,
    /// Consecutive decisions for another joint that move a raised fault (as the daemon).
    #[arg(long, default_value_t = DecisionConfig::default().switch_after)]
    switch_after: u32,
    /// The sequential detector's wanted false alarms per 8 h, all joints together.
    #[arg(long, default_value_t = DecisionConfig::default().false_alarm_per_8h)]
    false_alarm_per_8h: f64,
    /// Report a joint as drifting once its estimated offset from its commissioned zero has
    /// moved past this many degrees with confidence.
    #[arg(long, default_value_t = DecisionConfig::default().drift_warn_deg)]
    drift_warn_deg: f64,
    /// One JSON object per line: each event, then a summary.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    rows: super::RowArgs,
}

/// The saved state to go on from, if `path` holds one for this commissioning (saved by the
/// daemon for any of its robots, or by an earlier diagnosis).
fn resume_from(path: &std::path::Path, b: &Baseline) -> Result<Option<TrackedState>> {
    Ok(match tracked_file::load(path, None, b)? {
        Resume::From(state, _) => Some(state),
        Resume::Absent => None,
        Resume::OtherCommissioning(sha) => {
            tracing::warn!(
                "{}: saved on another commissioning (recording sha256 {sha}); starting from the \
                 commissioned arm, and it will be replaced",
                path.display()
            );
            None
        }
    })
}

pub fn run(a: DiagnoseArgs) -> Result<ExitCode> {
    let model = Arc::new(load_model(&a.model)?);
    let mut feed = FeedReader::open_robot(&a.file, a.rows.feed_robot.as_deref())?;
    let decision = DecisionConfig {
        raise_after: a.raise_after,
        clear_after: a.clear_after,
        switch_after: a.switch_after,
        false_alarm_per_8h: a.false_alarm_per_8h,
        drift_warn_deg: a.drift_warn_deg,
    };
    decision
        .check()
        .map_err(|(key, why)| anyhow::anyhow!("--{}: {why}", key.replace('_', "-")))?;
    let baseline = a.baseline.as_deref().map(Baseline::load).transpose()?;
    let resume = match (&a.tracked_state, &baseline) {
        (Some(path), Some(b)) => resume_from(path, b)?,
        _ => None,
    };
    let d = diagnose(
        &mut feed,
        model,
        decision,
        baseline.as_ref(),
        a.detector,
        a.rows.policy(),
        resume.as_ref(),
    )?;
    if let (Some(path), Some(b), Some(state)) = (&a.tracked_state, &baseline, &d.tracked) {
        let robot = a.rows.feed_robot.as_deref().unwrap_or("diagnose");
        tracked_file::save(path, robot, b, state)?;
    }
    if let Some(first) = feed.first_bad_row() {
        tracing::warn!(
            "{}: skipped {} bad rows; first: {first}",
            a.file.display(),
            feed.bad_rows()
        );
    }
    if a.json {
        for line in d.lines() {
            println!("{}", serde_json::to_string(&line)?);
        }
    } else {
        print!("{d}");
    }
    Ok(ExitCode::SUCCESS)
}
