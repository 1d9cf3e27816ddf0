//! `jointwatch demo`: the whole pipeline on its embedded defaults. It starts the emulated rig,
//! the daemon and a watcher as three processes in a private iceoryx2 domain, injects a joint
//! offset after a few seconds, shows it raised and how fast, removes it, shows it cleared, and
//! ends by itself.

use std::io::{BufRead, BufReader};
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use jointwatch_daemon::DaemonSummary;
use jointwatch_ipc::EventKind;
use jointwatch_ipc::record::EventRecord;
use jointwatch_util::child::ChildGuard;

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Keep running (a fault on each joint in turn, every 20 s) until Ctrl-C.
    #[arg(long)]
    forever: bool,
    /// Joint that gets the offset.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(1..=6))]
    joint: u8,
    /// Size of the offset, deg.
    #[arg(long, default_value_t = 0.5)]
    deg: f64,
    /// Camera rate, Hz.
    #[arg(long, default_value_t = 250.0)]
    rate: f64,
    /// Motion program: random (point-to-point moves) or paper (the paper's trajectory).
    #[arg(long, default_value = "random")]
    program: String,
    /// The daemon's model: builtin:residual (any trajectory) or builtin:paper (the paper's
    /// network, paper trajectory only), or a model file.
    #[arg(long, default_value = jointwatch_detect::registry::DEFAULT_MODEL)]
    model: String,
    /// Run the chain a real cell runs: the emulator serves NatNet and RTDE on loopback (an
    /// emulated Motive and UR controller) and `produce live` reads them and publishes.
    #[arg(long, conflicts_with = "forever")]
    live: bool,
}

const ONSET_S: f64 = 5.0;
const REMOVE_S: f64 = 13.0;
const RUN_S: f64 = 18.0;

pub fn run(a: DemoArgs) -> Result<ExitCode> {
    let exe = std::env::current_exe().context("cannot find the jointwatch executable")?;
    jointwatch_ipc::DomainConfig::remove_leftovers_of_dead("jwdemo", None);
    let domain = format!("jwdemo_{}", std::process::id());
    let robot = "demo-ur10";
    let mut producer_args: Vec<String> = vec![
        "produce".into(),
        "emulate".into(),
        "--robot".into(),
        robot.into(),
        "--program".into(),
        a.program.clone(),
    ];
    producer_args.extend([
        "--rate".into(),
        a.rate.to_string(),
        "--seed".into(),
        "1".into(),
        "--json".into(),
    ]);
    if a.forever {
        for k in 0..5000u32 {
            let j = (k % 6) + 1;
            let at = 20.0 * f64::from(k) + ONSET_S;
            producer_args.extend([
                "--fault".into(),
                format!(
                    "joint={j},deg={},at={at},until={}",
                    a.deg,
                    at + (REMOVE_S - ONSET_S)
                ),
            ]);
        }
    } else {
        producer_args.extend([
            "--fault".into(),
            format!(
                "joint={},deg={},at={ONSET_S},until={REMOVE_S}",
                a.joint, a.deg
            ),
        ]);
        producer_args.extend(["--duration".into(), RUN_S.to_string()]);
    }
    println!("jointwatch demo");
    println!(
        "  an emulated UR10 runs program '{}', seen by an emulated OptiTrack V120:Trio",
        a.program
    );
    println!(
        "  (0.5 mm along / 0.12 mm across the line of sight, 0.05 deg) at {} Hz, with a WT61CL on the tool;",
        a.rate
    );
    println!(
        "  the daemon runs model {} on every sample; iceoryx2 domain {domain}",
        a.model
    );
    let quiet = |c: &mut Command| {
        c.env("JOINTWATCH_DOMAIN", &domain)
            .env("JOINTWATCH_LOG", "error")
            .stdin(Stdio::null());
    };
    let mut daemon_cmd = Command::new(&exe);
    daemon_cmd
        .args(["daemon", "--robot", robot, "--json"])
        .stdout(Stdio::piped());
    quiet(&mut daemon_cmd);
    let mut daemon = ChildGuard::spawn("daemon", &mut daemon_cmd)?;
    let mut watch_cmd = Command::new(&exe);
    watch_cmd
        .args(["watch", "--robot", robot, "--json", "--no-status"])
        .stdout(Stdio::piped());
    quiet(&mut watch_cmd);
    let mut watcher = ChildGuard::spawn("watch", &mut watch_cmd)?;
    std::thread::sleep(Duration::from_millis(400));
    if let Some(s) = daemon.try_status() {
        bail!("the daemon exited at start ({s})");
    }
    let (tx, rx) = crossbeam::channel::unbounded::<String>();
    let out = watcher
        .child_mut()
        .stdout
        .take()
        .context("watcher stdout")?;
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    // With --live: the emulator serves the rig's protocols and publishes nothing; the producer
    // the daemon hears is `produce live`, reading them.
    let _emulator = if a.live {
        let natnet = super::serving::free_loopback(true)?;
        let rtde = super::serving::free_loopback(false)?;
        let mut em_args = producer_args.clone();
        em_args.extend([
            "--serve-natnet".into(),
            natnet.clone(),
            "--serve-rtde".into(),
            rtde.clone(),
        ]);
        // The emulator outlives the live producer by a second, so that it ends first.
        if let Some(i) = em_args.iter().position(|x| x == "--duration") {
            em_args[i + 1] = (RUN_S + 1.0).to_string();
        }
        let mut em_cmd = Command::new(&exe);
        em_cmd.args(&em_args);
        quiet(&mut em_cmd);
        let (em, _rest) = super::serving::spawn_serving(&mut em_cmd, 2)?;
        println!(
            "  the emulator serves NatNet at {natnet} and RTDE at {rtde}; produce live reads them"
        );
        producer_args = vec![
            "produce".into(),
            "live".into(),
            "--robot".into(),
            robot.into(),
            "--natnet".into(),
            natnet.clone(),
            "--rigid-body".into(),
            "tool".into(),
            "--rtde".into(),
            rtde.clone(),
            "--duration".into(),
            RUN_S.to_string(),
            "--json".into(),
        ];
        Some(em)
    } else {
        None
    };
    let mut prod_cmd = Command::new(&exe);
    prod_cmd.args(&producer_args).stdout(Stdio::piped());
    quiet(&mut prod_cmd);
    let mut producer = ChildGuard::spawn("producer", &mut prod_cmd)?;
    let started = Instant::now();
    println!(
        "  [ 0.0 s] producer, daemon and watcher started (pids {}, {}, {})",
        producer.pid(),
        daemon.pid(),
        watcher.pid()
    );
    if !a.forever {
        println!(
            "  the emulator will add {:+} deg to joint {} at t = {ONSET_S} s and remove it at t = {REMOVE_S} s",
            a.deg, a.joint
        );
    }
    let mut raised_ok = false;
    let mut cleared = false;
    loop {
        if let Ok(line) = rx.recv_timeout(Duration::from_millis(100)) {
            show_event(
                &line,
                a.rate,
                a.joint,
                &mut raised_ok,
                &mut cleared,
                a.forever,
            );
        }
        if producer.try_status().is_some() {
            break;
        }
    }
    // Drain what the daemon still sends, then stop it and the watcher.
    let end = Instant::now() + Duration::from_millis(400);
    while let Ok(line) = rx.recv_deadline(end) {
        show_event(
            &line,
            a.rate,
            a.joint,
            &mut raised_ok,
            &mut cleared,
            a.forever,
        );
    }
    daemon.stop(Duration::from_secs(3));
    watcher.stop(Duration::from_secs(1));
    let prod_out = producer.into_child().wait_with_output()?;
    let daemon_out = daemon.into_child().wait_with_output()?;
    let p: serde_json::Value = serde_json::from_slice(&prod_out.stdout).unwrap_or_default();
    let d: DaemonSummary =
        serde_json::from_slice(&daemon_out.stdout).context("the daemon's summary")?;
    jointwatch_ipc::DomainConfig::new(&domain).remove_leftovers();
    let r = d
        .robots
        .first()
        .context("the daemon's summary names no robot")?;
    println!(
        "  [{:4.1} s] done: the producer sent {} samples; the daemon took in {}, lost {}, rejected {}; processing per sample p50 {} ns, p99 {} ns",
        started.elapsed().as_secs_f64(),
        p["samples"],
        r.counters.samples_in,
        r.counters.lost,
        r.counters.rejected,
        r.processing_ns[0],
        r.processing_ns[2]
    );
    if a.forever || (raised_ok && cleared) {
        println!("demo finished: the offset was raised on the right joint and cleared.");
        Ok(ExitCode::SUCCESS)
    } else {
        println!(
            "demo finished, but the offset was {}",
            if raised_ok {
                "not cleared"
            } else {
                "not raised on the right joint"
            }
        );
        Ok(ExitCode::from(1))
    }
}

