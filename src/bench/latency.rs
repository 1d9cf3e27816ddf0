//! `jointwatch bench latency`: producer to daemon to subscriber, across processes. The bench
//! process publishes healthy samples at a steady rate, a daemon child (run with a bench setting
//! that makes every k-th sample produce an event) processes them, and a subscriber thread in the
//! bench process takes the time from each sample's publish to its event's receipt. In the same
//! run, alternating round by round, the same measurement through a raw iceoryx2 relay (two hops,
//! the same payloads, the same wake-up mode) is the baseline the daemon is compared with.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::{DomainConfig, EventKind, PoseSample, RobotName, services};
use serde::Serialize;

use super::{
    BenchChild, BenchDomain, BenchError, Percentiles, child_err, daemon_args, histogram, mode_name,
};
use crate::daemon::WaitMode;
use crate::daemon::reactor::Reactor;
use crate::producer::PosePublisher;

/// What to measure.
#[derive(Debug, Clone)]
pub struct LatencyConfig {
    /// How daemon, relay and subscriber wait.
    pub mode: WaitMode,
    /// Samples per target (daemon, baseline), over all rounds.
    pub samples: u64,
    /// Publish rate, Hz.
    pub rate_hz: f64,
    /// Every k-th sample produces an event.
    pub every: u64,
    /// The daemon's model.
    pub model: String,
    /// Rounds; each runs the baseline and the daemon (alternating which goes first) on
    /// samples/rounds samples.
    pub rounds: u32,
    /// Samples at the start of each round whose events are not timed (warm-up).
    pub warmup: u64,
    /// Pin the bench process (producer and subscriber) to CPU 0 and the process under test
    /// to CPU 1, so that wake-ups cross the same two cores on both paths.
    pub pin: bool,
}

/// Daemon over baseline at three percentiles.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Ratios {
    /// At the median.
    pub p50: f64,
    /// At the 90th percentile.
    pub p90: f64,
    /// At the 99th percentile.
    pub p99: f64,
}

/// The measured figures.
#[derive(Debug, Clone, Serialize)]
pub struct LatencyReport {
    /// The machine.
    pub machine: String,
    /// Wait mode.
    pub mode: &'static str,
    /// The daemon's model.
    pub model: String,
    /// Publish rate, Hz.
    pub rate_hz: f64,
    /// Every k-th sample made an event.
    pub every: u64,
    /// Rounds.
    pub rounds: u32,
    /// Whether the processes were pinned (bench on CPU 0, daemon or relay on CPU 1).
    pub pinned: bool,
    /// Publish to receipt through the daemon, ns.
    pub daemon: Percentiles,
    /// Publish to receipt through the raw relay, ns.
    pub baseline: Percentiles,
    /// Daemon over baseline.
    pub ratio: Ratios,
    /// The daemon's own per-sample compute time (receive to events published), ns, last round.
    pub daemon_compute: Percentiles,
    /// Events the daemon published / the subscriber received (all rounds, warm-up included).
    pub daemon_events: [u64; 2],
    /// Messages the relay published / the subscriber received.
    pub baseline_events: [u64; 2],
}

#[derive(Clone, Copy, PartialEq)]
enum Target {
    Daemon,
    Relay,
}

struct Round {
    hist: Histogram<u64>,
    published: u64,
    received: u64,
    compute: Option<Percentiles>,
}

