//! `bench record`: `jointwatch record` against K producers at R Hz (10 x 1 kHz by default):
//! every sample recorded (none lost to a full queue), and the recorder's CPU share of one core
//! while they run.

use std::path::Path;
use std::time::{Duration, Instant};

use serde::Serialize;

use super::{BenchError, child_err};
use jointwatch_cell::Cell;

/// What to run.
#[derive(Debug, Clone)]
pub struct RecordBenchConfig {
    /// Robots, each with its own producer.
    pub robots: usize,
    /// Each producer's rate, Hz.
    pub rate_hz: f64,
    /// How long the producers run, s.
    pub seconds: f64,
}

/// The version of [`RecordBenchReport`]'s fields (`docs/events.md`): within one, fields may be
/// added, never removed or retyped.
pub const RECORD_BENCH_REPORT_SCHEMA: &str = "jointwatch.bench-record.v1";

/// What the bench found.
#[derive(Debug, Clone, Serialize)]
pub struct RecordBenchReport {
    /// [`RECORD_BENCH_REPORT_SCHEMA`].
    pub schema: &'static str,
    /// CPU, cores, kernel.
    pub machine: String,
    pub robots: usize,
    /// Rate per robot, Hz.
    pub rate_hz: f64,
    /// Producer run time, s.
    pub seconds: f64,
    /// Samples the producers sent.
    pub sent: u64,
    /// Samples recorded.
    pub recorded: u64,
    /// Samples the recorder missed (sequence gaps).
    pub lost: u64,
    /// The recorder's CPU time over the producers' run, share of one core.
    pub recorder_cpu_share: f64,
    /// The file's size, bytes, and per recorded sample.
    pub bytes: u64,
    /// See `bytes`.
    pub bytes_per_sample: f64,
    /// Whether the target holds: nothing lost, under 5% of one core.
    pub target_met: bool,
}

/// The target: the recorder's share of one core.
pub const TARGET_CPU_SHARE: f64 = 0.05;

/// Runs it; the recording goes to a temporary file, removed afterwards.
// Long (100 lines): one benchmark in order: spawn the recorder, await its subscribers, run the
// producers inside its CPU clock readings, then read its summary; each a few lines
pub fn run(
    exe: &Path,
    cfg: &RecordBenchConfig,
    mut progress: impl FnMut(&str),
) -> Result<RecordBenchReport, BenchError> {
    let dom = Cell::new(exe, "jwbench", "record");
    let names: Vec<String> = (0..cfg.robots).map(|i| format!("rec{i}")).collect();
    let file = std::env::temp_dir().join(format!("jwbench-record-{}.mcap", std::process::id()));
    let mut args: Vec<String> = vec!["record".into(), "--json".into(), "-o".into()];
    args.push(file.display().to_string());
    for r in &names {
        args.extend(["--robot".into(), r.clone()]);
    }
    let mut recorder = dom.spawn("recorder", &args)?;
    // Ready once its subscriber of every robot is up: samples keep no history.
    let node = dom
        .domain()
        .node::<iceoryx2::prelude::ipc::Service>("jointwatch-bench-record")?;
    let end = Instant::now() + Duration::from_secs(30);
    for r in &names {
        let ch = jointwatch_ipc::services::pose(&node, &jointwatch_ipc::RobotName::new(r)?)?;
        while iceoryx2::prelude::PortFactory::dynamic_config(&ch.data).number_of_subscribers() == 0
        {
            recorder.check_alive()?;
            if Instant::now() > end {
                return Err(child_err("recorder", "not subscribed within 30 s"));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    progress(&format!(
        "{} producers at {} Hz for {} s into the recorder",
        cfg.robots, cfg.rate_hz, cfg.seconds
    ));
    let producers = names
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let a: Vec<String> = [
                "produce",
                "emulate",
                "--robot",
                r,
                "--program",
                "random",
                "--seed",
                &(i + 1).to_string(),
                "--rate",
                &cfg.rate_hz.to_string(),
                "--duration",
                &cfg.seconds.to_string(),
                "--json",
            ]
            .iter()
            .map(ToString::to_string)
            .collect();
            dom.spawn(&format!("producer {r}"), &a)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let cpu0 = super::process_cpu_seconds(recorder.pid()).unwrap_or(0.0);
    let t0 = Instant::now();
    let mut sent = 0u64;
    for p in producers {
        let out = p.finish(Duration::from_secs_f64(cfg.seconds + 60.0))?;
        let line = out.lines().rev().find(|l| l.starts_with('{')).unwrap_or("");
        let v: serde_json::Value = serde_json::from_str(line)
            .map_err(|e| child_err("producer", format!("unreadable summary ({e}): {out:?}")))?;
        sent += v["samples"].as_u64().unwrap_or(0);
    }
    let cpu = super::process_cpu_seconds(recorder.pid()).unwrap_or(0.0) - cpu0;
    let wall = t0.elapsed().as_secs_f64();
    let out = recorder.terminate(Duration::from_secs(10))?;
    let _ = std::fs::remove_file(&file);
    let line = out.lines().rev().find(|l| l.starts_with('{')).unwrap_or("");
    let s: serde_json::Value = serde_json::from_str(line)
        .map_err(|e| child_err("recorder", format!("unreadable summary ({e}): {out:?}")))?;
    let robots = s["robots"].as_array().cloned().unwrap_or_default();
    let sum = |k: &str| {
        robots
            .iter()
            .map(|r| r[k].as_u64().unwrap_or(0))
            .sum::<u64>()
    };
    let (recorded, lost) = (sum("samples"), sum("lost"));
    let bytes = s["bytes"].as_u64().unwrap_or(0);
    let share = cpu / wall.max(1e-9);
    Ok(RecordBenchReport {
        schema: RECORD_BENCH_REPORT_SCHEMA,
        machine: super::machine(),
        robots: cfg.robots,
        rate_hz: cfg.rate_hz,
        seconds: cfg.seconds,
        sent,
        recorded,
        lost,
        recorder_cpu_share: share,
        bytes,
        bytes_per_sample: bytes as f64 / recorded.max(1) as f64,
        target_met: lost == 0 && recorded == sent && share < TARGET_CPU_SHARE,
    })
}
