//! Cross-process benchmarks (`jointwatch bench`): end-to-end latency against a raw iceoryx2
//! baseline, daemon throughput, soak, the MQTT bridge and the recorder, each in a private cell
//! (`jointwatch-cell`). This module owns what they share: the daemon arguments they measure,
//! percentile summaries and the description of the machine the figures come from.

pub mod latency;
pub mod live;
pub mod mqtt;
pub mod record;
pub mod relay;
pub mod soak;
pub mod text;
pub mod throughput;

use jointwatch_util::named::Named;

use hdrhistogram::Histogram;
use serde::Serialize;

use jointwatch_daemon::{DaemonSummary, WaitMode};

/// Why a benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// IPC set-up failed.
    #[error(transparent)]
    Ipc(#[from] jointwatch_ipc::IpcError),
    /// A child process could not be started or misbehaved.
    #[error("{what}: {detail}")]
    Child {
        /// Which child.
        what: String,
        /// What went wrong.
        detail: String,
    },
    /// A process of the bench's cell failed.
    #[error(transparent)]
    Cell(#[from] jointwatch_cell::CellError),
    /// Publishing failed.
    #[error(transparent)]
    Producer(#[from] jointwatch_rig::producer::ProducerError),
}

fn child_err(what: &str, detail: impl ToString) -> BenchError {
    BenchError::Child {
        what: what.into(),
        detail: detail.to_string(),
    }
}

/// CPUs online (not limited by this thread's affinity, unlike `available_parallelism`).
pub(crate) fn online_cpus() -> usize {
    // SAFETY: sysconf with a valid name has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    usize::try_from(n).unwrap_or(1).max(1)
}

/// Pins the calling thread to CPU 0 (the bench side) when `want` and the machine has two CPUs
/// or more; whether it did.
pub(crate) fn pin_bench_side(want: bool) -> bool {
    want && online_cpus() >= 2 && pin_to_cpu(0, 0)
}

/// Pins process or thread `tid` (0: the calling thread) to CPU `cpu`; false when the system
/// refused (fewer CPUs, or a restricted cpuset).
pub(crate) fn pin_to_cpu(tid: u32, cpu: usize) -> bool {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET and sched_setaffinity get a
    // pointer to it and its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(
            tid as libc::pid_t,
            std::mem::size_of::<libc::cpu_set_t>(),
            &set,
        ) == 0
    }
}

/// The daemon arguments a benchmark uses.
pub(crate) fn daemon_args(
    robots: &[String],
    model: &str,
    mode: WaitMode,
    every: u64,
    samples: u64,
) -> Vec<String> {
    let mut a: Vec<String> = vec!["daemon".into()];
    for r in robots {
        a.extend(["--robot".into(), format!("{r}={model}")]);
    }
    a.extend([
        "--mode".into(),
        mode.name().into(),
        "--verdict-every".into(),
        every.to_string(),
        "--exit-after-samples".into(),
        samples.to_string(),
        "--stale-after-ms".into(),
        "60000".into(),
        "--json".into(),
    ]);
    a
}

/// Parses the daemon's JSON summary.
pub(crate) fn parse_daemon_summary(out: &str) -> Result<DaemonSummary, BenchError> {
    Ok(jointwatch_cell::parse_summary("daemon", out)?)
}

/// Percentiles of a latency or time histogram, ns.
#[derive(Debug, Clone, Copy, Serialize, serde::Deserialize, Default)]
pub struct Percentiles {
    /// Values recorded.
    pub count: u64,
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Largest.
    pub max: u64,
}

impl Percentiles {
    /// Reads them off a histogram.
    pub fn of(h: &Histogram<u64>) -> Self {
        Percentiles {
            count: h.len(),
            p50: h.value_at_quantile(0.5),
            p90: h.value_at_quantile(0.9),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            max: h.max(),
        }
    }
}

/// A histogram for 1 ns .. 60 s at 3 significant digits.
pub fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid histogram bounds")
}

/// The machine the figures come from: CPU model, cores, kernel.
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = online_cpus();
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| s.trim().to_string())
        .unwrap_or_default();
    format!("{cpu}, {cores} cores, Linux {kernel}")
}

/// CPU time (user + system) a process has used, s; from /proc/PID/stat.
pub(crate) fn process_cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may hold spaces) start after the last ')'.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    // SAFETY: sysconf with a valid name has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some((utime + stime) / hz.max(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_time_of_this_process_is_read() {
        let t0 = process_cpu_seconds(std::process::id()).unwrap();
        let mut x = 0u64;
        let start = std::time::Instant::now();
        while start.elapsed().as_millis() < 50 {
            x = std::hint::black_box(x.wrapping_add(1));
        }
        let t1 = process_cpu_seconds(std::process::id()).unwrap();
        assert!(t1 >= t0, "{t0} {t1}");
        assert!(process_cpu_seconds(u32::MAX).is_none());
    }

    #[test]
    fn percentiles_read_off_a_histogram() {
        let mut h = histogram();
        for v in 1..=1000u64 {
            h.record(v * 1000).unwrap();
        }
        let p = Percentiles::of(&h);
        assert_eq!(p.count, 1000);
        assert!((p.p50 as i64 - 500_000).abs() < 1000, "{p:?}");
        assert!((p.max as i64 - 1_000_000).abs() < 1000, "{p:?}");
    }
}
