//! `jointwatch bench live`: the live inputs at rate. An emulator serves NatNet at `--rate` and
//! RTDE at 500 Hz on loopback, `produce live` reads them into a daemon, all three as processes
//! in a private domain, for `--seconds`. It reports every count (frames served, received,
//! published, taken in, lost), the added latency from a frame's arrival to its sample's
//! publication beside the daemon's own per-sample processing in the same run, and whether the
//! targets hold: 0 samples lost, added latency p99 under 50 us. Exit 2 when they do not.

use std::process::{Command, ExitCode, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use jointwatch_daemon::DaemonSummary;
use jointwatch_util::child::ChildGuard;
use serde_json::{Value, json};

#[derive(Debug, Args)]
pub struct LiveBenchArgs {
    /// The camera's frame rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Length of the run, s.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

/// The added latency's p99 target, us.
const P99_TARGET_US: f64 = 50.0;

pub fn run(a: LiveBenchArgs) -> Result<ExitCode> {
    super::check_rate(a.rate)?;
    if !(a.seconds.is_finite() && a.seconds >= 2.0) {
        bail!("--seconds must be at least 2");
    }
    let exe = std::env::current_exe().context("cannot find the jointwatch executable")?;
    jointwatch_ipc::DomainConfig::remove_leftovers_of_dead("jwbenchlive", None);
    let domain = format!("jwbenchlive_{}", std::process::id());
    let cmd = |args: &[&str]| {
        let mut c = Command::new(&exe);
        c.args(args)
            .env("JOINTWATCH_DOMAIN", &domain)
            .env("JOINTWATCH_LOG", "error")
            .stdin(Stdio::null());
        c
    };
    let natnet = super::serving::free_loopback(true)?;
    let rtde = super::serving::free_loopback(false)?;
    let mut daemon = ChildGuard::spawn(
        "daemon",
        cmd(&["daemon", "--robot", "bench-live", "--json"]).stdout(Stdio::piped()),
    )?;
    let (rate, em_secs, secs) = (
        a.rate.to_string(),
        (a.seconds + 2.0).to_string(),
        a.seconds.to_string(),
    );
    let (mut em, em_lines) = super::serving::spawn_serving(
        &mut cmd(&[
            "produce",
            "emulate",
            "--robot",
            "bench-live",
            "--rate",
            &rate,
            "--duration",
            &em_secs,
            "--serve-natnet",
            &natnet,
            "--serve-rtde",
            &rtde,
        ]),
        2,
    )?;
    eprintln!(
        "bench live: NatNet at {} Hz and RTDE at 500 Hz for {} s ...",
        a.rate, a.seconds
    );
    let live = cmd(&[
        "produce",
        "live",
        "--robot",
        "bench-live",
        "--natnet",
        &natnet,
        "--rigid-body",
        "tool",
        "--rtde",
        &rtde,
        "--duration",
        &secs,
        "--json",
    ])
    .stdout(Stdio::piped())
    .stderr(Stdio::null())
    .output()?;
    if !live.status.success() {
        bail!("produce live failed ({})", live.status);
    }
    let l: Value = serde_json::from_slice(&live.stdout).context("produce live's summary")?;
    daemon.stop(Duration::from_secs(3));
    em.stop(Duration::from_secs(3));
    let d: DaemonSummary = serde_json::from_slice(&daemon.into_child().wait_with_output()?.stdout)
        .context("the daemon's summary")?;
    let frames_served = em_lines.join().unwrap_or_default().iter().find_map(|l| {
        l.strip_prefix("NatNet: ")
            .and_then(|r| r.split_whitespace().next()?.parse::<u64>().ok())
    });
    jointwatch_ipc::DomainConfig::new(&domain).remove_leftovers();
    let r = d
        .robots
        .first()
        .context("the daemon's summary names no robot")?;
    let lat = |i: usize| l["latency_us"][i].as_f64().unwrap_or(f64::NAN);
    let lost = r.counters.lost;
    let met = lost == 0 && lat(1) < P99_TARGET_US && l["natnet"]["frames"] == l["samples"];
    let out = json!({
        "rate_hz": a.rate, "seconds": a.seconds,
        "natnet_frames_served": frames_served, "natnet_frames_received": l["natnet"]["frames"],
        "rtde_packages": l["rtde"]["data"], "samples_published": l["samples"],
        "flagged": {"joints_stale": l["joints_stale"], "untracked": l["untracked"], "not_running": l["not_running"]},
        "daemon_samples_in": r.counters.samples_in, "daemon_lost": lost,
        "added_latency_us": l["latency_us"], "daemon_processing_ns": r.processing_ns,
        "drift_ppm": {"natnet": l["natnet_drift_ppm"], "rtde": l["rtde_drift_ppm"]},
        "targets_met": met,
    });
    if a.json {
        println!("{out}");
    } else {
        println!(
            "bench live, {} Hz NatNet + 500 Hz RTDE for {} s: {} frames received, {} RTDE packages, {} samples published ({} flagged without joints), the daemon took in {} and lost {}",
            a.rate,
            a.seconds,
            l["natnet"]["frames"],
            l["rtde"]["data"],
            l["samples"],
            l["joints_stale"],
            r.counters.samples_in,
            lost
        );
        println!(
            "  added latency, frame received to sample published: median {:.1} us, p99 {:.1} us, max {:.0} us (target p99 < {P99_TARGET_US} us); the daemon's processing per sample in the same run: median {} ns, p99 {} ns",
            lat(0),
            lat(1),
            lat(2),
            r.processing_ns[0],
            r.processing_ns[2]
        );
        println!("  targets {}", if met { "met" } else { "NOT met" });
    }
    Ok(if met {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    })
}
