//! Producer, daemon and watcher as separate processes, each test in its own iceoryx2 domain:
//! faults raised on the right joint, healthy running quiet, a killed producer reported stale
//! and a new one picked up, slow and dead consumers cost the daemon nothing, bad samples are
//! counted, and replay + daemon + watch raise what `diagnose` raises.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crossbeam::channel::{Receiver, unbounded};
use jointwatch_cell::ready;
use jointwatch_daemon::DaemonSummary;
use jointwatch_ipc::{DomainConfig, PoseSample, RobotName, flags};
use jointwatch_util::child::ChildGuard;
use serde_json::Value;

use crate::cli::TempDir;

/// One test's private cell (`jointwatch-cell`); removes its domain's leftovers when dropped
/// (after its processes).
pub(crate) struct Cell {
    inner: jointwatch_cell::Cell,
}

/// How long a test waits for a process to come up.
const READY: Duration = Duration::from_secs(30);

impl Cell {
    pub(crate) fn new(test: &str) -> Self {
        Cell {
            inner: jointwatch_cell::Cell::new(
                env!("CARGO_BIN_EXE_jointwatch"),
                &format!("jwt_{test}"),
                "",
            )
            .log("warn"),
        }
    }

    pub(crate) fn inner(&self) -> &jointwatch_cell::Cell {
        &self.inner
    }

    pub(crate) fn cmd(&self, args: &[&str]) -> Command {
        let mut c = self.inner.command(args);
        c.stderr(Stdio::null());
        c
    }

    /// Runs `args`, which must succeed; returns what it printed.
    pub(crate) fn succeeds(&self, args: &[&str]) -> std::process::Output {
        let out = self.cmd(args).stderr(Stdio::piped()).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{args:?}: {err}");
        out
    }

    /// Runs `args`, which must fail as bad input does (exit 2); returns what it said.
    pub(crate) fn fails(&self, args: &[&str]) -> String {
        let out = self.cmd(args).stderr(Stdio::piped()).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        err
    }

    pub(crate) fn spawn(&self, name: &str, args: &[&str]) -> ChildGuard {
        ChildGuard::spawn(name, &mut self.cmd(args)).expect("the binary starts")
    }

    /// Spawns a process whose stdout lines arrive on a channel.
    pub(crate) fn spawn_lines(&self, name: &str, args: &[&str]) -> (ChildGuard, Receiver<String>) {
        let mut g = self.spawn(name, args);
        let out = g.child_mut().stdout.take().unwrap();
        let (tx, rx) = unbounded();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        (g, rx)
    }

    /// Starts `jointwatch watch ARGS...` and waits until it subscribes to the robot's fault
    /// events (they keep no history: a watcher still starting would miss the first).
    pub(crate) fn watch(&self, args: &[&str]) -> (ChildGuard, Receiver<String>) {
        let robot = args
            .iter()
            .position(|a| *a == "--robot")
            .map(|i| args[i + 1])
            .expect("a watch of one robot");
        let before = ready::fault_subscribers(&self.ipc(), robot).unwrap();
        let mut full = vec!["watch"];
        full.extend_from_slice(args);
        let (g, rx) = self.spawn_lines("watch", &full);
        ready::fault_subscribed(&self.ipc(), robot, before, READY).unwrap();
        (g, rx)
    }

    pub(crate) fn ipc(&self) -> DomainConfig {
        self.inner.domain().clone()
    }

    pub(crate) fn daemon(&self, robot: &str, extra: &[&str]) -> ChildGuard {
        let mut args = vec!["daemon", "--robot", robot, "--json"];
        args.extend_from_slice(extra);
        let d = self.spawn("daemon", &args);
        wait_for_service(&self.ipc(), robot);
        d
    }
}

/// Waits until the daemon serves `robot`: its pose service has a subscriber and a listener
/// (the daemon's), so that a producer started now is heard from its first sample.
pub(crate) fn wait_for_service(domain: &DomainConfig, robot: &str) {
    ready::daemon_serves(domain, robot, READY).unwrap();
}

/// Polls the robot's pose and fault services until `ready`.
pub(crate) fn wait_for_ports(
    domain: &DomainConfig,
    robot: &str,
    what: &str,
    ready: impl Fn(
        &jointwatch_ipc::services::Channel<iceoryx2::prelude::ipc::Service, PoseSample>,
        &jointwatch_ipc::services::Channel<
            iceoryx2::prelude::ipc::Service,
            jointwatch_ipc::FaultEvent,
        >,
    ) -> bool,
) {
    ready::wait_for_ports(domain, robot, what, READY, ready).unwrap();
}

