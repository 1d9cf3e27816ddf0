//! `bench soak`: one daemon serving K robots, each fed by its own `produce emulate` process at
//! R Hz, for M minutes, with the producers stopped (SIGTERM) and restarted one after another
//! on a schedule. Once a minute the daemon's resident memory, open file descriptors and its
//! processing p99 (as its status heartbeats report it) are read. At the end every sample is
//! accounted for: what the producers said they sent, against what the daemon counted as
//! received or lost.

use std::path::Path;
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use jointwatch_ipc::{RobotName, Status, services};
use serde::Serialize;

use super::{BenchError, child_err};
use jointwatch_cell::{Cell, CellChild};

/// What to run.
#[derive(Debug, Clone)]
pub struct SoakConfig {
    /// Robots, each with its own producer process.
    pub robots: usize,
    /// Publish rate of each producer, Hz.
    pub rate_hz: f64,
    /// Length of the run, minutes.
    pub minutes: f64,
    /// A producer is stopped and restarted this often (round robin), s; 0 for never.
    pub restart_every_s: f64,
    /// The daemon's model.
    pub model: String,
}

/// The daemon as read at one minute.
#[derive(Debug, Clone, Serialize)]
pub struct SoakMinute {
    /// Minutes since the start.
    pub minute: f64,
    /// Resident set size, KiB.
    pub rss_kib: u64,
    /// Open file descriptors.
    pub fds: u64,
    /// The largest per-robot processing p99 since start, ns (from the status heartbeats).
    pub p99_ns: u64,
    /// Samples received over all robots.
    pub samples_in: u64,
}

/// The version of [`SoakReport`]'s fields (`docs/events.md`): within one, fields may be
/// added, never removed or retyped.
pub const SOAK_REPORT_SCHEMA: &str = "jointwatch.bench-soak.v1";

/// What a soak found.
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    /// [`SOAK_REPORT_SCHEMA`].
    pub schema: &'static str,
    pub machine: String,
    pub robots: usize,
    /// Rate per robot, Hz.
    pub rate_hz: f64,
    /// Wall time, s.
    pub seconds: f64,
    /// Producer sessions run (first ones and restarts).
    pub producer_sessions: u64,
    /// Samples the producers said they sent.
    pub sent: u64,
    /// Samples the daemon received.
    pub received: u64,
    /// Samples the daemon counted as lost.
    pub lost: u64,
    /// Sessions the daemon saw end with their final count.
    pub sessions_ended: u64,
    /// `sent - received - lost`: samples counted nowhere (0 is the target).
    pub unaccounted: i64,
    /// Per robot: sent, received, lost, sessions ended with their final count.
    pub(crate) per_robot: Vec<[u64; 4]>,
    /// Producer sessions whose final count the daemon did not confirm in time.
    pub unconfirmed: u64,
    /// What the daemon did about connections iceoryx2 left down, over all robots.
    pub connection: jointwatch_daemon::ConnectionRepairs,
    /// Once a minute.
    pub minutes: Vec<SoakMinute>,
}

impl SoakReport {
    /// The first and the last minute's readings.
    pub fn first_last(&self) -> Option<(&SoakMinute, &SoakMinute)> {
        Some((self.minutes.first()?, self.minutes.last()?))
    }
}

fn producer_args(robot: &str, rate_hz: f64, seed: u64) -> Vec<String> {
    [
        "produce",
        "emulate",
        "--robot",
        robot,
        "--program",
        "random",
        "--seed",
        &seed.to_string(),
        "--rate",
        &rate_hz.to_string(),
        "--json",
    ]
    .iter()
    .map(ToString::to_string)
    .collect()
}

/// The `samples` a producer's JSON summary reports, and whether the daemon confirmed them.
fn samples_of(summary: &str, who: &str) -> Result<(u64, bool), BenchError> {
    let line = summary
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or("");
    let v: serde_json::Value = serde_json::from_str(line)
        .map_err(|e| child_err(who, format!("unreadable summary ({e}): {summary:?}")))?;
    let n = v["samples"]
        .as_u64()
        .ok_or_else(|| child_err(who, format!("no sample count in {line}")))?;
    Ok((n, v["delivery"] == "confirmed"))
}

fn rss_kib(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

fn open_fds(pid: u32) -> u64 {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|d| d.count() as u64)
        .unwrap_or(0)
}

