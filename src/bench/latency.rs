//! `jointwatch bench latency`: producer to daemon to subscriber, across processes. The bench
//! process publishes healthy samples at a steady rate, a daemon child (run with a bench setting
//! that makes every k-th sample produce an event) processes them, and a subscriber thread in the
//! bench process takes the time from each sample's publish to its event's receipt.
//!
//! The baseline runs at the same time: a raw iceoryx2 relay child (two hops, the same payloads,
//! the same wake-up mode and core) serves a second robot, and the producer interleaves the two
//! robots' samples half a period apart. Both paths thus see the same machine state; on a
//! virtual machine whose wake-up latency drifts by tens of microseconds from one second to the
//! next, measuring them one after the other would compare the drift.

use jointwatch_util::named::Named;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::{DomainConfig, EventKind, PoseSample, RobotName, services};
use serde::Serialize;

use super::{BenchError, Percentiles, child_err, daemon_args, histogram};
use jointwatch_cell::{Cell, CellChild};
use jointwatch_daemon::WaitMode;
use jointwatch_daemon::reactor::{Reactor, Woken};
use jointwatch_rig::producer::PosePublisher;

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
    /// Pin the producer (and, on two cores, the subscriber) to CPU 0, the processes under test
    /// to CPU 1 and, with three cores or more, the subscriber to CPU 2, so that wake-ups cross
    /// the same cores on both paths.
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

/// The version of [`LatencyReport`]'s fields (`docs/events.md`): within one, fields may be
/// added, never removed or retyped.
pub const LATENCY_REPORT_SCHEMA: &str = "jointwatch.bench-latency.v1";

/// The measured figures.
#[derive(Debug, Clone, Serialize)]
pub struct LatencyReport {
    /// [`LATENCY_REPORT_SCHEMA`].
    pub schema: &'static str,
    pub machine: String,
    /// Wait mode.
    pub mode: &'static str,
    /// The daemon's model.
    pub model: String,
    /// Publish rate, Hz.
    pub rate_hz: f64,
    /// Every k-th sample made an event.
    pub every: u64,
    pub rounds: u32,
    /// Whether the processes were pinned (bench on CPU 0, daemon or relay on CPU 1).
    pub pinned: bool,
    /// Publish to receipt through the daemon, ns.
    pub daemon: Percentiles,
    /// Publish to receipt through the raw relay, ns.
    pub baseline: Percentiles,
    /// Daemon over baseline.
    pub ratio: Ratios,
    /// Daemon path split at the daemon's decision time stamp: publish to decision (hop 1 and
    /// its wake-up), decision to receipt (the work after it, publishing, hop 2 and its wake-up).
    pub daemon_hops: [Percentiles; 2],
    /// The same split of the baseline path (its relay stamps the time it received the sample).
    pub baseline_hops: [Percentiles; 2],
    /// The daemon's own per-sample compute time (receive to events published), ns, last round.
    pub daemon_compute: Percentiles,
    /// Events the daemon published / the subscriber received (all rounds, warm-up included).
    pub daemon_events: [u64; 2],
    /// Messages the relay published / the subscriber received.
    pub baseline_events: [u64; 2],
}

/// What one path (daemon or relay) of one round gave.
struct Leg {
    hist: Histogram<u64>,
    /// Publish to the relay's or daemon's decision time stamp (hop 1 with its wake-up).
    hop1: Histogram<u64>,
    /// Decision to receipt (work, publish, hop 2 with its wake-up).
    hop2: Histogram<u64>,
    published: u64,
    received: u64,
}

/// Merged figures of one path over all rounds.
struct Merged {
    e2e: Histogram<u64>,
    hop1: Histogram<u64>,
    hop2: Histogram<u64>,
    events: [u64; 2],
}

impl Merged {
    fn new() -> Self {
        Merged {
            e2e: histogram(),
            hop1: histogram(),
            hop2: histogram(),
            events: [0; 2],
        }
    }

    fn add(&mut self, l: &Leg) -> Result<(), BenchError> {
        for (a, b) in [
            (&mut self.e2e, &l.hist),
            (&mut self.hop1, &l.hop1),
            (&mut self.hop2, &l.hop2),
        ] {
            a.add(b).map_err(|e| child_err("histogram", e))?;
        }
        self.events[0] += l.published;
        self.events[1] += l.received;
        Ok(())
    }
}

