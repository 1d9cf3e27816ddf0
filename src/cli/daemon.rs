//! `jointwatch daemon`: the inference daemon.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Args;
use jointwatch_daemon::layered::{Layered, Overrides};
use jointwatch_daemon::watchdog::Watchdog;
use jointwatch_daemon::{Daemon, RunLimits, WaitMode};

#[derive(Debug, Args)]
pub struct DaemonArgs {
    /// Configuration file (TOML); the flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// A robot to serve, NAME or NAME=MODEL.json (default model: builtin:residual). Repeatable;
    /// replaces the file's robots.
    #[arg(long = "robot", value_name = "NAME[=MODEL]")]
    robots: Vec<String>,
    /// The cell's commissioned baseline (`jointwatch commission`) for the robots given with
    /// --robot.
    #[arg(long)]
    baseline: Option<String>,
    /// Which detector decides: the network on the sequential test's statistics (default), the
    /// network on the residual window gated by the GLRT, the reference GLRT, or the sequential
    /// test alone (docs/detection.md).
    #[arg(long, value_parser = super::named::<jointwatch_detect::engine::Detector>())]
    detector: Option<jointwatch_detect::engine::Detector>,
    /// Wait mode: event (sleep in epoll on the listeners) or spin (busy-poll a dedicated core).
    #[arg(long, value_parser = super::named::<WaitMode>())]
    mode: Option<WaitMode>,
    /// iceoryx2 domain.
    #[arg(long, env = "JOINTWATCH_DOMAIN")]
    domain: Option<String>,
    /// iceoryx2 root directory.
    #[arg(long, env = "JOINTWATCH_ICEORYX_ROOT")]
    iceoryx_root: Option<String>,
    /// Report a robot stale after this long without samples, ms.
    #[arg(long)]
    stale_after_ms: Option<u64>,
    /// Status heartbeat period, ms.
    #[arg(long)]
    status_interval_ms: Option<u64>,
    /// Consecutive decisions for one joint that raise a fault.
    #[arg(long)]
    raise_after: Option<u32>,
    /// Consecutive healthy decisions that clear it.
    #[arg(long)]
    clear_after: Option<u32>,
    /// Consecutive decisions for another joint that move a raised fault.
    #[arg(long)]
    switch_after: Option<u32>,
    /// The sequential detector's wanted false alarms per 8 h, all joints together.
    #[arg(long)]
    false_alarm_per_8h: Option<f64>,
    /// Report a joint as drifting past this estimated offset, deg (default 0.02).
    #[arg(long)]
    drift_warn_deg: Option<f64>,
    /// Serve Prometheus metrics on this loopback address:port.
    #[arg(long)]
    metrics_listen: Option<String>,
    /// Keep each commissioned robot's tracked slow change (links' growth, registrations'
    /// creep) here across restarts (the config's `state_dir`; default `$STATE_DIRECTORY`,
    /// which systemd sets, else none).
    #[arg(long, value_name = "DIR")]
    state_dir: Option<String>,
    /// End cleanly after this many samples (tests, benchmarks).
    #[arg(long)]
    exit_after_samples: Option<u64>,
    /// Publish every k-th sample's verdict (class, scores, offset) on each robot's verdict
    /// service, for plots and latency measurements (0: none; the config's `verdict_every`).
    #[arg(long)]
    verdict_every: Option<u64>,
    /// Print the end-of-run summary as JSON on stdout.
    #[arg(long)]
    json: bool,
}

impl DaemonArgs {
    fn overrides(&self) -> Overrides {
        Overrides {
            domain: self.domain.clone(),
            iceoryx_root: self.iceoryx_root.clone(),
            robots: self.robots.clone(),
            baseline: self.baseline.clone(),
            mode: self.mode,
            detector: self.detector,
            stale_after_ms: self.stale_after_ms,
            status_interval_ms: self.status_interval_ms,
            raise_after: self.raise_after,
            clear_after: self.clear_after,
            switch_after: self.switch_after,
            false_alarm_per_8h: self.false_alarm_per_8h,
            drift_warn_deg: self.drift_warn_deg,
            metrics_listen: self.metrics_listen.clone(),
            state_dir: self.state_dir.clone(),
            verdict_every: self.verdict_every,
            mqtt: Default::default(),
        }
    }
}

pub fn run(a: DaemonArgs) -> Result<ExitCode> {
    let state_directory = std::env::var("STATE_DIRECTORY").ok();
    let cfg =
        Layered::load(a.config.as_deref(), &a.overrides())?.daemon(state_directory.as_deref())?;
    let limits = RunLimits {
        exit_after_samples: a.exit_after_samples,
    };
    let names: Vec<&str> = cfg.robots.iter().map(|r| r.name.as_str()).collect();
    tracing::info!(domain = %cfg.domain, mode = ?cfg.mode, robots = ?names, "starting");
    let mut daemon = Daemon::new(cfg, limits)?;
    let mut watchdog = Watchdog::from_env();
    let summary = daemon.run(&mut watchdog)?;
    // Ports closed before the summary is out, as a stopped daemon's should be.
    drop(daemon);
    watchdog.stopping();
    if a.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        eprint!("{summary}");
    }
    Ok(ExitCode::SUCCESS)
}
