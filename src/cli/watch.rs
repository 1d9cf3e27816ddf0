//! `jointwatch watch`: prints a robot's fault events and status heartbeats as they arrive, and
//! with `--verdicts` its per-sample verdicts, sleeping on a WaitSet.

use std::io::Write;
use std::process::ExitCode;

use anyhow::Result;
use clap::Args;
use iceoryx2::prelude::*;
use jointwatch_ipc::heartbeat::Liveness;
use jointwatch_ipc::outputs::{Flow, Followed, Output, RobotOutputs};
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::watch_line::{self, StatusRecord, VerdictRecord, WatchLine};
use jointwatch_ipc::{EventKind, RobotName, services};

use super::IpcArgs;

/// Exit code base with --exit-on-fault: the process exits with 10 + the faulty joint.
pub const EXIT_FAULT_BASE: u8 = 10;
/// Exit code with --exit-on-fault when the daemon falls silent (no heartbeat for three
/// periods): nothing diagnoses the robot any more.
pub const EXIT_DAEMON_SILENT: u8 = 4;

#[derive(Debug, Args)]
pub struct WatchArgs {
    /// Robot name.
    #[arg(long)]
    robot: String,
    /// One JSON object per line instead of text.
    #[arg(long)]
    json: bool,
    /// Exit at the first raised fault, with exit code 10 + joint (11..16), or with 4 when the
    /// daemon falls silent (no heartbeat for three of its periods).
    #[arg(long)]
    exit_on_fault: bool,
    /// Give up after this many seconds (exit code 0; 3 with --exit-on-fault and no fault).
    #[arg(long)]
    timeout: Option<f64>,
    /// Do not print status heartbeats.
    #[arg(long)]
    no_status: bool,
    /// Print the verdicts too (the daemon publishes them when run with `--verdict-every K` or
    /// `verdict_every` in its configuration): each inferred sample's class and scores.
    #[arg(long)]
    verdicts: bool,
    #[command(flatten)]
    ipc: IpcArgs,
}

/// A line of the watch, as JSON (`docs/events.md`) or text.
fn line(robot: &str, o: &Output, json_out: bool, now: u64) -> String {
    if json_out {
        let l = match o {
            Output::Event(e) => WatchLine::event(robot, e, now),
            Output::Status(s) => WatchLine::Status(StatusRecord::new(robot, s)),
            Output::Verdict(v) => WatchLine::Verdict(VerdictRecord::new(robot, v)),
            Output::Liveness(change) => WatchLine::liveness(robot, *change, now),
        };
        return serde_json::to_string(&l).unwrap_or_default();
    }
    match o {
        Output::Event(e) => watch_line::event_text(robot, e, now),
        Output::Status(s) => watch_line::status_text(robot, s),
        Output::Verdict(v) => watch_line::verdict_text(robot, v),
        Output::Liveness(change) => watch_line::liveness_text(robot, *change, now),
    }
}

pub fn run(a: WatchArgs) -> Result<ExitCode> {
    let robot = RobotName::new(&a.robot)?;
    let node = a
        .ipc
        .domain()?
        .node::<ipc::Service>(&format!("jointwatch-watch-{robot}"))?;
    let outputs = RobotOutputs::open(&node, &robot, a.verdicts)?;
    let deadline = a
        .timeout
        .map(|t| monotonic_ns() + (t.max(0.0) * 1e9) as u64);
    if !a.json {
        eprintln!(
            "watching robot {robot} ({}, {}); Ctrl-C to stop",
            services::fault_name(&robot),
            services::status_name(&robot)
        );
    }
    let mut exit: Option<u8> = None;
    let mut out = std::io::stdout().lock();
    let followed = outputs.follow(deadline, |o| {
        match &o {
            Output::Status(_) if a.no_status => return Flow::Continue,
            Output::Event(e) if a.exit_on_fault && e.kind() == Some(EventKind::Raised) => {
                exit = Some(EXIT_FAULT_BASE + e.joint.min(6) as u8);
            }
            Output::Liveness(Liveness::Silent { .. }) if a.exit_on_fault => {
                exit = Some(EXIT_DAEMON_SILENT);
            }
            _ => {}
        }
        let line = line(robot.as_str(), &o, a.json, monotonic_ns());
        let _ = writeln!(out, "{line}").and_then(|()| out.flush());
        if exit.is_some() {
            Flow::Stop
        } else {
            Flow::Continue
        }
    })?;
    // Only SIGINT or SIGTERM ends the watch early; a timeout exits 3 when a fault was waited
    // for.
    Ok(ExitCode::from(match followed {
        Followed::Stopped => exit.unwrap_or(0),
        Followed::Deadline if a.exit_on_fault => 3,
        Followed::Deadline | Followed::Terminated => 0,
    }))
}
