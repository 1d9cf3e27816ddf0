//! `jointwatch history`: keeps every configured robot's joint health and events in SQLite,
//! beside the daemon (`docs/history.md`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Result, bail};
use clap::Args;
use jointwatch_daemon::layered::{Layered, Overrides};
use jointwatch_history::{HistoryConfig, run as run_history};

#[derive(Debug, Args)]
pub struct HistoryArgs {
    /// The history database (SQLite; created with its schema when missing, appended to
    /// otherwise).
    #[arg(long)]
    db: PathBuf,
    /// A robot to follow (repeat for more; replaces the configuration's robots).
    #[arg(long = "robot")]
    robots: Vec<String>,
    /// The daemon's configuration file: its robots and domain.
    #[arg(long)]
    config: Option<PathBuf>,
    /// One row per robot and joint this often, s.
    #[arg(long, default_value_t = 60.0)]
    every_s: f64,
    /// Delete rows older than this many days.
    #[arg(long, default_value_t = 400.0)]
    keep_days: f64,
    /// Stop after this many seconds (default: at Ctrl-C / SIGTERM).
    #[arg(long)]
    duration: Option<f64>,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    ipc: super::IpcArgs,
}

pub fn run(a: HistoryArgs) -> Result<ExitCode> {
    if !(a.every_s.is_finite() && (0.01..=86_400.0).contains(&a.every_s)) {
        bail!("--every-s must be 0.01..86400 seconds");
    }
    if !(a.keep_days.is_finite() && a.keep_days > 0.0) {
        bail!("--keep-days must be a positive number of days");
    }
    if let Some(d) = a.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration must be a positive number of seconds");
    }
    let o = Overrides {
        domain: a.ipc.domain.clone(),
        iceoryx_root: a.ipc.iceoryx_root.clone(),
        robots: a.robots.clone(),
        ..Overrides::default()
    };
    let layered = Layered::load(a.config.as_deref(), &o)?;
    let baselines = layered
        .config
        .robots
        .iter()
        .map(|r| r.baseline.as_ref().map(PathBuf::from))
        .collect();
    let cfg = HistoryConfig {
        robots: layered.robot_names("keep the history of")?,
        baselines,
        db: a.db.clone(),
        domain: layered.domain,
        interval: Duration::from_secs_f64(a.every_s),
        keep_days: a.keep_days,
        duration: a.duration.map(Duration::from_secs_f64),
    };
    let s = run_history(&cfg, || {
        eprintln!(
            "keeping the history of {} robot(s) in {}",
            cfg.robots.len(),
            cfg.db.display()
        );
        if let Err(e) = sd_notify::notify(&[sd_notify::NotifyState::Ready]) {
            tracing::debug!("sd_notify READY: {e}");
        }
    })?;
    if a.json {
        println!("{}", serde_json::to_string(&s)?);
    }
    eprintln!(
        "kept {} joint rows and {} events in {} ({} heartbeats heard, {} failed writes, {} rows dropped)",
        s.store.joint_rows,
        s.store.event_rows,
        s.db,
        s.heartbeats,
        s.store.failed_writes,
        s.store.dropped_rows
    );
    Ok(ExitCode::SUCCESS)
}
