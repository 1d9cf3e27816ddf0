//! `jointwatch daemon`: the inference daemon.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::Args;
use jointwatch_daemon::watchdog::Watchdog;
use jointwatch_daemon::{Daemon, DaemonConfig, RobotConfig, RunLimits, WaitMode};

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

/// The effective configuration: file, then flags.
pub fn effective_config(a: &DaemonArgs) -> Result<DaemonConfig> {
    let mut c = match &a.config {
        Some(p) => DaemonConfig::load(p)?,
        None => DaemonConfig::default(),
    };
    if !a.robots.is_empty() {
        c.robots = a
            .robots
            .iter()
            .map(|r| match r.split_once('=') {
                Some((name, model)) => RobotConfig {
                    name: name.into(),
                    model: model.into(),
                    baseline: a.baseline.clone(),
                },
                None => RobotConfig {
                    name: r.clone(),
                    model: jointwatch_detect::registry::DEFAULT_MODEL.into(),
                    baseline: a.baseline.clone(),
                },
            })
            .collect();
    }
    if let Some(m) = a.mode {
        c.mode = m;
    }
    if let Some(d) = a.detector {
        c.detector = d;
    }
    if let Some(m) = &a.metrics_listen {
        c.metrics_listen = Some(m.clone());
    }
    // The domain and root as every process finds them: flags (or their environment
    // variables), then the config file's own keys, then the cell's installed settings.
    let file_domain = match &a.config {
        Some(p) => jointwatch_util::files::read_text_bounded(p)
            .ok()
            .and_then(|t| t.parse::<toml::Table>().ok())
            .is_some_and(|t| t.contains_key("domain"))
            .then(|| c.domain.clone()),
        None => None,
    };
    let domain = a.domain.clone().or(file_domain);
    let root = a.iceoryx_root.clone().or(c.iceoryx_root.clone());
    let resolved = jointwatch_ipc::DomainConfig::resolve(domain.as_deref(), root.as_deref())?;
    c.domain = resolved.domain;
    c.iceoryx_root = resolved.root_path;
    if let Some(v) = a.stale_after_ms {
        c.stale_after_ms = v;
    }
    if let Some(v) = a.status_interval_ms {
        c.status_interval_ms = v;
    }
    if let Some(v) = a.raise_after {
        c.decision.raise_after = v;
    }
    if let Some(v) = a.clear_after {
        c.decision.clear_after = v;
    }
    if let Some(v) = a.switch_after {
        c.decision.switch_after = v;
    }
    if let Some(v) = a.false_alarm_per_8h {
        c.decision.false_alarm_per_8h = v;
    }
    if let Some(v) = a.drift_warn_deg {
        c.decision.drift_warn_deg = v;
    }
    if let Some(v) = a.verdict_every {
        c.verdict_every = v;
    }
    // systemd's StateDirectory= sets the variable (a list separated by colons: the first).
    let from_systemd = std::env::var("STATE_DIRECTORY")
        .ok()
        .and_then(|v| v.split(':').next().map(str::to_owned))
        .filter(|d| !d.is_empty());
    c.state_dir = a.state_dir.clone().or(c.state_dir.take()).or(from_systemd);
    if c.robots.is_empty() {
        bail!("no robot to serve: give --robot NAME or a --config file with [[robot]] entries");
    }
    c.validate("command line")?;
    Ok(c)
}

pub fn run(a: DaemonArgs) -> Result<ExitCode> {
    let cfg = effective_config(&a)?;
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
        for r in &summary.robots {
            let c = &r.counters;
            eprintln!(
                "{}: {} samples, {} rejected, {} lost, {} restarts, {} events; state {} (joint {}); processing p50 {} ns, p99 {} ns, max {} ns",
                r.robot,
                c.samples_in,
                c.rejected,
                c.lost,
                c.restarts,
                c.events_out,
                r.state.name(),
                r.raised_joint,
                r.processing_ns[0],
                r.processing_ns[2],
                r.processing_ns[4]
            );
            eprintln!(
                "{}: sent {} = received {} + lost {}; {} producer sessions ended with their final count, the others are counted to their last sequence number",
                r.robot,
                c.samples_in + c.lost,
                c.samples_in,
                c.lost,
                c.sessions_ended
            );
        }
        if let Some(m) = &summary.metrics {
            match &m.error {
                None => eprintln!("metrics: served on {}", m.listen),
                Some(e) => eprintln!("metrics: not served ({e})"),
            }
        }
        eprintln!(
            "daemon ended by {} after {:.1} s",
            summary.ended_by.name(),
            summary.seconds
        );
    }
    Ok(ExitCode::SUCCESS)
}