/// Runs the benchmark; `progress` gets a line per round.
pub fn run(
    exe: &Path,
    cfg: &LatencyConfig,
    samples: &[PoseSample],
    mut progress: impl FnMut(&str),
) -> Result<LatencyReport, BenchError> {
    let rounds = cfg.rounds.max(1);
    let pinned = super::pin_bench_side(cfg.pin);
    let cfg = &LatencyConfig {
        pin: pinned,
        ..cfg.clone()
    };
    let per_round = (cfg.samples / u64::from(rounds)).max(cfg.warmup + 1);
    let (mut d, mut b) = (histogram(), histogram());
    let (mut de, mut be) = ([0u64; 2], [0u64; 2]);
    let mut compute = Percentiles::default();
    for r in 0..rounds {
        // Alternate which goes first, so that neither always runs on a machine just woken up.
        let order = if r % 2 == 0 {
            [Target::Relay, Target::Daemon]
        } else {
            [Target::Daemon, Target::Relay]
        };
        for target in order {
            let res = round(
                exe,
                target,
                cfg,
                samples,
                per_round,
                &format!("{r}{}", target as u8),
            )?;
            let name = if target == Target::Daemon {
                "daemon"
            } else {
                "baseline"
            };
            let p = Percentiles::of(&res.hist);
            progress(&format!(
                "round {}/{rounds} {name}: {} events timed, p50 {:.1} us, p99 {:.1} us",
                r + 1,
                p.count,
                p.p50 as f64 / 1e3,
                p.p99 as f64 / 1e3
            ));
            let (h, e) = if target == Target::Daemon {
                (&mut d, &mut de)
            } else {
                (&mut b, &mut be)
            };
            h.add(&res.hist).map_err(|e| child_err("histogram", e))?;
            e[0] += res.published;
            e[1] += res.received;
            if let Some(c) = res.compute {
                compute = c;
            }
        }
    }
    let (dp, bp) = (Percentiles::of(&d), Percentiles::of(&b));
    let ratio = |a: u64, b: u64| a as f64 / (b.max(1)) as f64;
    Ok(LatencyReport {
        machine: super::machine(),
        mode: mode_name(cfg.mode),
        model: cfg.model.clone(),
        rate_hz: cfg.rate_hz,
        every: cfg.every,
        rounds,
        pinned,
        daemon: dp,
        baseline: bp,
        ratio: Ratios {
            p50: ratio(dp.p50, bp.p50),
            p90: ratio(dp.p90, bp.p90),
            p99: ratio(dp.p99, bp.p99),
        },
        daemon_compute: compute,
        daemon_events: de,
        baseline_events: be,
    })
}

fn round(
    exe: &Path,
    target: Target,
    cfg: &LatencyConfig,
    samples: &[PoseSample],
    n: u64,
    tag: &str,
) -> Result<Round, BenchError> {
    let dom = BenchDomain::new(&format!("lat{tag}"));
    let robot = RobotName::new("bench")?;
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = crossbeam::channel::bounded::<Result<(), String>>(1);
    let (started_tx, started_rx) = crossbeam::channel::bounded::<()>(1);
    let sub = {
        let (dc, robot, stop) = (dom.config.clone(), robot.clone(), stop.clone());
        let (mode, warmup, pin) = (cfg.mode, cfg.warmup, cfg.pin);
        std::thread::spawn(move || {
            if pin {
                super::pin_to_cpu(0, 0);
            }
            subscriber(&dc, &robot, mode, warmup, &stop, ready_tx, started_tx)
        })
    };
    ready_rx
        .recv()
        .map_err(|e| child_err("subscriber", e))?
        .map_err(|e| child_err("subscriber", e))?;
    let args: Vec<String> = match target {
        Target::Daemon => daemon_args(&[robot.to_string()], &cfg.model, cfg.mode, cfg.every, n),
        Target::Relay => vec![
            "bench".into(),
            "relay".into(),
            "--robot".into(),
            robot.to_string(),
            "--mode".into(),
            mode_name(cfg.mode).into(),
            "--every".into(),
            cfg.every.to_string(),
            "--exit-after-samples".into(),
            n.to_string(),
        ],
    };
    let what = if target == Target::Daemon {
        "daemon"
    } else {
        "relay"
    };
    let mut child = BenchChild::spawn(exe, what, &args, &dom.config)?;
    if cfg.pin {
        super::pin_to_cpu(child.pid(), 1);
    }
    let started = Instant::now();
    while started_rx.recv_timeout(Duration::from_millis(50)).is_err() {
        child.check_alive()?;
        if started.elapsed() > Duration::from_secs(20) {
            return Err(child_err(what, "sent no start event within 20 s"));
        }
    }
    let mut publisher = PosePublisher::new(&dom.config, &robot)?;
    let period_ns = (1e9 / cfg.rate_hz.max(1.0)) as u64;
    let t0 = monotonic_ns() + 1_000_000;
    for k in 0..n {
        let deadline = t0 + k * period_ns;
        loop {
            let now = monotonic_ns();
            if now >= deadline {
                break;
            }
            // Sleep, never spin: on a small machine a spinning producer would take the core
            // a spinning daemon or subscriber needs. When a sample goes out does not matter;
            // each carries its own publish time.
            std::thread::sleep(Duration::from_nanos(deadline - now));
        }
        let s = samples[(k as usize) % samples.len()];
        let robot_id = publisher.robot_id();
        publisher.send(|seq, now| PoseSample {
            robot_id,
            seq,
            sensor_time_ns: 1_000_000_000 + seq * 4_000_000,
            publish_time_ns: now,
            ..s
        })?;
    }
    let out = child.finish(Duration::from_secs(30))?;
    // Let the last events arrive, then stop the subscriber.
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::Relaxed);
    let (hist, received) = sub
        .join()
        .map_err(|_| child_err("subscriber", "panicked"))?
        .map_err(|e| child_err("subscriber", e))?;
    let (published, compute) = match target {
        Target::Daemon => {
            let s = super::parse_daemon_summary(&out)?;
            let r = s
                .robots
                .first()
                .ok_or_else(|| child_err("daemon", "summary without robots"))?;
            let p = r.processing_ns;
            // events_out counts the start event too.
            (
                r.counters.events_out.saturating_sub(1),
                Some(Percentiles {
                    count: r.counters.samples_in,
                    p50: p[0],
                    p90: p[1],
                    p99: p[2],
                    p999: p[3],
                    max: p[4],
                }),
            )
        }
        Target::Relay => {
            let line = out.lines().rev().find(|l| l.starts_with('{')).unwrap_or("");
            let s: super::relay::RelaySummary = serde_json::from_str(line)
                .map_err(|e| child_err("relay", format!("unreadable summary ({e}): {out:?}")))?;
            (s.events, None)
        }
    };
    Ok(Round {
        hist,
        published,
        received,
        compute,
    })
}

