//! The inference daemon: subscribes to each configured robot's pose samples, runs the engine on
//! every sample, publishes fault events on state changes and status heartbeats, notices silent
//! producers, and never waits on a consumer (publishers overwrite the oldest queued sample).
//!
//! The loop either sleeps on the robots' wake-up listeners (epoll, see `reactor`; deadlines for
//! stale producers and heartbeats come from its timeout) or spins on a dedicated core. Asleep,
//! it still sweeps every robot every 50 ms, so that a producer whose wake-ups iceoryx2 never
//! connected is heard late rather than not at all (and is given a new listener).

pub mod config;
pub mod layered;
pub mod metrics;
pub mod reactor;
mod robot;
mod summary_text;
pub mod tracked;
pub mod watchdog;

use std::path::Path;
use std::sync::Arc;

use iceoryx2::prelude::*;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::wire::RobotState;
use jointwatch_ipc::{IpcError, RobotName};
use serde::Serialize;

pub use config::{ConfigError, DaemonConfig, MqttConfig, RobotConfig, WaitMode};
use reactor::{Reactor, Woken};
use robot::RobotPorts;
use watchdog::Watchdog;

use jointwatch_detect::engine::ModelLoadError;
use jointwatch_detect::registry::load_model;

/// Why the daemon cannot start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A model could not be loaded.
    #[error("robot {robot}: {source}")]
    Model {
        robot: String,
        /// The cause.
        source: ModelLoadError,
    },
    /// IPC set-up failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A robot's commissioned baseline cannot be read.
    #[error("robot {robot}: {source}")]
    Baseline {
        robot: String,
        /// The cause.
        source: jointwatch_detect::baseline::BaselineError,
    },
    /// A robot's baseline or detector does not fit its model.
    #[error("robot {robot}: {source}")]
    Engine {
        robot: String,
        /// What does not fit.
        source: jointwatch_detect::engine::EngineSetupError,
    },
    /// The metrics endpoint cannot be served.
    #[error(transparent)]
    Metrics(#[from] metrics::MetricsError),
    /// The state directory cannot be made.
    #[error(transparent)]
    StateDir(#[from] tracked::StateDirError),
    /// Waiting for wake-ups failed.
    #[error("waiting for samples: {0}")]
    Wait(#[from] std::io::Error),
}

/// Run limits for tests and benchmarks.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunLimits {
    /// End cleanly after this many samples (all robots together).
    pub exit_after_samples: Option<u64>,
}

/// Per-robot figures at the end of a run.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct RobotSummary {
    /// Robot name.
    pub robot: String,
    /// Model name.
    pub model: String,
    pub counters: jointwatch_detect::engine::Counters,
    /// Rejections by kind.
    pub rejected_by: std::collections::BTreeMap<String, u64>,
    /// Raised joint at the end (0 none).
    pub raised_joint: u8,
    /// State at the end (`waiting`, `healthy`, `faulty`, `stale`).
    #[serde(with = "state_by_name")]
    pub state: RobotState,
    /// Per-sample processing time, ns (from the clock read before the sample enters the engine
    /// to the one after it: its events' send and notify included, the receive not): p50, p90,
    /// p99, p99.9, max.
    pub processing_ns: [u64; 5],
    /// How the daemon kept hearing the producer.
    #[serde(default)]
    pub connection: ConnectionRepairs,
    /// The slow change tracked at the end (with a commissioned baseline).
    #[serde(default)]
    pub tracked: Option<jointwatch_detect::engine::nuisance::Nuisance>,
    /// The links' growth per K of the joints' mean temperature fitted, once known.
    #[serde(default)]
    pub growth_per_k: Option<f64>,
}

/// What the daemon did about iceoryx2 connections that did not come up (eclipse-iceoryx/
/// iceoryx2#129): each is logged as it happens.
#[derive(Debug, Clone, Copy, Default, Serialize, serde::Deserialize)]
pub struct ConnectionRepairs {
    /// Subscribers made anew: a producer was up and no sample arrived.
    pub resubscribed: u64,
    /// Listeners made anew: samples arrived without wake-ups.
    pub listener_renewed: u64,
    /// Samples a sweep found that no wake-up had announced.
    pub unwoken_samples: u64,
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EndedBy {
    /// SIGINT or SIGTERM.
    Signal,
    /// The sample limit (`--exit-after-samples`) was reached.
    Samples,
}

impl EndedBy {
    /// Its name, as the summary gives it.
    pub fn name(self) -> &'static str {
        match self {
            EndedBy::Signal => "signal",
            EndedBy::Samples => "samples",
        }
    }
}