pub(crate) fn json_lines(rx: &Receiver<String>, until: Duration) -> Vec<Value> {
    let end = Instant::now() + until;
    let mut out = Vec::new();
    while let Ok(l) = rx.recv_deadline(end) {
        if let Ok(v) = serde_json::from_str::<Value>(&l) {
            out.push(v);
        }
    }
    out
}

/// Reads lines until one satisfies `pred` (returns it) or the time is up.
pub(crate) fn wait_line(
    rx: &Receiver<String>,
    until: Duration,
    mut pred: impl FnMut(&Value) -> bool,
) -> Option<Value> {
    let end = Instant::now() + until;
    while let Ok(l) = rx.recv_deadline(end) {
        if let Ok(v) = serde_json::from_str::<Value>(&l)
            && pred(&v)
        {
            return Some(v);
        }
    }
    None
}

/// A valid sample of an arm standing still at a reachable pose, stamped `t`.
pub(crate) fn still_pose(robot_id: u32, seq: u64, t: u64) -> PoseSample {
    PoseSample {
        robot_id,
        flags: flags::JOINTS_VALID,
        seq,
        sensor_time_ns: t,
        publish_time_ns: t,
        joints_time_ns: 0,
        position_mm: [612.0, -256.1, 815.3],
        orientation_wxyz: [
            0.0,
            0.0,
            std::f64::consts::FRAC_1_SQRT_2,
            std::f64::consts::FRAC_1_SQRT_2,
        ],
        joints_deg: [0.0, -180.0, 90.0, -90.0, 0.0, 0.0],
        ..PoseSample::default()
    }
}

/// Asserts that the events' `event_seq` run on by one: in order, none missing, none repeated.
pub(crate) fn assert_consecutive_event_seqs(events: &[Value]) {
    let seqs: Vec<u64> = events
        .iter()
        .map(|e| e["event_seq"].as_u64().unwrap())
        .collect();
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "events in order, none missing or repeated: {seqs:?}"
    );
}

pub(crate) fn kinds(events: &[Value], kind: &str) -> Vec<u64> {
    events
        .iter()
        .filter(|e| e["kind"] == kind)
        .map(|e| e["joint"].as_u64().unwrap())
        .collect()
}

/// Stops the daemon and reads its summary.
pub(crate) fn finish(mut daemon: ChildGuard) -> DaemonSummary {
    daemon.stop(Duration::from_secs(5));
    summary_of(daemon)
}

/// The summary of a daemon that has ended.
pub(crate) fn summary_of(daemon: ChildGuard) -> DaemonSummary {
    let out = daemon.into_child().wait_with_output().unwrap();
    let s: DaemonSummary =
        jointwatch_cell::parse_summary("daemon", &String::from_utf8_lossy(&out.stdout)).unwrap();
    assert_eq!(s.schema, jointwatch_daemon::SUMMARY_SCHEMA);
    s
}

#[test]
fn a_fault_on_each_joint_is_raised_on_that_joint() {
    let cell = Cell::new("each_joint");
    let daemon = cell.daemon("r1", &[]);
    let (mut watch, rx) = cell.watch(&["--robot", "r1", "--json", "--no-status"]);
    let mut args = vec![
        "produce",
        "emulate",
        "--robot",
        "r1",
        "--speed",
        "5",
        "--duration",
        "25",
    ];
    // Each offset sits in the middle of one of the paper program's 4 s moves: its ends are the
    // wrist singularity (q5 = 0), where joints 4 and 6 turn about the same axis and cannot be
    // told apart.
    let faults: Vec<String> = (1..=6)
        .map(|j| {
            format!(
                "joint={j},deg=0.5,at={}.25,until={}.25",
                4 * j - 3,
                4 * j - 2
            )
        })
        .collect();
    for f in &faults {
        args.extend(["--fault", f.as_str()]);
    }
    let mut producer = cell.spawn("producer", &args);
    assert!(
        producer
            .wait_timeout(Duration::from_secs(30))
            .is_some_and(|s| s.success()),
        "producer ran"
    );
    let events = json_lines(&rx, Duration::from_millis(500));
    watch.stop(Duration::from_secs(1));
    assert_eq!(
        kinds(&events, "raised"),
        vec![1, 2, 3, 4, 5, 6],
        "{events:?}"
    );
    assert_eq!(kinds(&events, "cleared"), vec![1, 2, 3, 4, 5, 6]);
    let s = finish(daemon);
    assert_eq!(s.robots[0].counters.lost, 0);
}