/// Runs the benchmark; `progress` gets a line per round.
// Long (80 lines): one loop of rounds owns the merged histograms and the compute time it
// reports; the report's fields are most of the rest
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
    let (mut d, mut b) = (Merged::new(), Merged::new());
    let mut compute = Percentiles::default();
    for r in 0..rounds {
        // Event mode: both paths at once, interleaved. Spin mode: one after the other (two
        // spinning processes would share the one core they are pinned to), alternating which
        // goes first.
        let plan: Vec<[bool; 2]> = match (cfg.mode, r % 2) {
            (WaitMode::Event, _) => vec![[true, true]],
            (WaitMode::Spin, 0) => vec![[true, false], [false, true]],
            (WaitMode::Spin, _) => vec![[false, true], [true, false]],
        };
        let (mut pd, mut pb) = (Percentiles::default(), Percentiles::default());
        for (k, active) in plan.iter().enumerate() {
            let (relay, daemon) = round(
                exe,
                cfg,
                samples,
                per_round,
                &format!("{r}_{k}"),
                *active,
                r % 2,
            )?;
            if let Some(l) = relay {
                b.add(&l)?;
                pb = Percentiles::of(&l.hist);
            }
            if let Some((l, c)) = daemon {
                d.add(&l)?;
                pd = Percentiles::of(&l.hist);
                compute = c;
            }
        }
        progress(&format!(
            "round {}/{rounds}: daemon p50 {:.1} us p99 {:.1} us; baseline p50 {:.1} us p99 {:.1} us ({} + {} events timed)",
            r + 1,
            pd.p50 as f64 / 1e3,
            pd.p99 as f64 / 1e3,
            pb.p50 as f64 / 1e3,
            pb.p99 as f64 / 1e3,
            pd.count,
            pb.count
        ));
    }
    let (dp, bp) = (Percentiles::of(&d.e2e), Percentiles::of(&b.e2e));
    let ratio = |a: u64, b: u64| a as f64 / (b.max(1)) as f64;
    Ok(LatencyReport {
        schema: LATENCY_REPORT_SCHEMA,
        machine: super::machine(),
        mode: cfg.mode.name(),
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
        daemon_hops: [Percentiles::of(&d.hop1), Percentiles::of(&d.hop2)],
        baseline_hops: [Percentiles::of(&b.hop1), Percentiles::of(&b.hop2)],
        daemon_compute: compute,
        daemon_events: d.events,
        baseline_events: b.events,
    })
}

/// What a round gave: the relay's path, and the daemon's with its compute time (for the paths
/// that were active).
type RoundLegs = (Option<Leg>, Option<(Leg, Percentiles)>);

/// The two robots of a round: 0 goes through the relay, 1 through the daemon.
const ROBOTS: [&str; 2] = ["bench-relay", "bench-daemon"];