/// A robot's state in the summary by its wire name (the wire crate has no serde).
mod state_by_name {
    use jointwatch_ipc::wire::RobotState;

    const ALL: [RobotState; 4] = [
        RobotState::Waiting,
        RobotState::Healthy,
        RobotState::Faulty,
        RobotState::Stale,
    ];

    pub(crate) fn serialize<S: serde::Serializer>(
        s: &RobotState,
        ser: S,
    ) -> Result<S::Ok, S::Error> {
        ser.serialize_str(s.name())
    }

    pub(crate) fn deserialize<'de, D: serde::Deserializer<'de>>(
        de: D,
    ) -> Result<RobotState, D::Error> {
        let name = <std::borrow::Cow<'de, str> as serde::Deserialize>::deserialize(de)?;
        ALL.into_iter().find(|s| s.name() == name).ok_or_else(|| {
            serde::de::Error::unknown_variant(&name, &["waiting", "healthy", "faulty", "stale"])
        })
    }
}

/// The version of [`DaemonSummary`]'s fields (`docs/events.md`): within one, fields may be
/// added, never removed or retyped.
pub const SUMMARY_SCHEMA: &str = "jointwatch.daemon-summary.v1";

/// What a run did: the daemon's `--json` summary.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct DaemonSummary {
    /// [`SUMMARY_SCHEMA`].
    pub schema: String,
    /// Wait mode.
    pub mode: WaitMode,
    /// Wall time, s.
    pub seconds: f64,
    /// Why it ended.
    pub ended_by: EndedBy,
    /// Per robot.
    pub robots: Vec<RobotSummary>,
    /// The metrics endpoint, where one was asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metrics: Option<MetricsEndpoint>,
}

/// Whether the metrics endpoint asked for is served.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct MetricsEndpoint {
    /// The address asked for (bound, when served).
    pub listen: String,
    /// Whether it is served.
    pub served: bool,
    /// Why not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl MetricsEndpoint {
    /// The daemon's status as systemd shows it.
    fn status(endpoint: Option<&Self>) -> String {
        match endpoint {
            Some(MetricsEndpoint {
                served: false,
                error,
                ..
            }) => format!(
                "serving; metrics not served: {}",
                error.as_deref().unwrap_or("unknown")
            ),
            _ => "serving".to_string(),
        }
    }
}

/// Every robot is drained this often whether or not its producer's wake-up came, ns: with the
/// pose subscriber's 256-sample buffer nothing is lost below 5 kHz even when no wake-up comes.
const SWEEP_NS: u64 = 50_000_000;

/// The descriptor a listener wakes on.
fn listener_fd(l: &iceoryx2::port::listener::Listener<ipc::Service>) -> i32 {
    // SAFETY: only registered with the reactor while the listener lives (a renewed listener
    // is removed from the reactor before it is dropped).
    unsafe { l.file_descriptor().native_handle() }
}

/// A configured daemon, ports up, ready to run.
pub struct Daemon {
    cfg: DaemonConfig,
    node: Node<ipc::Service>,
    robots: Vec<RobotPorts>,
    /// Samples left before `--exit-after-samples` ends the run (`u64::MAX`: no limit).
    budget: u64,
    board: Option<Arc<metrics::MetricsBoard>>,
    /// The metrics endpoint, where one was asked for.
    metrics: Option<MetricsEndpoint>,
    tracked: tracked::TrackedKeeper,
}