/// Every heartbeat carries each joint's estimated offset: after half a minute of a 0.5 deg
/// offset on joint 3, its estimate has moved towards it (the window is about a minute) and
/// the other five stay near zero.
#[test]
fn every_joints_offset_is_in_the_heartbeat() {
    let cell = Cell::new("health");
    let daemon = cell.daemon("r9", &[]);
    let (mut watch, rx) = cell.watch(&["--robot", "r9", "--json"]);
    let producer = cell.spawn(
        "producer",
        &[
            "produce",
            "emulate",
            "--robot",
            "r9",
            "--speed",
            "10",
            "--duration",
            "40",
            "--fault",
            "joint=3,deg=0.5,at=10",
        ],
    );
    let last = wait_line(&rx, Duration::from_secs(120), |v| {
        v["type"] == "status"
            && v["samples_in"].as_u64().unwrap_or(0) >= 9_000
            && v["joint_offset_deg"].is_array()
    })
    .expect("a heartbeat with the joints' offsets after the run");
    drop(producer);
    watch.stop(Duration::from_secs(1));
    finish(daemon);
    let x: Vec<f64> = (0..6)
        .map(|j| last["joint_offset_deg"][j].as_f64().unwrap())
        .collect();
    let se: Vec<f64> = (0..6)
        .map(|j| last["joint_offset_se_deg"][j].as_f64().unwrap())
        .collect();
    eprintln!("joint offsets {x:?} deg, standard errors {se:?}");
    assert!(x[2] > 0.1 && x[2] < 0.5, "joint 3: {x:?}");
    for j in [0, 1, 3, 4, 5] {
        assert!(x[j].abs() < 0.25 * x[2], "joint {}: {x:?}", j + 1);
    }
    assert!(se.iter().all(|e| *e > 0.0 && *e < 0.02), "{se:?}");
}

#[test]
fn healthy_running_raises_nothing() {
    let cell = Cell::new("healthy");
    let daemon = cell.daemon("r2", &[]);
    let (mut watch, rx) = cell.watch(&["--robot", "r2", "--json", "--no-status"]);
    let mut producer = cell.spawn(
        "producer",
        &[
            "produce",
            "emulate",
            "--robot",
            "r2",
            "--program",
            "paper",
            "--speed",
            "10",
            "--duration",
            "60",
        ],
    );
    assert!(
        producer
            .wait_timeout(Duration::from_secs(30))
            .is_some_and(|s| s.success())
    );
    let events = json_lines(&rx, Duration::from_millis(500));
    watch.stop(Duration::from_secs(1));
    assert!(kinds(&events, "raised").is_empty(), "{events:?}");
    let s = finish(daemon);
    // Every sample received or counted lost: a daemon starved past its queue (256 samples,
    // 100 ms at this rate) on a loaded machine loses some, and says so.
    let c = &s.robots[0].counters;
    assert_eq!(c.samples_in + c.lost, 15000, "{s:?}");
}

#[test]
fn a_killed_producer_is_reported_stale_and_a_new_one_resumes() {
    let cell = Cell::new("stale");
    let daemon = cell.daemon(
        "r3",
        &["--stale-after-ms", "200", "--status-interval-ms", "100"],
    );
    let (mut watch, rx) = cell.watch(&["--robot", "r3", "--json"]);
    let mut first = cell.spawn("producer-1", &["produce", "emulate", "--robot", "r3"]);
    let up = wait_line(&rx, Duration::from_secs(10), |v| {
        v["type"] == "status" && v["samples_in"].as_u64().unwrap_or(0) > 100
    });
    assert!(up.is_some(), "samples flow");
    first.signal(libc::SIGKILL);
    first.wait_timeout(Duration::from_secs(2));
    assert!(
        wait_line(&rx, Duration::from_secs(5), |v| v["kind"] == "sensor_stale").is_some(),
        "stale reported"
    );
    let before = wait_line(&rx, Duration::from_secs(2), |v| {
        v["type"] == "status" && v["state"] == "stale"
    })
    .expect("status says stale");
    let n0 = before["samples_in"].as_u64().unwrap();
    let mut second = cell.spawn(
        "producer-2",
        &["produce", "emulate", "--robot", "r3", "--seed", "2"],
    );
    assert!(
        wait_line(&rx, Duration::from_secs(10), |v| v["kind"] == "sensor_back").is_some(),
        "samples back"
    );
    let later = wait_line(&rx, Duration::from_secs(5), |v| {
        v["type"] == "status"
            && v["state"] == "healthy"
            && v["samples_in"].as_u64().unwrap() > n0 + 100
    });
    assert!(
        later.is_some(),
        "the daemon serves the new producer without a restart"
    );
    second.stop(Duration::from_secs(2));
    watch.stop(Duration::from_secs(1));
    let s = finish(daemon);
    assert!(s.robots[0].counters.restarts >= 1, "{s:?}");
}