/// Runs the soak; `progress` gets a line a minute.
// Long (170 lines): one soak owns the daemon, the producers, their seeds and sent counts and the
// minute readings: readiness, the restart loop, then the teardown that tallies them
pub fn run(
    exe: &Path,
    cfg: &SoakConfig,
    mut progress: impl FnMut(&str),
) -> Result<SoakReport, BenchError> {
    let dom = Cell::new(exe, "jwbench", "soak");
    let names: Vec<String> = (0..cfg.robots.max(1)).map(|i| format!("soak{i}")).collect();
    let mut args: Vec<String> = vec!["daemon".into()];
    for r in &names {
        args.extend(["--robot".into(), format!("{r}={}", cfg.model)]);
    }
    args.extend(
        [
            "--json",
            "--status-interval-ms",
            "1000",
            "--stale-after-ms",
            "5000",
        ]
        .iter()
        .map(ToString::to_string),
    );
    let mut daemon = dom.spawn("daemon", &args)?;
    let node = dom.domain().node::<ipc::Service>("jointwatch-bench-soak")?;
    let status: Vec<Subscriber<ipc::Service, Status, ()>> = names
        .iter()
        .map(|r| {
            let name = RobotName::new(r)?;
            services::status(&node, &name)?.subscriber()
        })
        .collect::<Result<_, jointwatch_ipc::IpcError>>()?;
    // Ready: a heartbeat of every robot.
    let mut latest: Vec<Option<Status>> = vec![None; names.len()];
    let ready_by = Instant::now() + Duration::from_secs(60);
    while latest.iter().any(Option::is_none) {
        daemon.check_alive()?;
        if Instant::now() > ready_by {
            return Err(child_err(
                "daemon",
                "no heartbeat of every robot within 60 s",
            ));
        }
        drain(&status, &mut latest);
        std::thread::sleep(Duration::from_millis(50));
    }
    let start = Instant::now();
    // Each session its own seed: 1, 2, ...
    let mut sessions = 0u64;
    let spawn = |i: usize, sessions: &mut u64| {
        *sessions += 1;
        dom.spawn(
            &format!("producer {}", names[i]),
            &producer_args(&names[i], cfg.rate_hz, *sessions),
        )
    };
    let mut producers: Vec<Option<CellChild>> = (0..names.len())
        .map(|i| spawn(i, &mut sessions).map(Some))
        .collect::<Result<_, _>>()?;
    let end = start + Duration::from_secs_f64(cfg.minutes.max(0.0) * 60.0);
    let mut next_restart =
        (cfg.restart_every_s > 0.0).then(|| start + Duration::from_secs_f64(cfg.restart_every_s));
    let mut next_minute = start + Duration::from_secs(60);
    let mut turn = 0usize;
    let mut sent = vec![0u64; names.len()];
    let mut unconfirmed = 0u64;
    let mut minutes = Vec::new();
    let read_minute = |latest: &[Option<Status>], pid: u32, now: Instant| SoakMinute {
        minute: (now - start).as_secs_f64() / 60.0,
        rss_kib: rss_kib(pid),
        fds: open_fds(pid),
        p99_ns: latest
            .iter()
            .flatten()
            .map(|s| s.processing_ns[2])
            .max()
            .unwrap_or(0),
        samples_in: latest.iter().flatten().map(|s| s.samples_in).sum(),
    };
    while Instant::now() < end {
        std::thread::sleep(Duration::from_millis(100));
        daemon.check_alive()?;
        drain(&status, &mut latest);
        let now = Instant::now();
        if next_restart.is_some_and(|t| now >= t) {
            let i = turn % producers.len();
            turn += 1;
            // The old one ends first: a robot takes one producer.
            if let Some(old) = producers[i].take() {
                let who = format!("producer {}", names[i]);
                let (n, ok) = samples_of(&old.terminate(Duration::from_secs(10))?, &who)?;
                sent[i] += n;
                unconfirmed += u64::from(!ok);
            }
            producers[i] = Some(spawn(i, &mut sessions)?);
            next_restart = Some(now + Duration::from_secs_f64(cfg.restart_every_s));
        }
        if now >= next_minute {
            let m = read_minute(&latest, daemon.pid(), now);
            progress(&format!(
                "minute {:.0}: daemon RSS {} KiB, {} fds, p99 {} ns, {} samples in, {} producer sessions",
                m.minute, m.rss_kib, m.fds, m.p99_ns, m.samples_in, sessions
            ));
            minutes.push(m);
            next_minute += Duration::from_secs(60);
        }
        for p in producers.iter_mut().flatten() {
            p.check_alive()?;
        }
    }
    if minutes.is_empty() {
        minutes.push(read_minute(&latest, daemon.pid(), Instant::now()));
    }
    for (i, p) in producers.into_iter().enumerate() {
        let Some(p) = p else { continue };
        let who = format!("producer {}", names[i]);
        let (n, ok) = samples_of(&p.terminate(Duration::from_secs(10))?, &who)?;
        sent[i] += n;
        unconfirmed += u64::from(!ok);
    }
    let seconds = start.elapsed().as_secs_f64();
    let summary = super::parse_daemon_summary(&daemon.terminate(Duration::from_secs(10))?)?;
    let per_robot: Vec<[u64; 4]> = names
        .iter()
        .zip(&sent)
        .map(|(name, &n)| {
            let c = summary
                .robots
                .iter()
                .find(|r| &r.robot == name)
                .map(|r| r.counters)
                .unwrap_or_default();
            [n, c.samples_in, c.lost, c.sessions_ended]
        })
        .collect();
    let sent: u64 = sent.iter().sum();
    let received: u64 = summary.robots.iter().map(|r| r.counters.samples_in).sum();
    let lost: u64 = summary.robots.iter().map(|r| r.counters.lost).sum();
    let sessions_ended = summary
        .robots
        .iter()
        .map(|r| r.counters.sessions_ended)
        .sum();
    let connection =
        summary
            .robots
            .iter()
            .fold(jointwatch_daemon::ConnectionRepairs::default(), |a, r| {
                jointwatch_daemon::ConnectionRepairs {
                    resubscribed: a.resubscribed + r.connection.resubscribed,
                    listener_renewed: a.listener_renewed + r.connection.listener_renewed,
                    unwoken_samples: a.unwoken_samples + r.connection.unwoken_samples,
                }
            });
    Ok(SoakReport {
        schema: SOAK_REPORT_SCHEMA,
        connection,
        machine: super::machine(),
        robots: names.len(),
        rate_hz: cfg.rate_hz,
        seconds,
        producer_sessions: sessions,
        sent,
        received,
        lost,
        sessions_ended,
        unaccounted: sent as i64 - received as i64 - lost as i64,
        per_robot,
        unconfirmed,
        minutes,
    })
}

/// Keeps the newest heartbeat of each robot.
fn drain(subs: &[Subscriber<ipc::Service, Status, ()>], latest: &mut [Option<Status>]) {
    for (s, l) in subs.iter().zip(latest.iter_mut()) {
        while let Ok(Some(st)) = s.receive() {
            *l = Some(*st);
        }
    }
}
