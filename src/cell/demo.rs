//! The demo's cell (`jointwatch demo`): the emulated rig, the daemon and a watcher as three
//! processes of a private cell, a joint offset injected after a few seconds and removed, and
//! the story of it told as it happens: raised, how fast, on which joint, cleared. With `live`
//! the chain a real cell runs: the emulator serves NatNet and RTDE, `produce live` reads them.

use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};

use jointwatch_daemon::DaemonSummary;
use jointwatch_ipc::EventKind;
use jointwatch_ipc::watch_line::WatchLine;
use jointwatch_rig::live::LiveSummary;
use jointwatch_rig::producer::ProducerSummary;

use crate::{Cell, CellChild, CellError, free_loopback, parse_summary, ready};

/// A line of the story; a closed output ends nothing.
macro_rules! say {
    ($out:expr, $($arg:tt)*) => {
        {
            let _ = writeln!($out, $($arg)*);
        }
    };
}

/// What the demo is asked to run.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// A fault on each joint in turn, every 20 s, until stopped.
    pub forever: bool,
    /// The joint that gets the offset, 1..6.
    pub joint: u8,
    pub deg: f64,
    /// The camera's rate, Hz.
    pub rate: f64,
    /// The motion program.
    pub program: String,
    /// The daemon's model.
    pub model: String,
    /// The live chain (NatNet and RTDE on loopback) instead of publishing directly.
    pub live: bool,
}

/// How the demo went.
#[derive(Debug, Clone, Copy)]
pub struct DemoOutcome {
    /// The offset was raised on the joint it was put on.
    pub raised_right: bool,
    pub cleared: bool,
}

const ONSET_S: f64 = 5.0;
const REMOVE_S: f64 = 13.0;
const RUN_S: f64 = 18.0;
const ROBOT: &str = "demo-ur10";
/// How long a process of the demo may take to come up.
const READY: Duration = Duration::from_secs(30);

/// The emulator's arguments: the program, the rate, and the fault (or a fault on each joint in
/// turn, every 20 s, with `--forever`).
fn emulator_args(a: &DemoOptions) -> Vec<String> {
    let mut args: Vec<String> = ["produce", "emulate", "--robot", ROBOT, "--program"]
        .map(String::from)
        .into();
    args.push(a.program.clone());
    args.extend(["--rate".into(), a.rate.to_string()]);
    args.extend(["--seed", "1", "--json"].map(String::from));
    if a.forever {
        for k in 0..5000u32 {
            let j = (k % 6) + 1;
            let at = 20.0 * f64::from(k) + ONSET_S;
            let until = at + (REMOVE_S - ONSET_S);
            args.push("--fault".into());
            args.push(format!("joint={j},deg={},at={at},until={until}", a.deg));
        }
    } else {
        args.push("--fault".into());
        args.push(format!(
            "joint={},deg={},at={ONSET_S},until={REMOVE_S}",
            a.joint, a.deg
        ));
        args.extend(["--duration".into(), RUN_S.to_string()]);
    }
    args
}

/// With `--live`: the emulator serves NatNet and RTDE (and outlives the live producer by a
/// second, so that the producer ends first); the producer is `produce live`, reading them.
fn serve_live(
    cell: &Cell,
    mut em_args: Vec<String>,
    out: &mut impl Write,
) -> Result<(CellChild, Vec<String>), CellError> {
    let natnet = free_loopback(true).map_err(|e| CellError::child("loopback", e))?;
    let rtde = free_loopback(false).map_err(|e| CellError::child("loopback", e))?;
    em_args.extend(["--serve-natnet".into(), natnet.clone()]);
    em_args.extend(["--serve-rtde".into(), rtde.clone()]);
    if let Some(i) = em_args.iter().position(|x| x == "--duration") {
        em_args[i + 1] = (RUN_S + 1.0).to_string();
    }
    let (em, _rest) = cell.spawn_serving(&em_args, 2)?;
    say!(
        out,
        "  the emulator serves NatNet at {natnet} and RTDE at {rtde}; produce live reads them"
    );
    let mut live: Vec<String> = ["produce", "live", "--robot", ROBOT, "--natnet"]
        .map(String::from)
        .into();
    live.extend([
        natnet,
        "--rigid-body".into(),
        "tool".into(),
        "--rtde".into(),
        rtde,
    ]);
    live.extend(["--duration".into(), RUN_S.to_string(), "--json".into()]);
    Ok((em, live))
}

/// Runs the demo's cell with `exe` as `jointwatch`, telling what happens on `out`.
pub fn run(exe: &Path, a: &DemoOptions, out: &mut impl Write) -> Result<DemoOutcome, CellError> {
    let cell = Cell::new(exe, "jwdemo", "");
    introduce(a, &cell, out);
    let (daemon, watcher, events) = start_watched_daemon(&cell, &a.model)?;
    let (_emulator, producer_args) = if a.live {
        let (em, live) = serve_live(&cell, emulator_args(a), out)?;
        (Some(em), live)
    } else {
        (None, emulator_args(a))
    };
    let mut producer = cell.spawn("producer", &producer_args)?;
    let started = Instant::now();
    say!(
        out,
        "  [ 0.0 s] producer, daemon and watcher started (pids {}, {}, {})",
        producer.pid(),
        daemon.pid(),
        watcher.pid()
    );
    if !a.forever {
        say!(
            out,
            "  the emulator will add {:+} deg to joint {} at t = {ONSET_S} s and remove it at t = {REMOVE_S} s",
            a.deg,
            a.joint
        );
    }
    let mut story = Story {
        rate: a.rate,
        joint: a.joint,
        forever: a.forever,
        raised_ok: false,
        cleared: false,
    };
    while producer.try_status().is_none() {
        if let Ok(line) = events.recv_timeout(Duration::from_millis(100)) {
            story.show(&line, out);
        }
    }
    // What the daemon still sends after the producer's last sample.
    let end = Instant::now() + Duration::from_millis(400);
    while let Ok(line) = events.recv_deadline(end) {
        story.show(&line, out);
    }
    let daemon_out = daemon.stop(Duration::from_secs(3))?;
    watcher.stop(Duration::from_secs(1))?;
    let producer_out = producer.stop(Duration::from_secs(1))?;
    tell_counts(a.live, &producer_out, &daemon_out, started, out)?;
    Ok(DemoOutcome {
        raised_right: story.raised_ok,
        cleared: story.cleared,
    })
}

