//! `jointwatch bench live`: the live inputs at rate. An emulator serves NatNet at the given
//! rate and RTDE at 500 Hz on loopback, `produce live` reads them into a daemon, all three in a
//! private cell, for a given time. It reports every count (frames served, received, published,
//! taken in, lost), the added latency from a frame's arrival to its sample's publication beside
//! the daemon's own per-sample processing in the same run, and whether the targets hold: no
//! sample lost, added latency p99 under `P99_TARGET_US` (50 us).

use std::fmt;
use std::path::Path;
use std::time::Duration;

use jointwatch_cell::{Cell, free_loopback, parse_summary, ready};
use jointwatch_daemon::DaemonSummary;
use jointwatch_rig::live::LiveSummary;
use serde::Serialize;

use crate::{BenchError, child_err};

/// The added latency's p99 target, us.
pub(crate) const P99_TARGET_US: f64 = 50.0;

const ROBOT: &str = "bench-live";

/// What a run is asked for.
#[derive(Debug, Clone, Copy)]
pub struct LiveBenchConfig {
    /// The camera's frame rate, Hz.
    pub rate_hz: f64,
    pub seconds: f64,
}

/// Samples flagged by the live producer, by why.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Flagged {
    pub joints_stale: u64,
    pub untracked: u64,
    pub not_running: u64,
}

/// The clocks' rates against CLOCK_MONOTONIC, ppm.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct DriftPpm {
    pub natnet: f64,
    pub rtde: f64,
}

/// The version of [`LiveBenchReport`]'s fields (`docs/events.md`): within one, fields may be
/// added, never removed or retyped.
pub const LIVE_BENCH_REPORT_SCHEMA: &str = "jointwatch.bench-live.v1";

/// What a run measured.
#[derive(Debug, Clone, Serialize)]
pub struct LiveBenchReport {
    /// [`LIVE_BENCH_REPORT_SCHEMA`].
    pub schema: &'static str,
    pub rate_hz: f64,
    pub seconds: f64,
    /// As the emulator counted them (none when it did not say).
    pub natnet_frames_served: Option<u64>,
    pub natnet_frames_received: u64,
    pub rtde_packages: u64,
    pub samples_published: u64,
    pub flagged: Flagged,
    pub daemon_samples_in: u64,
    pub daemon_lost: u64,
    /// Frame received to sample published: median, p99, max, us.
    pub added_latency_us: [f64; 3],
    /// The daemon's processing per sample in the same run (its summary's percentiles), ns.
    pub daemon_processing_ns: [u64; 5],
    pub drift_ppm: DriftPpm,
    pub targets_met: bool,
}

/// Runs the live chain for `cfg.seconds` and reads every process's summary.
// Long (92 lines): one live chain in order: daemon, emulator, produce live, then the report
// read from all three summaries; mostly argument lists and the report's fields
pub fn run(exe: &Path, cfg: &LiveBenchConfig) -> Result<LiveBenchReport, BenchError> {
    let cell = Cell::new(exe, "jwbenchlive", "");
    let io = |e: std::io::Error| child_err("loopback", e);
    let natnet = free_loopback(true).map_err(io)?;
    let rtde = free_loopback(false).map_err(io)?;
    let mut daemon = cell.spawn("daemon", &["daemon", "--robot", ROBOT, "--json"])?;
    if let Err(e) = ready::daemon_serves(cell.domain(), ROBOT, Duration::from_secs(30)) {
        daemon.check_alive()?;
        return Err(e.into());
    }
    let (rate, em_secs, secs) = (
        cfg.rate_hz.to_string(),
        (cfg.seconds + 2.0).to_string(),
        cfg.seconds.to_string(),
    );
    let (em, em_lines) = cell.spawn_serving(
        &[
            "produce",
            "emulate",
            "--robot",
            ROBOT,
            "--rate",
            &rate,
            "--duration",
            &em_secs,
            "--serve-natnet",
            &natnet,
            "--serve-rtde",
            &rtde,
        ],
        2,
    )?;
    let mut live = cell.command(&[
        "produce",
        "live",
        "--robot",
        ROBOT,
        "--natnet",
        &natnet,
        "--rigid-body",
        "tool",
        "--rtde",
        &rtde,
        "--duration",
        &secs,
        "--json",
    ]);
    let live = live
        .stderr(std::process::Stdio::null())
        .output()
        .map_err(|e| child_err("produce live", e))?;
    if !live.status.success() {
        return Err(child_err(
            "produce live",
            format!("failed ({})", live.status),
        ));
    }
    let l: LiveSummary = parse_summary("produce live", &String::from_utf8_lossy(&live.stdout))?;
    let d: DaemonSummary = parse_summary("daemon", &daemon.stop(Duration::from_secs(3))?)?;
    em.stop(Duration::from_secs(3))?;
    let natnet_frames_served = em_lines.join().unwrap_or_default().iter().find_map(|l| {
        l.strip_prefix("NatNet: ")
            .and_then(|r| r.split_whitespace().next()?.parse::<u64>().ok())
    });
    let r = d
        .robots
        .first()
        .ok_or_else(|| child_err("daemon", "its summary names no robot"))?;
    let lost = r.counters.lost;
    Ok(LiveBenchReport {
        schema: LIVE_BENCH_REPORT_SCHEMA,
        rate_hz: cfg.rate_hz,
        seconds: cfg.seconds,
        natnet_frames_served,
        natnet_frames_received: l.natnet.frames,
        rtde_packages: l.rtde.data,
        samples_published: l.samples,
        flagged: Flagged {
            joints_stale: l.joints_stale,
            untracked: l.untracked,
            not_running: l.not_running,
        },
        daemon_samples_in: r.counters.samples_in,
        daemon_lost: lost,
        added_latency_us: l.latency_us,
        daemon_processing_ns: r.processing_ns,
        drift_ppm: DriftPpm {
            natnet: l.natnet_drift_ppm,
            rtde: l.rtde_drift_ppm,
        },
        targets_met: lost == 0 && l.latency_us[1] < P99_TARGET_US && l.natnet.frames == l.samples,
    })
}

impl fmt::Display for LiveBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let lat = self.added_latency_us;
        writeln!(
            f,
            "bench live, {} Hz NatNet + 500 Hz RTDE for {} s: {} frames received, {} RTDE packages, {} samples published ({} flagged without joints), the daemon took in {} and lost {}",
            self.rate_hz,
            self.seconds,
            self.natnet_frames_received,
            self.rtde_packages,
            self.samples_published,
            self.flagged.joints_stale,
            self.daemon_samples_in,
            self.daemon_lost
        )?;
        writeln!(
            f,
            "  added latency, frame received to sample published: median {:.1} us, p99 {:.1} us, max {:.0} us (target p99 < {P99_TARGET_US} us); the daemon's processing per sample in the same run: median {} ns, p99 {} ns",
            lat[0], lat[1], lat[2], self.daemon_processing_ns[0], self.daemon_processing_ns[2]
        )?;
        writeln!(
            f,
            "  targets {}",
            if self.targets_met { "met" } else { "NOT met" }
        )
    }
}
