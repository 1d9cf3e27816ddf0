//! `jointwatch bench throughput`: how many samples per second one daemon thread sustains. K
//! robots' samples are published as fast as the daemon takes them, without a single sequence
//! gap: the publisher keeps at most `CREDIT` samples in flight per robot (fewer than the pose
//! buffer holds) and learns what the daemon has done from the verdicts it publishes every
//! `ACK_EVERY` samples. The baseline, in the same run and the same way: the raw iceoryx2
//! relay ([`super::relay`]) consuming the same K robots; the two alternate over several rounds
//! so that a change in the shared machine's state hits both. Then the CPU share of the daemon
//! at a nominal load (10 robots at 250 Hz, each sample notified, as separate producers would).

use jointwatch_util::named::Named;
use std::path::Path;
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::wire::Verdict;
use jointwatch_ipc::{DomainConfig, EventKind, FaultEvent, PoseSample, RobotName, services};
use serde::Serialize;

use super::{BenchError, child_err, daemon_args, process_cpu_seconds};
use jointwatch_cell::{Cell, CellChild};
use jointwatch_daemon::WaitMode;
use jointwatch_rig::producer::PosePublisher;

/// Samples in flight per robot: below the pose buffer (256), so nothing is ever overwritten.
pub(crate) const CREDIT: u64 = 192;
/// The daemon acknowledges every this many samples (a verdict each).
pub(crate) const ACK_EVERY: u64 = 32;
/// Samples published per robot before notifying.
const BATCH: u64 = 32;

/// What to measure.
#[derive(Debug, Clone)]
pub struct ThroughputConfig {
    /// Robots publishing at once.
    pub robots: usize,
    pub samples_per_robot: u64,
    /// The daemon's model.
    pub model: String,
    /// How the daemon waits.
    pub mode: WaitMode,
    /// Length of the nominal-load run, s (0 skips it).
    pub nominal_seconds: f64,
    /// Pin the publisher to CPU 0 and the daemon to CPU 1.
    pub pin: bool,
    /// Saturated rounds (each: the baseline, then the daemon).
    pub rounds: u32,
    /// How far off (deg) the samples report joint 2 (0: a healthy arm). Recorded in the report;
    /// the caller builds the samples.
    pub fault_deg: f64,
}

/// What consumes the samples in a saturated run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Consumer {
    Daemon,
    Relay,
}

/// One saturated run of the daemon, or of the baseline relay (which has no sequence-gap
/// counter or processing histogram: those fields are 0 for it).
#[derive(Debug, Clone, Serialize)]
pub struct Saturated {
    pub robots: usize,
    /// Samples the daemon processed and acknowledged in the timed span.
    pub samples: u64,
    /// The timed span, s.
    pub seconds: f64,
    /// Samples per second.
    pub samples_per_s: f64,
    /// Sequence gaps the daemon counted (must be 0).
    pub lost: u64,
    /// Daemon CPU time over the span (1.0 = one core busy the whole time; below about 0.9 the
    /// publisher, not the daemon, was the limit).
    pub daemon_cpu_share: f64,
    /// The daemon's per-sample processing time (p50, p99), ns.
    pub processing_ns: [u64; 2],
    /// Robots the daemon ended with a raised fault (0 for the relay).
    pub raised_robots: usize,
}

/// The nominal-load run.
#[derive(Debug, Clone, Serialize)]
pub struct Nominal {
    pub robots: usize,
    /// Rate per robot, Hz.
    pub rate_hz: f64,
    /// Length, s.
    pub seconds: f64,
    /// Samples processed.
    pub samples: u64,
    /// Sequence gaps (must be 0).
    pub lost: u64,
    /// Daemon CPU time over wall time (share of one core).
    pub daemon_cpu_share: f64,
    /// Daemon CPU time per sample, ns (wake-ups included).
    pub cpu_ns_per_sample: f64,
}

/// The version of [`ThroughputReport`]'s fields (`docs/events.md`): within one, fields may be
/// added, never removed or retyped.
pub const THROUGHPUT_REPORT_SCHEMA: &str = "jointwatch.bench-throughput.v1";

