//! `jointwatch commission`: learns a cell's healthy baseline from a healthy recording: the
//! arm's own kinematics and its joints' compliances, the camera and tool registration, the
//! stream delay and the noise.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use jointwatch_detect::baseline::CommissionOptions;
use jointwatch_detect::calib::Scope;
use jointwatch_detect::{commission, commission_report};
use jointwatch_kin::RobotModel;

use super::load_feed;

#[derive(Debug, Args)]
pub struct CommissionArgs {
    /// A recording of the cell in a healthy state (feed CSV with q1_deg..q6_deg), at least 20 s
    /// (120 s recommended) of a program that moves every joint.
    file: PathBuf,
    /// The model to start from (default: the feed's `# model:` line, else ur10): a built-in
    /// name or a model file, e.g. the controller's factory calibration from
    /// `jointwatch kin import-ur-calibration`.
    #[arg(long)]
    model: Option<String>,
    /// Hold the arm's kinematics as the starting model has them; fit only the camera and tool
    /// registration and the stream delay (to check a given calibration against the cell).
    #[arg(long)]
    registration_only: bool,
    /// Take the pose and joint streams as simultaneous instead of estimating their delay.
    #[arg(long)]
    no_delay: bool,
    /// Take the arm as rigid: fit no joint compliance (by default each joint's turn under the
    /// load it carries is fitted where the recording varies that load: the controller's
    /// torques where the recording has them, else UR's published link masses with the
    /// payload the controller is set to).
    #[arg(long)]
    rigid: bool,
    #[command(flatten)]
    rows: super::RowArgs,
    /// Where to write the baseline JSON.
    #[arg(short, long)]
    output: PathBuf,
    /// Also write the commissioned arm as a model file (TOML).
    #[arg(long)]
    model_out: Option<PathBuf>,
    /// Print the baseline's report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

pub fn run(a: CommissionArgs) -> Result<ExitCode> {
    let started = Instant::now();
    let loaded = load_feed(&a.file, &a.rows)?;
    let feed_model = loaded
        .feed
        .meta
        .model()
        .unwrap_or(jointwatch_feed::DEFAULT_MODEL)
        .to_string();
    let rows_to_ur = RobotModel::resolve(&feed_model)
        .and_then(|m| m.to_ur())
        .with_context(|| format!("feed {} declares '# model: {feed_model}'", a.file.display()))?;
    let name = a.model.clone().unwrap_or(feed_model);
    let start = RobotModel::resolve(&name)?;
    eprintln!(
        "commissioning from {} ({} rows, starting model {name})...",
        a.file.display(),
        loaded.feed.rows.len()
    );
    let opts = CommissionOptions {
        scope: if a.registration_only {
            Scope::Registration
        } else {
            Scope::Full
        },
        delay: !a.no_delay,
        compliance: !a.rigid,
    };
    let b = commission::commission(
        &loaded.feed.rows,
        &rows_to_ur,
        &start,
        opts,
        &a.file.display().to_string(),
        &loaded.sha256,
    )
    .with_context(|| format!("cannot commission from {}", a.file.display()))?;
    b.save(&a.output)
        .with_context(|| format!("cannot write {}", a.output.display()))?;
    if let Some(p) = &a.model_out {
        std::fs::write(p, b.model.to_toml())
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    let seconds = started.elapsed().as_secs_f64();
    if a.json {
        println!("{}", serde_json::to_string(&b)?);
    }
    eprintln!(
        "commissioned {} from {} healthy samples of {} (start {name}, {} fit, {:.1} s)",
        a.output.display(),
        b.samples,
        a.file.display(),
        b.calibration.scope,
        seconds
    );
    eprint!("{}", commission_report::report(&b, a.no_delay));
    Ok(ExitCode::SUCCESS)
}