/// What the demo runs, before it starts.
fn introduce(a: &DemoOptions, cell: &Cell, out: &mut impl Write) {
    say!(out, "jointwatch demo");
    say!(
        out,
        "  an emulated UR10 runs program '{}', seen by an emulated OptiTrack V120:Trio",
        a.program
    );
    say!(
        out,
        "  (0.5 mm along / 0.12 mm across the line of sight, 0.05 deg) at {} Hz, with a WT61CL on the tool;",
        a.rate
    );
    say!(
        out,
        "  the daemon runs model {} on every sample; iceoryx2 domain {}",
        a.model,
        cell.domain().domain
    );
}

/// The daemon serving the demo's robot with `model`, and a watcher subscribed to its events
/// (its lines on the receiver): both ready before any sample is published.
fn start_watched_daemon(
    cell: &Cell,
    model: &str,
) -> Result<(CellChild, CellChild, crossbeam::channel::Receiver<String>), CellError> {
    let robot_model = format!("{ROBOT}={model}");
    let mut daemon = cell.spawn("daemon", &["daemon", "--robot", &robot_model, "--json"])?;
    if let Err(e) = ready::daemon_serves(cell.domain(), ROBOT, READY) {
        daemon.check_alive()?;
        return Err(e);
    }
    let before = ready::fault_subscribers(cell.domain(), ROBOT)?;
    let mut watcher = cell.spawn(
        "watch",
        &["watch", "--robot", ROBOT, "--json", "--no-status"],
    )?;
    let events = watcher.lines()?;
    ready::fault_subscribed(cell.domain(), ROBOT, before, READY)?;
    Ok((daemon, watcher, events))
}

/// The counts at the end, from the producer's and the daemon's summaries.
fn tell_counts(
    live: bool,
    producer_out: &str,
    daemon_out: &str,
    started: Instant,
    out: &mut impl Write,
) -> Result<(), CellError> {
    let sent = if live {
        parse_summary::<LiveSummary>("producer", producer_out)?.samples
    } else {
        parse_summary::<ProducerSummary>("producer", producer_out)?.samples
    };
    let d: DaemonSummary = parse_summary("daemon", daemon_out)?;
    let r = d
        .robots
        .first()
        .ok_or_else(|| CellError::child("daemon", "its summary names no robot"))?;
    say!(
        out,
        "  [{:4.1} s] done: the producer sent {sent} samples; the daemon took in {}, lost {}, rejected {}; processing per sample p50 {} ns, p99 {} ns",
        started.elapsed().as_secs_f64(),
        r.counters.samples_in,
        r.counters.lost,
        r.counters.rejected,
        r.processing_ns[0],
        r.processing_ns[2]
    );
    Ok(())
}

/// What the demo tells of the watcher's events, and whether the offset was raised on the
/// right joint and cleared.
struct Story {
    rate: f64,
    joint: u8,
    forever: bool,
    raised_ok: bool,
    cleared: bool,
}

impl Story {
    fn show(&mut self, line: &str, out: &mut impl Write) {
        let (rate, joint, forever) = (self.rate, self.joint, self.forever);
        let Ok(WatchLine::Event {
            event: e,
            end_to_end_us: e2e,
            ..
        }) = serde_json::from_str::<WatchLine>(line)
        else {
            return;
        };
        let t = e.trigger_seq as f64 / rate;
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
                say!(
                    out,
                    "  [{t:4.1} s] FAULT RAISED on joint {j}{deg}: {:.0} ms after the offset appeared; the event reached the watcher {:.0} us after the triggering sample was published",
                    1e3 * (t - onset),
                    e2e
                );
                self.raised_ok |= j == u64::from(joint) || forever;
            }
            EventKind::Reassigned => {
                say!(out, "  [{t:4.1} s] FAULT REASSIGNED to joint {j}");
                self.raised_ok |= j == u64::from(joint) || forever;
            }
            EventKind::Cleared => {
                let removed = if forever {
                    (t / 20.0).floor() * 20.0 + REMOVE_S
                } else {
                    REMOVE_S
                };
                say!(
                    out,
                    "  [{t:4.1} s] fault on joint {j} cleared, {:.0} ms after the offset was removed",
                    1e3 * (t - removed)
                );
                self.cleared = true;
            }
            EventKind::Estimate => {
                let deg = e.offset_deg.unwrap_or(f64::NAN);
                say!(
                    out,
                    "  [{t:4.1} s] refined estimate of the offset on joint {j}: {deg:+.3} deg (a second of samples since onset)"
                );
            }
            EventKind::SensorStale => say!(out, "  [  end ] the producer stopped: sensor stale"),
            _ => {}
        }
    }
}
