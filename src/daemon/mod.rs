//! The inference daemon: subscribes to each configured robot's pose samples, runs the engine on
//! every sample, publishes fault events on state changes and status heartbeats, notices silent
//! producers, and never waits on a consumer (publishers overwrite the oldest queued sample).
//!
//! The loop either sleeps on an iceoryx2 WaitSet (a deadline per robot's wake-up listener, an
//! interval for heartbeats) or spins on a dedicated core.

pub mod config;
mod robot;
pub mod watchdog;

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::{IpcError, RobotName};
use serde::Serialize;

pub use config::{ConfigError, DaemonConfig, RobotConfig, WaitMode};
use robot::RobotPorts;
use watchdog::Watchdog;

use crate::engine::{InferenceModel, ModelLoadError};

/// The model shipped inside the binary (`builtin:paper`), trained by `jointwatch train`; see
/// `models/README.md` for the command.
pub const BUILTIN_PAPER_MODEL: &str = include_str!("../../models/paper-emulated-250hz.json");

/// Why the daemon cannot start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A model could not be loaded.
    #[error("robot {robot}: {source}")]
    Model {
        /// The robot.
        robot: String,
        /// The cause.
        source: ModelLoadError,
    },
    /// IPC set-up failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The WaitSet failed.
    #[error("waitset: {0}")]
    WaitSet(String),
}

/// Run limits for tests and benchmarks.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunLimits {
    /// End cleanly after this many samples (all robots together).
    pub exit_after_samples: Option<u64>,
    /// Make every k-th sample produce a `BenchTick` event (0 = off).
    pub bench_event_every: u64,
}

/// Per-robot figures at the end of a run.
#[derive(Debug, Clone, Serialize)]
pub struct RobotSummary {
    /// Robot name.
    pub robot: String,
    /// Model name.
    pub model: String,
    /// Counters.
    pub counters: crate::engine::Counters,
    /// Rejections by kind.
    pub rejected_by: std::collections::BTreeMap<String, u64>,
    /// Raised joint at the end (0 none).
    pub raised_joint: u8,
    /// State at the end.
    pub state: String,
    /// Per-sample processing time, ns: p50, p90, p99, p99.9, max.
    pub processing_ns: [u64; 5],
}

/// What a run did.
#[derive(Debug, Clone, Serialize)]
pub struct DaemonSummary {
    /// Wait mode.
    pub mode: WaitMode,
    /// Wall time, s.
    pub seconds: f64,
    /// Why it ended: `samples`, `signal`.
    pub ended_by: String,
    /// Per robot.
    pub robots: Vec<RobotSummary>,
}

/// Loads a robot's model: a path, or `builtin:paper`.
pub fn load_model(spec: &str) -> Result<InferenceModel, ModelLoadError> {
    if spec == "builtin:paper" {
        let file = crate::model_file::ModelFile::from_json(BUILTIN_PAPER_MODEL, "builtin:paper")?;
        return InferenceModel::new(
            &file,
            crate::engine::model::sha256(BUILTIN_PAPER_MODEL.as_bytes()),
            "builtin:paper",
        );
    }
    InferenceModel::load(Path::new(spec))
}

/// A configured daemon, ports up, ready to run.
pub struct Daemon {
    cfg: DaemonConfig,
    node: Node<ipc::Service>,
    robots: Vec<RobotPorts>,
    listeners: Vec<iceoryx2::port::listener::Listener<ipc::Service>>,
    limits: RunLimits,
}

impl Daemon {
    /// Loads the models and opens every port. Nothing is received yet.
    pub fn new(cfg: DaemonConfig, limits: RunLimits) -> Result<Self, DaemonError> {
        cfg.validate("configuration")?;
        let node = cfg
            .domain_config()
            .node::<ipc::Service>("jointwatch-daemon")?;
        let mut robots = Vec::with_capacity(cfg.robots.len());
        let mut listeners = Vec::with_capacity(cfg.robots.len());
        for rc in &cfg.robots {
            let name = RobotName::new(&rc.name)?;
            let model = load_model(&rc.model).map_err(|source| DaemonError::Model {
                robot: rc.name.clone(),
                source,
            })?;
            let (ports, listener) = RobotPorts::open(
                &node,
                &name,
                Arc::new(model),
                &cfg,
                limits.bench_event_every,
            )?;
            robots.push(ports);
            listeners.push(listener);
        }
        Ok(Daemon {
            cfg,
            node,
            robots,
            listeners,
            limits,
        })
    }