fn show_event(
    line: &str,
    rate: f64,
    joint: u8,
    raised_ok: &mut bool,
    cleared: &mut bool,
    forever: bool,
) {
    let Ok(line) = serde_json::from_str::<WatchedEvent>(line) else {
        return;
    };
    let e = &line.event;
    let t = e.trigger_seq as f64 / rate;
    let e2e = line.end_to_end_us;
    let j = u64::from(e.joint);
    let Some(kind) = e.kind.known() else {
        return;
    };
    match kind {
        EventKind::Raised => {
            let onset = if forever {
                (t / 20.0).floor() * 20.0 + ONSET_S
            } else {
                ONSET_S
            };
            let deg = e
                .offset_deg
                .map(|d| format!(", offset {d:+.3} deg"))
                .unwrap_or_default();
            println!(
                "  [{t:4.1} s] FAULT RAISED on joint {j}{deg}: {:.0} ms after the offset appeared; the event reached the watcher {:.0} us after the triggering sample was published",
                1e3 * (t - onset),
                e2e
            );
            *raised_ok |= j == u64::from(joint) || forever;
        }
        EventKind::Reassigned => {
            println!("  [{t:4.1} s] FAULT REASSIGNED to joint {j}");
            *raised_ok |= j == u64::from(joint) || forever;
        }
        EventKind::Cleared => {
            let removed = if forever {
                (t / 20.0).floor() * 20.0 + REMOVE_S
            } else {
                REMOVE_S
            };
            println!(
                "  [{t:4.1} s] fault on joint {j} cleared, {:.0} ms after the offset was removed",
                1e3 * (t - removed)
            );
            *cleared = true;
        }
        EventKind::Estimate => {
            let deg = e.offset_deg.unwrap_or(f64::NAN);
            println!(
                "  [{t:4.1} s] refined estimate of the offset on joint {j}: {deg:+.3} deg (a second of samples since onset)"
            );
        }
        EventKind::SensorStale => println!("  [  end ] the producer stopped: sensor stale"),
        _ => {}
    }
}

/// An event line of `watch --json` (`docs/events.md`): the event and what the demo prints of
/// the watcher's latency.
#[derive(serde::Deserialize)]
struct WatchedEvent {
    #[serde(flatten)]
    event: EventRecord,
    end_to_end_us: f64,
}