/// The measured figures.
#[derive(Debug, Clone, Serialize)]
pub struct ThroughputReport {
    /// [`THROUGHPUT_REPORT_SCHEMA`].
    pub schema: &'static str,
    pub machine: String,
    /// The daemon's model.
    pub model: String,
    /// How far off (deg) the samples reported joint 2 (0: a healthy arm).
    pub fault_deg: f64,
    /// Wait mode.
    pub mode: &'static str,
    /// Whether the publisher ran on CPU 0 and the daemon on CPU 1.
    pub pinned: bool,
    /// As fast as the daemon goes: the round with the median rate.
    pub saturated: Saturated,
    /// Every round's daemon run.
    pub daemon_rounds: Vec<Saturated>,
    /// Every round's baseline run (raw iceoryx2 relay, same robots and protocol).
    pub baseline_rounds: Vec<Saturated>,
    /// Median over the rounds of daemon rate / baseline rate in the same round.
    pub ratio_to_baseline: f64,
    /// 10 robots at 250 Hz.
    pub nominal: Option<Nominal>,
}

fn robot_names(k: usize) -> Result<Vec<RobotName>, BenchError> {
    (0..k)
        .map(|i| Ok(RobotName::new(&format!("bench-{i}"))?))
        .collect()
}

fn subscribers(
    node: &Node<ipc::Service>,
    robots: &[RobotName],
) -> Result<Vec<Subscriber<ipc::Service, FaultEvent, ()>>, BenchError> {
    robots
        .iter()
        .map(|r| Ok(services::fault(node, r)?.subscriber()?))
        .collect()
}

/// Each robot's verdict subscriber: the acknowledgements.
fn ack_subscribers(
    node: &Node<ipc::Service>,
    robots: &[RobotName],
) -> Result<Vec<Subscriber<ipc::Service, Verdict, ()>>, BenchError> {
    robots
        .iter()
        .map(|r| Ok(services::verdict(node, r)?.subscriber()?))
        .collect()
}