    /// Runs until a signal, or the sample limit; returns the summary.
    pub fn run(mut self, watchdog: &mut Watchdog) -> Result<DaemonSummary, DaemonError> {
        let started = monotonic_ns();
        let now = monotonic_ns();
        for r in &mut self.robots {
            r.announce_start(now);
        }
        watchdog.ready();
        let ended_by = match self.cfg.mode {
            WaitMode::Event => self.run_event(watchdog)?,
            WaitMode::Spin => self.run_spin(watchdog),
        };
        Ok(DaemonSummary {
            mode: self.cfg.mode,
            seconds: (monotonic_ns() - started) as f64 / 1e9,
            ended_by: ended_by.into(),
            robots: self.robots.iter().map(RobotPorts::summary).collect(),
        })
    }

    fn samples_done(&self) -> bool {
        self.limits.exit_after_samples.is_some_and(|n| {
            self.robots
                .iter()
                .map(|r| r.engine.counters().samples_in)
                .sum::<u64>()
                >= n
        })
    }

    fn run_event(&mut self, watchdog: &mut Watchdog) -> Result<&'static str, DaemonError> {
        let ws_err = |e: &dyn core::fmt::Debug| DaemonError::WaitSet(format!("{e:?}"));
        let waitset = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| ws_err(&e))?;
        let stale = Duration::from_millis(self.cfg.stale_after_ms);
        let mut guards = Vec::with_capacity(self.listeners.len());
        for l in &self.listeners {
            guards.push(waitset.attach_deadline(l, stale).map_err(|e| ws_err(&e))?);
        }
        let tick = waitset
            .attach_interval(Duration::from_millis(self.cfg.status_interval_ms))
            .map_err(|e| ws_err(&e))?;
        let mut done = false;
        let node = &self.node;
        let robots = &mut self.robots;
        let listeners = &self.listeners;
        let limits = self.limits;
        loop {
            let mut progressed = false;
            let result = waitset
                .wait_and_process_once(|id| {
                    for (i, g) in guards.iter().enumerate() {
                        if id.has_event_from(g) {
                            // Consume the wake-up, then drain everything queued.
                            let _ = listeners[i].try_wait(|_| {});
                            robots[i].drain(monotonic_ns);
                            progressed = true;
                        } else if id.has_missed_deadline(g) {
                            // Dead or late? Cleanup tells: it removes a dead producer's ports.
                            let _ = node.try_cleanup_dead_nodes();
                            robots[i].drain(monotonic_ns);
                            robots[i].check_stale(monotonic_ns(), stale.as_nanos() as u64);
                            progressed = true;
                        }
                    }
                    if id.has_event_from(&tick) {
                        let now = monotonic_ns();
                        for r in robots.iter_mut() {
                            r.check_stale(now, stale.as_nanos() as u64);
                            r.publish_status(now);
                        }
                        progressed = true;
                    }
                    if limits.exit_after_samples.is_some_and(|n| {
                        robots
                            .iter()
                            .map(|r| r.engine.counters().samples_in)
                            .sum::<u64>()
                            >= n
                    }) {
                        done = true;
                        return CallbackProgression::Stop;
                    }
                    CallbackProgression::Continue
                })
                .map_err(|e| ws_err(&e))?;
            if progressed {
                watchdog.progress();
            }
            match result {
                WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt => {
                    return Ok("signal");
                }
                _ if done => return Ok("samples"),
                _ => {}
            }
        }
    }

    fn run_spin(&mut self, watchdog: &mut Watchdog) -> &'static str {
        let stale_ns = self.cfg.stale_after_ms * 1_000_000;
        let status_ns = self.cfg.status_interval_ms * 1_000_000;
        let mut next_status = monotonic_ns() + status_ns;
        let mut spins: u64 = 0;
        loop {
            for r in &mut self.robots {
                r.drain(monotonic_ns);
            }
            spins = spins.wrapping_add(1);
            if spins % 1024 == 0 {
                let now = monotonic_ns();
                for r in &mut self.robots {
                    r.check_stale(now, stale_ns);
                }
                if now >= next_status {
                    for r in &mut self.robots {
                        r.publish_status(now);
                    }
                    next_status = now + status_ns;
                    let _ = self.node.try_cleanup_dead_nodes();
                }
                watchdog.progress();
                if self.node.wait(Duration::ZERO).is_err() {
                    return "signal";
                }
            }
            if self.samples_done() {
                return "samples";
            }
            std::hint::spin_loop();
        }
    }
}