/// One round with the active paths (relay, daemon) side by side; returns what each active
/// path gave (the daemon's with its own compute time).
// Long (163 lines): one round's subscriber thread, children and publishers in order: started,
// paced publishing, stopped, then each path's summary paired with what was timed
fn round(
    exe: &Path,
    cfg: &LatencyConfig,
    samples: &[PoseSample],
    n: u64,
    tag: &str,
    active: [bool; 2],
    phase: u32,
) -> Result<RoundLegs, BenchError> {
    let dom = Cell::new(exe, "jwbench", &format!("lat{tag}"));
    let robots = [RobotName::new(ROBOTS[0])?, RobotName::new(ROBOTS[1])?];
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = crossbeam::channel::bounded::<Result<(), String>>(1);
    let (started_tx, started_rx) = crossbeam::channel::bounded::<usize>(4);
    let sub = {
        let (dc, robots, stop) = (dom.domain().clone(), robots.clone(), stop.clone());
        let (mode, warmup, pin) = (cfg.mode, cfg.warmup, cfg.pin);
        std::thread::spawn(move || {
            if pin {
                // On two cores the subscriber shares CPU 0 with the producer; with three or
                // more it gets its own.
                super::pin_to_cpu(0, if super::online_cpus() >= 3 { 2 } else { 0 });
            }
            subscriber(&dc, &robots, mode, warmup, &stop, ready_tx, started_tx)
        })
    };
    ready_rx
        .recv()
        .map_err(|e| child_err("subscriber", e))?
        .map_err(|e| child_err("subscriber", e))?;
    let args: [Vec<String>; 2] = [
        vec![
            "bench".into(),
            "relay".into(),
            "--robot".into(),
            ROBOTS[0].into(),
            "--mode".into(),
            cfg.mode.name().into(),
            "--every".into(),
            cfg.every.to_string(),
            "--exit-after-samples".into(),
            n.to_string(),
        ],
        daemon_args(&[ROBOTS[1].to_string()], &cfg.model, cfg.mode, cfg.every, n),
    ];
    let mut children: [Option<CellChild>; 2] = [None, None];
    for t in 0..2 {
        if active[t] {
            let c = dom.spawn(["relay", "daemon"][t], &args[t])?;
            if cfg.pin {
                super::pin_to_cpu(c.pid(), 1);
            }
            children[t] = Some(c);
        }
    }
    let started = Instant::now();
    let mut up = [!active[0], !active[1]];
    while !up.iter().all(|u| *u) {
        if let Ok(i) = started_rx.recv_timeout(Duration::from_millis(50)) {
            up[i] = true;
        }
        for c in children.iter_mut().flatten() {
            c.check_alive()?;
        }
        if started.elapsed() > Duration::from_secs(20) {
            return Err(child_err(
                "relay or daemon",
                "sent no start event within 20 s",
            ));
        }
    }
    let mut publishers = Vec::new();
    for t in 0..2 {
        if active[t] {
            publishers.push((t, PosePublisher::new(dom.domain(), &robots[t])?));
        }
    }
    let period_ns = (1e9 / cfg.rate_hz.max(1.0)) as u64;
    let t0 = monotonic_ns() + 1_000_000;
    for k in 0..n {
        for (t, publisher) in &mut publishers {
            // One path's samples fall half a period after the other's; which one alternates
            // from round to round, so that neither always has the same place in the cycle.
            let late = (*t as u64 + u64::from(phase)) % 2;
            let deadline = t0 + k * period_ns + late * period_ns / 2;
            let now = monotonic_ns();
            if deadline > now {
                // Sleep, never spin: on a small machine a spinning producer would take the
                // core a spinning daemon or subscriber needs. Each sample carries its own
                // publish time, so when it goes out does not matter.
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
    }
    let [relay, daemon] = children;
    let relay_out = relay
        .map(|c| c.finish(Duration::from_secs(30)))
        .transpose()?;
    let daemon_out = daemon
        .map(|c| c.finish(Duration::from_secs(30)))
        .transpose()?;
    // Let the last events arrive, then stop the subscriber.
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::Relaxed);
    let [rt, dt] = sub
        .join()
        .map_err(|_| child_err("subscriber", "panicked"))?
        .map_err(|e| child_err("subscriber", e))?;
    let relay_leg = match relay_out {
        Some(out) => {
            let line = out.lines().rev().find(|l| l.starts_with('{')).unwrap_or("");
            let rs: super::relay::RelaySummary = serde_json::from_str(line)
                .map_err(|e| child_err("relay", format!("unreadable summary ({e}): {out:?}")))?;
            Some(Leg {
                hist: rt.e2e,
                hop1: rt.hop1,
                hop2: rt.hop2,
                published: rs.events,
                received: rt.received,
            })
        }
        None => None,
    };
    let daemon_leg = match daemon_out {
        Some(out) => {
            let ds = super::parse_daemon_summary(&out)?;
            let r = ds
                .robots
                .first()
                .ok_or_else(|| child_err("daemon", "summary without robots"))?;
            let p = r.processing_ns;
            let compute = Percentiles {
                count: r.counters.samples_in,
                p50: p[0],
                p90: p[1],
                p99: p[2],
                p999: p[3],
                max: p[4],
            };
            Some((
                Leg {
                    hist: dt.e2e,
                    hop1: dt.hop1,
                    hop2: dt.hop2,
                    published: r.counters.verdicts_out,
                    received: dt.received,
                },
                compute,
            ))
        }
        None => None,
    };
    Ok((relay_leg, daemon_leg))
}

/// What the subscriber measured on one path.
struct Timed {
    e2e: Histogram<u64>,
    hop1: Histogram<u64>,
    hop2: Histogram<u64>,
    received: u64,
}

/// The subscriber: times every verdict from its sample's publish to now, per robot; the
/// fault events tell it when each path has started.
// Long (102 lines): sets up the ports and reactor, then one loop owns them and the histograms:
// start events, wake-ups, the drain and the timing of each verdict
fn subscriber(
    dc: &DomainConfig,
    robots: &[RobotName; 2],
    mode: WaitMode,
    warmup: u64,
    stop: &AtomicBool,
    ready: crossbeam::channel::Sender<Result<(), String>>,
    started: crossbeam::channel::Sender<usize>,
) -> Result<[Timed; 2], String> {
    let setup = || -> Result<_, jointwatch_ipc::IpcError> {
        let node = dc.node::<ipc::Service>("jointwatch-bench-subscriber")?;
        let mut ports = Vec::new();
        for r in robots {
            let ch = services::verdict(&node, r)?;
            // A spinning subscriber has no listener (nothing to notify).
            let listener = match mode {
                WaitMode::Event => Some(ch.listener()?),
                WaitMode::Spin => None,
            };
            let faults = services::fault(&node, r)?.subscriber()?;
            ports.push((ch.subscriber()?, listener, faults));
        }
        Ok((ports, node))
    };
    let (ports, _node) = match setup() {
        Ok(p) => {
            let _ = ready.send(Ok(()));
            p
        }
        Err(e) => {
            let _ = ready.send(Err(e.to_string()));
            return Err(e.to_string());
        }
    };
    // It waits as daemon and relay do (epoll on the listeners).
    let mut reactor = Reactor::new().map_err(|e| format!("epoll: {e}"))?;
    for (i, (_, l, _)) in ports.iter().enumerate() {
        if let Some(l) = l {
            // SAFETY: the listener outlives the reactor's use of its descriptor.
            let fd = unsafe { l.file_descriptor().native_handle() };
            reactor
                .add(fd, i as u64)
                .map_err(|e| format!("epoll: {e}"))?;
        }
    }
    let mut timed = [0, 1].map(|_| Timed {
        e2e: histogram(),
        hop1: histogram(),
        hop2: histogram(),
        received: 0,
    });
    loop {
        // Which ports to look at: in event mode only those whose wake-up fired, so that an
        // event is not time-stamped late by work on the other path's port.
        let mut look = [true; 2];
        if mode == WaitMode::Event {
            look = [false; 2];
            if let Ok(Woken::Ready(ready)) = reactor.wait(10) {
                for ev in ready {
                    look[(ev.u64 as usize).min(1)] = true;
                }
            }
        }
        for (i, (sub, listener, faults)) in ports.iter().enumerate() {
            while let Ok(Some(e)) = faults.receive() {
                if e.kind() == Some(EventKind::DaemonStarted) {
                    let _ = started.try_send(i);
                }
            }
            if !look[i] {
                continue;
            }
            let mut drained = false;
            loop {
                let Ok(Some(v)) = sub.receive() else {
                    let Some(l) = listener.as_ref().filter(|_| !drained) else {
                        break;
                    };
                    // Consume the wake-up after the first drain, then look once more.
                    let _ = l.try_wait(|_| {});
                    drained = true;
                    continue;
                };
                let now = monotonic_ns();
                let t = &mut timed[i];
                t.received += 1;
                if v.sample_seq >= warmup {
                    let (p, d) = (v.sample_publish_time_ns, v.decision_time_ns);
                    let _ = t.e2e.record(now.saturating_sub(p).max(1));
                    let _ = t.hop1.record(d.saturating_sub(p).max(1));
                    let _ = t.hop2.record(now.saturating_sub(d).max(1));
                }
            }
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(timed);
        }
        if mode == WaitMode::Spin {
            std::hint::spin_loop();
        }
    }
}