impl Daemon {
    /// Loads the models and opens every port. Nothing is received yet.
    // Long (106 lines): the ordered start: every model and baseline loaded before the domain is
    // joined, then each robot's ports, then the optional metrics endpoint or its absence
    pub fn new(cfg: DaemonConfig, limits: RunLimits) -> Result<Self, DaemonError> {
        cfg.validate("configuration")?;
        // Every model and baseline is loaded before the domain is joined: a configuration
        // that cannot work leaves nothing behind in shared memory.
        let mut engines = Vec::with_capacity(cfg.robots.len());
        let state_dir = cfg.state_dir.as_deref().map(Path::new);
        let mut tracked = tracked::TrackedKeeper::new(state_dir)?;
        for rc in &cfg.robots {
            let name = RobotName::new(&rc.name)?;
            let model = load_model(&rc.model).map_err(|source| DaemonError::Model {
                robot: rc.name.clone(),
                source,
            })?;
            let baseline = rc
                .baseline
                .as_deref()
                .map(|p| jointwatch_detect::baseline::Baseline::load(Path::new(p)))
                .transpose()
                .map_err(|source| DaemonError::Baseline {
                    robot: rc.name.clone(),
                    source,
                })?;
            if let (Some(b), Some(path)) = (&baseline, &rc.baseline) {
                tracing::info!(
                    robot = %name,
                    baseline = %path,
                    arm = %b.model.name,
                    stream_delay_ms = b.stream_delay_ms,
                    "commissioned baseline: the arm's own kinematics, the pose read at its instant"
                );
            }
            let mut engine = jointwatch_detect::engine::RobotEngine::with_baseline(
                name.id(),
                Arc::new(model),
                cfg.decision,
                baseline.as_ref(),
                cfg.detector,
            )
            .map_err(|source| DaemonError::Engine {
                robot: rc.name.clone(),
                source,
            })?;
            tracked.add(state_dir, &rc.name, baseline.as_ref(), &mut engine);
            engines.push((name, engine));
        }
        let node = cfg
            .domain_config()
            .node::<ipc::Service>("jointwatch-daemon")?;
        let mut robots = Vec::with_capacity(cfg.robots.len());
        for (name, engine) in engines {
            robots.push(RobotPorts::open(
                &node,
                &name,
                engine,
                cfg.status_interval_ms,
                cfg.verdict_every,
            )?);
        }
        let mut endpoint = None;
        let board = match &cfg.metrics_listen {
            Some(addr) => {
                let board = Arc::new(metrics::MetricsBoard {
                    robots: cfg
                        .robots
                        .iter()
                        .map(|r| metrics::RobotGauges {
                            name: r.name.clone(),
                            ..Default::default()
                        })
                        .collect(),
                });
                let a = metrics::parse_loopback(addr)?;
                match metrics::serve(a, board.clone(), metrics::Deadlines::default()) {
                    Ok(bound) => {
                        tracing::info!("metrics on http://{bound}/metrics");
                        endpoint = Some(MetricsEndpoint {
                            listen: bound.to_string(),
                            served: true,
                            error: None,
                        });
                        Some(board)
                    }
                    // Metrics are for people watching; the diagnosis goes on without them.
                    Err(e) => {
                        tracing::warn!("{e}; the daemon runs without metrics");
                        endpoint = Some(MetricsEndpoint {
                            listen: a.to_string(),
                            served: false,
                            error: Some(e.to_string()),
                        });
                        None
                    }
                }
            }
            None => None,
        };
        Ok(Daemon {
            cfg,
            node,
            robots,
            budget: limits.exit_after_samples.unwrap_or(u64::MAX),
            board,
            metrics: endpoint,
            tracked,
        })
    }

    /// Runs until a signal, or the sample limit; returns the summary. The ports stay open
    /// until the daemon is dropped.
    pub fn run(&mut self, watchdog: &mut Watchdog) -> Result<DaemonSummary, DaemonError> {
        let started = monotonic_ns();
        let now = monotonic_ns();
        for r in &mut self.robots {
            r.announce_start(now);
        }
        watchdog.ready(&MetricsEndpoint::status(self.metrics.as_ref()));
        self.tracked.start(now);
        let ended_by = match self.cfg.mode {
            WaitMode::Event => self.run_event(watchdog),
            WaitMode::Spin => Ok(self.run_spin(watchdog)),
        };
        self.tracked.finish(self.robots.iter().map(|r| &r.engine));
        let ended_by = ended_by?;
        Ok(DaemonSummary {
            schema: SUMMARY_SCHEMA.into(),
            mode: self.cfg.mode,
            seconds: (monotonic_ns() - started) as f64 / 1e9,
            ended_by,
            robots: self.robots.iter().map(RobotPorts::summary).collect(),
            metrics: self.metrics.clone(),
        })
    }

    fn samples_done(&self) -> bool {
        self.budget == 0
    }