#[test]
fn slow_and_dead_subscribers_do_not_slow_the_daemon() {
    use iceoryx2::prelude::*;
    let cell = Cell::new("slow_sub");
    // 1,000 samples a second: the pose queue (256) holds a quarter of a second, so a daemon
    // that a loaded machine starves for a moment still loses nothing.
    let n = 5_000u64;
    let n_s = n.to_string();
    let daemon = cell.daemon(
        "r4",
        &["--verdict-every", "1", "--exit-after-samples", &n_s],
    );
    // A subscriber that never reads, in this process.
    let node = cell.ipc().node::<ipc::Service>("never-reads").unwrap();
    let verdicts =
        jointwatch_ipc::services::verdict(&node, &RobotName::new("r4").unwrap()).unwrap();
    let _never = verdicts.subscriber().unwrap();
    // A watcher that is killed: its buffer stays behind until cleanup.
    let mut dead = cell.spawn(
        "dead-watch",
        &["watch", "--robot", "r4", "--json", "--verdicts"],
    );
    // The dead one subscribed to the verdicts too (its last port) before it is killed.
    ready::verdict_subscribers(&cell.ipc(), "r4", 2, Duration::from_secs(60)).unwrap();
    dead.signal(libc::SIGKILL);
    dead.wait_timeout(Duration::from_secs(2));
    let (mut live, rx) =
        cell.spawn_lines("watch", &["watch", "--robot", "r4", "--json", "--verdicts"]);
    // Subscribed: it subscribes to the fault events before the heartbeats it prints.
    wait_line(&rx, Duration::from_secs(30), |v| v["type"] == "status")
        .expect("the live watcher hears the daemon");
    let mut producer = cell.spawn(
        "producer",
        &[
            "produce",
            "emulate",
            "--robot",
            "r4",
            "--speed",
            "4",
            "--duration",
            "100",
        ],
    );
    let mut daemon = daemon;
    let ended = daemon.wait_timeout(Duration::from_secs(60));
    producer.stop(Duration::from_secs(2));
    assert!(ended.is_some(), "the daemon finished its {n} samples");
    let s = summary_of(daemon);
    let c = &s.robots[0].counters;
    assert_eq!(c.samples_in, n);
    assert_eq!(c.lost, 0, "{s:?}");
    // Every inference (all but the residual window's first 49 samples) sent a verdict.
    let inferences = c.inferences;
    assert!(inferences > n - 64, "{s:?}");
    let lines = json_lines(&rx, Duration::from_millis(500));
    live.stop(Duration::from_secs(1));
    let heard = lines.iter().filter(|v| v["type"] == "verdict").count();
    assert!(
        heard > (n / 2) as usize,
        "the live watcher kept receiving: {heard}"
    );
    drop(_never);
    drop(verdicts);
    drop(node);
}

#[test]
fn bad_samples_are_counted_and_do_not_stop_the_daemon() {
    let cell = Cell::new("bad");
    let daemon = cell.daemon("r5", &["--exit-after-samples", "107"]);
    let robot = RobotName::new("r5").unwrap();
    let mut out = jointwatch_rig::producer::PosePublisher::new(&cell.ipc(), &robot).unwrap();
    let id = robot.id();
    let good = |seq: u64, t: u64| still_pose(id, seq, t);
    let mut t = 1_000_000_000u64;
    for _ in 0..50 {
        t += 4_000_000;
        out.send(|seq, _| good(seq, t)).unwrap();
    }
    let bad: [fn(&mut PoseSample); 7] = [
        |s| s.flags = 0,
        |s| s.position_mm[0] = f64::NAN,
        |s| s.joints_deg[2] = f64::INFINITY,
        |s| s.orientation_wxyz = [2.0, 0.0, 0.0, 0.0],
        |s| s.position_mm = [1e9, 0.0, 0.0],
        |s| s.sensor_time_ns = 5,
        |s| s.robot_id ^= 1,
    ];
    for f in bad {
        t += 4_000_000;
        out.send(|seq, _| {
            let mut s = good(seq, t);
            f(&mut s);
            s
        })
        .unwrap();
    }
    for _ in 0..50 {
        t += 4_000_000;
        out.send(|seq, _| good(seq, t)).unwrap();
    }
    let mut d = daemon;
    assert!(
        d.wait_timeout(Duration::from_secs(10)).is_some(),
        "the daemon went on and finished"
    );
    let s = summary_of(d);
    let r = &s.robots[0];
    assert_eq!(r.counters.samples_in, 107);
    assert_eq!(r.counters.rejected, 7, "{s:?}");
    for kind in [
        "no_joints",
        "non_finite",
        "bad_quaternion",
        "out_of_range",
        "time_backwards",
        "wrong_robot",
    ] {
        assert!(
            r.rejected_by.get(kind).is_some_and(|&n| n >= 1),
            "{kind}: {s:?}"
        );
    }
    // The residual window needs 50 samples before its first inference.
    assert_eq!(r.counters.inferences, 100 - 49);
    drop(out);
}

