//! The cross-process benchmarks run end to end on small settings: every verdict the daemon and
//! the baseline relay publish is received and timed, and the saturated throughput runs (daemon
//! and raw relay) lose no sample. (The figures themselves are for benches/README.md, not for assertions here.)

use serde_json::Value;

use super::cli::jw;

fn json(out: &std::process::Output) -> Value {
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON report")
}

/// A bench's JSON report, exit 0 or 1: 1 is a time or CPU target missed on a loaded machine,
/// and the counts the caller checks hold either way.
pub(crate) fn report_allowing_a_missed_target(args: &[&str]) -> Value {
    let out = jw(args, "");
    assert!(
        matches!(out.status.code(), Some(0 | 1)),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_slice(&out.stdout).expect("a JSON report");
    let schema = report["schema"].as_str().unwrap_or_default();
    assert!(
        schema.starts_with("jointwatch.bench-") && schema.ends_with(".v1"),
        "a versioned report: {report}"
    );
    report
}

#[test]
fn latency_bench_times_every_verdict_through_daemon_and_baseline() {
    let out = jw(
        &[
            "bench",
            "latency",
            "--samples",
            "1400",
            "--rate",
            "2000",
            "--rounds",
            "1",
            "--json",
        ],
        "",
    );
    let r = json(&out);
    for (target, events) in [("daemon", "daemon_events"), ("baseline", "baseline_events")] {
        // 1400 samples, the first 500 not timed.
        let n = r[target]["count"].as_u64().unwrap();
        assert!(n >= 800, "{target}: {n} verdicts timed: {r}");
        assert!(r[target]["p50"].as_u64().unwrap() > 0, "{r}");
        let e = r[events].as_array().unwrap();
        assert_eq!(e[0], e[1], "{target}: published and received differ: {r}");
    }
    // The residual model infers from the 50th sample on; every inference makes a verdict.
    assert_eq!(r["daemon_events"][0].as_u64().unwrap(), 1400 - 49, "{r}");
    assert!(r["ratio"]["p50"].as_f64().unwrap() > 0.0, "{r}");
    assert!(
        r["daemon_compute"]["count"].as_u64().unwrap() == 1400,
        "{r}"
    );
}

#[test]
fn throughput_bench_loses_nothing_and_measures_the_nominal_load() {
    let out = jw(
        &[
            "bench",
            "throughput",
            "--robots",
            "2",
            "--samples",
            "4000",
            "--nominal-seconds",
            "1",
            "--rounds",
            "2",
            "--json",
        ],
        "",
    );
    let r = json(&out);
    let s = &r["saturated"];
    assert!(s["samples_per_s"].as_f64().unwrap() > 0.0, "{r}");
    // Both rounds of both the daemon and the raw relay saw every sample acknowledged, and the
    // daemon counted no gap.
    for runs in ["daemon_rounds", "baseline_rounds"] {
        let runs = r[runs].as_array().unwrap();
        assert_eq!(runs.len(), 2, "{r}");
        for run in runs {
            assert_eq!(run["lost"], 0, "{r}");
            assert!(run["samples"].as_u64().unwrap() > 2 * (4000 - 32), "{r}");
        }
    }
    assert!(r["ratio_to_baseline"].as_f64().unwrap() > 0.0, "{r}");
    let n = &r["nominal"];
    assert_eq!(n["samples"], 2500, "{r}");
    assert_eq!(n["lost"], 0, "{r}");
    let share = n["daemon_cpu_share"].as_f64().unwrap();
    assert!((0.0..1.0).contains(&share), "{r}");
}

/// With a joint reported off, the daemon ends every robot's run with a fault raised (so the
/// run measured the network on every sample), and still loses nothing; a healthy run raises
/// none (the default run above checks the rounds, this the fault state).
#[test]
fn throughput_bench_with_a_faulty_joint_raises_it_on_every_robot() {
    let run = |fault: &str| {
        let args = [
            "bench",
            "throughput",
            "--robots",
            "2",
            "--samples",
            "2000",
            "--nominal-seconds",
            "0",
            "--rounds",
            "1",
            "--fault-deg",
            fault,
            "--json",
        ];
        json(&jw(&args, ""))
    };
    let r = run("0.5");
    assert_eq!(r["fault_deg"], 0.5, "{r}");
    assert_eq!(r["saturated"]["raised_robots"], 2, "{r}");
    assert_eq!(r["saturated"]["lost"], 0, "{r}");
    let r = run("0");
    assert_eq!(r["saturated"]["raised_robots"], 0, "{r}");
}

#[test]
fn bench_rejects_an_unknown_model() {
    let out = jw(&["bench", "latency", "--model", "no-such-model.json"], "");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no-such-model.json"), "{err}");
}