/// The subscriber: times every bench tick from its sample's publish to now.
fn subscriber(
    dc: &DomainConfig,
    robot: &RobotName,
    mode: WaitMode,
    warmup: u64,
    stop: &AtomicBool,
    ready: crossbeam::channel::Sender<Result<(), String>>,
    started: crossbeam::channel::Sender<()>,
) -> Result<(Histogram<u64>, u64), String> {
    let setup = || -> Result<_, jointwatch_ipc::IpcError> {
        let node = dc.node::<ipc::Service>("jointwatch-bench-subscriber")?;
        let ch = services::fault(&node, robot)?;
        // A spinning subscriber has no listener (nothing to notify).
        let listener = match mode {
            WaitMode::Event => Some(ch.listener()?),
            WaitMode::Spin => None,
        };
        Ok((ch.subscriber()?, listener, node))
    };
    let (sub, listener, _node) = match setup() {
        Ok(p) => {
            let _ = ready.send(Ok(()));
            p
        }
        Err(e) => {
            let _ = ready.send(Err(e.to_string()));
            return Err(e.to_string());
        }
    };
    // It waits as daemon and relay do (epoll on the listener), so that waiting costs the same
    // on both paths.
    let mut reactor = Reactor::new().map_err(|e| format!("epoll: {e}"))?;
    if let Some(l) = &listener {
        // SAFETY: the listener outlives the reactor's use of its descriptor.
        let fd = unsafe { l.file_descriptor().native_handle() };
        reactor.add(fd, 0).map_err(|e| format!("epoll: {e}"))?;
    }
    let mut hist = histogram();
    let mut received = 0u64;
    loop {
        if mode == WaitMode::Event {
            let _ = reactor.wait(10);
        }
        let mut drained = false;
        loop {
            let Ok(Some(e)) = sub.receive() else {
                let Some(l) = listener.as_ref().filter(|_| !drained) else {
                    break;
                };
                // Consume the wake-up after the first drain, then look once more.
                let _ = l.try_wait(|_| {});
                drained = true;
                continue;
            };
            let now = monotonic_ns();
            match e.kind() {
                Some(EventKind::BenchTick) => {
                    received += 1;
                    if e.trigger_seq >= warmup {
                        let _ = hist.record(now.saturating_sub(e.trigger_publish_time_ns).max(1));
                    }
                }
                Some(EventKind::DaemonStarted) => {
                    let _ = started.try_send(());
                }
                _ => {}
            }
        }
        if stop.load(Ordering::Relaxed) {
            return Ok((hist, received));
        }
        if mode == WaitMode::Spin {
            std::hint::spin_loop();
        }
    }
}