/// Waits for every robot's start event.
fn await_start(
    child: &mut CellChild,
    subs: &[Subscriber<ipc::Service, FaultEvent, ()>],
) -> Result<(), BenchError> {
    let mut seen = vec![false; subs.len()];
    let t = Instant::now();
    while !seen.iter().all(|s| *s) {
        for (i, s) in subs.iter().enumerate() {
            while let Ok(Some(e)) = s.receive() {
                seen[i] |= e.kind() == Some(EventKind::DaemonStarted);
            }
        }
        child.check_alive()?;
        if t.elapsed() > Duration::from_secs(20) {
            return Err(child_err("daemon or relay", "did not start within 20 s"));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

fn publishers(dc: &DomainConfig, robots: &[RobotName]) -> Result<Vec<PosePublisher>, BenchError> {
    robots
        .iter()
        .map(|r| Ok(PosePublisher::new(dc, r)?))
        .collect()
}

fn sample(samples: &[PoseSample], robot_id: u32, seq: u64, now: u64) -> PoseSample {
    PoseSample {
        robot_id,
        seq,
        sensor_time_ns: 1_000_000_000 + seq * 4_000_000,
        publish_time_ns: now,
        ..samples[(seq as usize) % samples.len()]
    }
}

/// Runs both parts; `progress` gets a line per part.
pub fn run(
    exe: &Path,
    cfg: &ThroughputConfig,
    samples: &[PoseSample],
    mut progress: impl FnMut(&str),
) -> Result<ThroughputReport, BenchError> {
    let pinned = super::pin_bench_side(cfg.pin);
    let cfg = &ThroughputConfig {
        pin: pinned,
        ..cfg.clone()
    };
    let (mut daemon_rounds, mut baseline_rounds) = (Vec::new(), Vec::new());
    for round in 1..=cfg.rounds.max(1) {
        let b = saturated(exe, cfg, samples, Consumer::Relay)?;
        let d = saturated(exe, cfg, samples, Consumer::Daemon)?;
        progress(&format!(
            "round {round}: daemon {:.0} samples/s ({} lost, CPU {:.0}%), raw relay {:.0} samples/s, ratio {:.2}",
            d.samples_per_s,
            d.lost,
            100.0 * d.daemon_cpu_share,
            b.samples_per_s,
            d.samples_per_s / b.samples_per_s
        ));
        daemon_rounds.push(d);
        baseline_rounds.push(b);
    }
    let mut ratios: Vec<f64> = daemon_rounds
        .iter()
        .zip(&baseline_rounds)
        .map(|(d, b)| d.samples_per_s / b.samples_per_s)
        .collect();
    ratios.sort_by(f64::total_cmp);
    let mut by_rate: Vec<&Saturated> = daemon_rounds.iter().collect();
    by_rate.sort_by(|a, b| a.samples_per_s.total_cmp(&b.samples_per_s));
    let saturated = by_rate[by_rate.len() / 2].clone();
    let nominal = if cfg.nominal_seconds > 0.0 {
        let n = nominal(exe, cfg, samples)?;
        progress(&format!(
            "nominal: {} robots at {} Hz for {:.0} s: daemon CPU {:.2}% of a core, {:.0} ns per sample, {} lost",
            n.robots,
            n.rate_hz,
            n.seconds,
            100.0 * n.daemon_cpu_share,
            n.cpu_ns_per_sample,
            n.lost
        ));
        Some(n)
    } else {
        None
    };
    Ok(ThroughputReport {
        schema: THROUGHPUT_REPORT_SCHEMA,
        machine: super::machine(),
        model: cfg.model.clone(),
        fault_deg: cfg.fault_deg,
        mode: cfg.mode.name(),
        pinned,
        saturated,
        daemon_rounds,
        baseline_rounds,
        ratio_to_baseline: ratios[ratios.len() / 2],
        nominal,
    })
}

// Long (125 lines): one saturated run: spawn the consumer, the credit loop over publishers and
// acks inside the CPU clock readings, then the summary read against the same counts
fn saturated(
    exe: &Path,
    cfg: &ThroughputConfig,
    samples: &[PoseSample],
    consumer: Consumer,
) -> Result<Saturated, BenchError> {
    let dom = Cell::new(exe, "jwbench", "tput");
    let robots = robot_names(cfg.robots.max(1))?;
    let node = dom.domain().node::<ipc::Service>("jointwatch-bench-acks")?;
    let subs = subscribers(&node, &robots)?;
    let acks = ack_subscribers(&node, &robots)?;
    let n = cfg.samples_per_robot.max(4 * CREDIT);
    let names: Vec<String> = robots.iter().map(ToString::to_string).collect();
    let total = n * robots.len() as u64;
    let mut child = match consumer {
        Consumer::Daemon => {
            let args = daemon_args(&names, &cfg.model, cfg.mode, ACK_EVERY, total);
            dom.spawn("daemon", &args)?
        }
        Consumer::Relay => {
            let mut args: Vec<String> = vec!["bench".into(), "relay".into()];
            for r in &names {
                args.extend(["--robot".into(), r.clone()]);
            }
            args.extend([
                "--mode".into(),
                cfg.mode.name().into(),
                "--every".into(),
                ACK_EVERY.to_string(),
                "--exit-after-samples".into(),
                total.to_string(),
            ]);
            dom.spawn("relay", &args)?
        }
    };
    if cfg.pin {
        super::pin_to_cpu(child.pid(), 1);
    }
    await_start(&mut child, &subs)?;
    let mut pubs = publishers(dom.domain(), &robots)?;
    let mut acked = vec![0u64; robots.len()];
    // Done when every sample is out and acknowledged up to the last verdict (the daemon
    // acknowledges every ACK_EVERY-th): acknowledgements can catch up with a publisher that a
    // loaded machine holds back, so they alone do not say that everything was sent.
    let done = |acked: &[u64], pubs: &[PosePublisher]| {
        acked
            .iter()
            .zip(pubs)
            .all(|(a, p)| p.sent() == n && a + ACK_EVERY > n)
    };
    let cpu0 = process_cpu_seconds(child.pid()).unwrap_or(0.0);
    let t0 = monotonic_ns();
    let mut idle = 0u64;
    while !done(&acked, &pubs) {
        let mut progress = false;
        for (i, p) in pubs.iter_mut().enumerate() {
            let in_flight = p.sent() - acked[i];
            let batch = CREDIT
                .saturating_sub(in_flight)
                .min(n - p.sent())
                .min(BATCH);
            if batch > 0 {
                let id = p.robot_id();
                for _ in 0..batch {
                    p.send_quiet(|seq, now| sample(samples, id, seq, now))?;
                }
                p.notify()?;
                progress = true;
            }
            while let Ok(Some(v)) = acks[i].receive() {
                acked[i] = acked[i].max(v.sample_seq + 1);
            }
        }
        if !progress {
            idle += 1;
            if idle % 65_536 == 0 {
                child.check_alive()?;
            }
            // Out of credit on every robot: the daemon has up to CREDIT samples per robot
            // queued (hundreds of us of work), so sleep briefly instead of spinning, which on
            // a shared host takes cycles from the core under test.
            std::thread::sleep(Duration::from_micros(20));
        }
    }
    let t1 = monotonic_ns();
    let cpu1 = process_cpu_seconds(child.pid()).unwrap_or(cpu0);
    // The daemon ends after the last samples.
    for p in &mut pubs {
        p.notify()?;
    }
    let out = child.finish(Duration::from_secs(30))?;
    let (lost, worst, raised_robots) = match consumer {
        Consumer::Daemon => {
            let summary = super::parse_daemon_summary(&out)?;
            let worst = summary
                .robots
                .iter()
                .map(|r| r.processing_ns)
                .max_by_key(|p| p[2])
                .unwrap_or([0; 5]);
            (
                summary.robots.iter().map(|r| r.counters.lost).sum(),
                worst,
                summary
                    .robots
                    .iter()
                    .filter(|r| r.raised_joint != 0)
                    .count(),
            )
        }
        Consumer::Relay => (0, [0; 5], 0),
    };
    let seconds = (t1 - t0) as f64 / 1e9;
    let acked_total: u64 = acked.iter().sum();
    Ok(Saturated {
        robots: robots.len(),
        samples: acked_total,
        seconds,
        samples_per_s: acked_total as f64 / seconds,
        lost,
        daemon_cpu_share: (cpu1 - cpu0) / seconds,
        processing_ns: [worst[0], worst[2]],
        raised_robots,
    })
}

fn nominal(
    exe: &Path,
    cfg: &ThroughputConfig,
    samples: &[PoseSample],
) -> Result<Nominal, BenchError> {
    const ROBOTS: usize = 10;
    const RATE_HZ: f64 = 250.0;
    let dom = Cell::new(exe, "jwbench", "nominal");
    let robots = robot_names(ROBOTS)?;
    let node = dom.domain().node::<ipc::Service>("jointwatch-bench-acks")?;
    let subs = subscribers(&node, &robots)?;
    let per_robot = (cfg.nominal_seconds * RATE_HZ).round().max(1.0) as u64;
    let names: Vec<String> = robots.iter().map(ToString::to_string).collect();
    let args = daemon_args(
        &names,
        &cfg.model,
        WaitMode::Event,
        0,
        per_robot * ROBOTS as u64,
    );
    let mut child = dom.spawn("daemon", &args)?;
    if cfg.pin {
        super::pin_to_cpu(child.pid(), 1);
    }
    await_start(&mut child, &subs)?;
    let mut pubs = publishers(dom.domain(), &robots)?;
    // Robot r publishes at t0 + k / rate + r / (rate * robots): evenly spread, like separate
    // producers with their own clocks.
    let step_ns = (1e9 / (RATE_HZ * ROBOTS as f64)) as u64;
    let cpu0 = process_cpu_seconds(child.pid()).unwrap_or(0.0);
    let t0 = monotonic_ns() + 1_000_000;
    for k in 0..per_robot * ROBOTS as u64 {
        let deadline = t0 + k * step_ns;
        let now = monotonic_ns();
        if deadline > now {
            std::thread::sleep(Duration::from_nanos(deadline - now));
        }
        let p = &mut pubs[(k % ROBOTS as u64) as usize];
        let id = p.robot_id();
        p.send(|seq, now| sample(samples, id, seq, now))?;
    }
    // Let the daemon take the last samples, then read its CPU time before it exits.
    std::thread::sleep(Duration::from_millis(20));
    let t1 = monotonic_ns();
    let cpu1 = process_cpu_seconds(child.pid()).unwrap_or(cpu0);
    let summary = super::parse_daemon_summary(&child.finish(Duration::from_secs(30))?)?;
    let seconds = (t1 - t0) as f64 / 1e9;
    let total: u64 = summary.robots.iter().map(|r| r.counters.samples_in).sum();
    Ok(Nominal {
        robots: ROBOTS,
        rate_hz: RATE_HZ,
        seconds,
        samples: total,
        lost: summary.robots.iter().map(|r| r.counters.lost).sum(),
        daemon_cpu_share: (cpu1 - cpu0) / seconds,
        cpu_ns_per_sample: (cpu1 - cpu0) * 1e9 / total.max(1) as f64,
    })
}