#[test]
fn replay_through_the_daemon_raises_what_diagnose_raises() {
    let cell = Cell::new("replay");
    let dir = TempDir::new("replay");
    let feed = dir.file("rec.csv");
    let rec = cell
        .cmd(&[
            "produce",
            "emulate",
            "--robot",
            "recorder",
            "--max-rate",
            "--duration",
            "16",
            "--fault",
            "joint=4,deg=0.5,at=3,until=7",
            "--fault",
            "joint=1,deg=0.5,at=10,until=13",
            "--record",
            &feed,
        ])
        .status()
        .unwrap();
    assert!(rec.success());
    // A bad row in the middle: both paths must skip it the same way.
    let text = std::fs::read_to_string(&feed).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.insert(1500, "oops,1,2");
    std::fs::write(&feed, lines.join("\n") + "\n").unwrap();
    let raised = replay_and_diagnose(&cell, &feed, "r6");
    assert_eq!(raised, vec![4, 1]);
}

/// Diagnoses `feed` offline, replays it through a daemon and a watcher, checks that both give
/// the same raised, reassigned and cleared events, and returns the joints raised or
/// reassigned to, in order.
fn replay_and_diagnose(cell: &Cell, feed: &str, robot: &str) -> Vec<u64> {
    let out = cell.cmd(&["diagnose", feed, "--json"]).output().unwrap();
    assert!(out.status.success());
    let offline: Vec<(String, u64, u64)> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| ["raised", "reassigned", "cleared"].contains(&v["kind"].as_str().unwrap_or("")))
        .map(|v| {
            (
                v["kind"].as_str().unwrap().to_string(),
                v["joint"].as_u64().unwrap(),
                v["trigger_seq"].as_u64().unwrap(),
            )
        })
        .collect();
    let daemon = cell.daemon(robot, &[]);
    let (mut watch, rx) = cell.watch(&["--robot", robot, "--json", "--no-status"]);
    let mut replay = cell.spawn(
        "replay",
        &["produce", "replay", feed, "--robot", robot, "--speed", "4"],
    );
    assert!(
        replay
            .wait_timeout(Duration::from_secs(60))
            .is_some_and(|s| s.success())
    );
    let live: Vec<(String, u64, u64)> = json_lines(&rx, Duration::from_millis(500))
        .into_iter()
        .filter(|v| ["raised", "reassigned", "cleared"].contains(&v["kind"].as_str().unwrap_or("")))
        .map(|v| {
            (
                v["kind"].as_str().unwrap().to_string(),
                v["joint"].as_u64().unwrap(),
                v["trigger_seq"].as_u64().unwrap(),
            )
        })
        .collect();
    watch.stop(Duration::from_secs(1));
    finish(daemon);
    assert_eq!(live, offline);
    offline
        .iter()
        .filter(|e| e.0 == "raised" || e.0 == "reassigned")
        .map(|e| e.1)
        .collect()
}

/// `jointwatch dataset` writes the paper's convention (`# model: ur10-paper`); the wire carries
/// the UR controller's, so replay and diagnose convert, and the default daemon names the
/// right joints.
#[test]
fn a_paper_convention_feed_raises_the_right_joints() {
    let cell = Cell::new("paperconv");
    let dir = TempDir::new("paperconv");
    let feed = dir.file("paper.csv");
    let made = cell
        .cmd(&[
            "dataset",
            "--freq",
            "250",
            "--fault-deg",
            "0.5",
            "-o",
            &feed,
        ])
        .status()
        .unwrap();
    assert!(made.success());
    assert!(
        std::fs::read_to_string(&feed)
            .unwrap()
            .contains("# model: ur10-paper")
    );
    let raised = replay_and_diagnose(&cell, &feed, "r7");
    assert_eq!(raised, vec![1, 2, 3, 4, 5, 6]);
}