    fn run_event(&mut self, watchdog: &mut Watchdog) -> Result<EndedBy, DaemonError> {
        let io_err = DaemonError::Wait;
        let mut reactor = Reactor::new().map_err(io_err)?;
        for (i, r) in self.robots.iter().enumerate() {
            reactor
                .add(listener_fd(&r.input.listener), i as u64)
                .map_err(io_err)?;
        }
        let stale_ns = self.cfg.stale_after_ms * 1_000_000;
        let status_ns = self.cfg.status_interval_ms * 1_000_000;
        let mut next_status = monotonic_ns() + status_ns;
        let mut next_sweep = monotonic_ns() + SWEEP_NS;
        let mut wakeups: u64 = 0;
        loop {
            let now = monotonic_ns();
            // Sleep until the next heartbeat, the next sweep, or the next possible stale
            // deadline.
            let mut until = next_status.min(next_sweep);
            for r in &self.robots {
                if let Some(d) = r.stale_deadline(stale_ns) {
                    until = until.min(d);
                }
            }
            let timeout_ms = (until.saturating_sub(now) / 1_000_000 + 1).min(100) as i32;
            let mut check_signal = match reactor.wait(timeout_ms).map_err(io_err)? {
                Woken::Ready(ready) => {
                    for ev in ready {
                        self.robots[ev.u64 as usize].on_wakeup(monotonic_ns, &mut self.budget);
                    }
                    wakeups = wakeups.wrapping_add(1);
                    wakeups % 1024 == 0
                }
                Woken::Timeout | Woken::Interrupted => true,
            };
            // A wake-up that never comes (a producer's notifier iceoryx2 left unconnected)
            // must not leave samples queued: every robot is looked at every sweep, busy or not.
            if monotonic_ns() >= next_sweep {
                self.sweep(&mut reactor).map_err(io_err)?;
                next_sweep = monotonic_ns() + SWEEP_NS;
                check_signal = true;
            }
            self.housekeeping(
                monotonic_ns(),
                stale_ns,
                status_ns,
                &mut next_status,
                watchdog,
            );
            if check_signal && jointwatch_ipc::signal::termination_requested(&self.node) {
                return Ok(EndedBy::Signal);
            }
            if self.samples_done() {
                return Ok(EndedBy::Samples);
            }
        }
    }

    /// Drains every robot; replaces a listener whose producer's wake-ups stopped coming.
    fn sweep(&mut self, reactor: &mut Reactor) -> std::io::Result<()> {
        for (i, r) in self.robots.iter_mut().enumerate() {
            if let Some(new) = r.sweep(monotonic_ns, &mut self.budget) {
                reactor.remove(listener_fd(&r.input.listener))?;
                reactor.add(listener_fd(&new), i as u64)?;
                r.input.listener = new;
            }
        }
        Ok(())
    }

    /// The work between samples, in both wait modes: stale producers, heartbeats, the
    /// watchdog ping.
    fn housekeeping(
        &mut self,
        now: u64,
        stale_ns: u64,
        status_ns: u64,
        next_status: &mut u64,
        watchdog: &mut Watchdog,
    ) {
        for r in &mut self.robots {
            if r.check_stale(now, stale_ns) {
                // Dead or late? Cleanup tells: it removes a dead producer's ports, so that a
                // restarted one can connect.
                let _ = self.node.try_cleanup_dead_nodes();
            }
        }
        if now >= *next_status {
            self.heartbeat(now);
            *next_status = now + status_ns;
        }
        watchdog.progress();
    }

    /// Status heartbeats, the metrics board when there is one, and the tracked states' save
    /// once a minute.
    fn heartbeat(&mut self, now: u64) {
        for (i, r) in self.robots.iter_mut().enumerate() {
            r.reconnect_if_deaf();
            r.publish_status(now);
            if let Some(b) = &self.board {
                r.fill_gauges(&b.robots[i]);
            }
        }
        self.tracked
            .tick(now, self.robots.iter().map(|r| &r.engine));
    }

    fn run_spin(&mut self, watchdog: &mut Watchdog) -> EndedBy {
        let stale_ns = self.cfg.stale_after_ms * 1_000_000;
        let status_ns = self.cfg.status_interval_ms * 1_000_000;
        let mut next_status = monotonic_ns() + status_ns;
        let mut spins: u64 = 0;
        loop {
            for r in &mut self.robots {
                r.drain(monotonic_ns, &mut self.budget);
            }
            spins = spins.wrapping_add(1);
            if spins % 1024 == 0 {
                for r in &mut self.robots {
                    r.end_session(monotonic_ns, &mut self.budget);
                }
                self.housekeeping(
                    monotonic_ns(),
                    stale_ns,
                    status_ns,
                    &mut next_status,
                    watchdog,
                );
                if jointwatch_ipc::signal::termination_requested(&self.node) {
                    return EndedBy::Signal;
                }
            }
            if self.samples_done() {
                return EndedBy::Samples;
            }
            std::hint::spin_loop();
        }
    }
}
