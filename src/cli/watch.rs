//! `jointwatch watch`: prints a robot's fault events and status heartbeats as they arrive, and
//! with `--verdicts` its per-sample verdicts, sleeping on a WaitSet.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Result, anyhow};
use clap::Args;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use jointwatch_ipc::heartbeat::Liveness;
use jointwatch_ipc::outputs::{Output, RobotOutputs};
use jointwatch_ipc::record::EventRecord;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::wire::{NO_SECOND_OPINION, RobotState, Verdict};
use jointwatch_ipc::{EventKind, FaultEvent, RobotName, Status, services};
use serde_json::json;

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

/// An event line of `--json`: the event's one JSON form (`docs/events.md`) with the robot and
/// the latencies this watcher saw.
#[derive(serde::Serialize)]
struct EventLine<'a> {
    #[serde(rename = "type")]
    line: &'static str,
    robot: &'a str,
    #[serde(flatten)]
    event: EventRecord,
    /// From the triggering sample's publication to the daemon's decision, us.
    decision_latency_us: f64,
    /// From the triggering sample's publication to this watcher's receipt, us.
    end_to_end_us: f64,
}

fn event_line(robot: &str, e: &FaultEvent, json_out: bool) -> String {
    let now = monotonic_ns();
    let e2e_us = now.saturating_sub(e.trigger_publish_time_ns) as f64 / 1e3;
    let decide_us = e.decision_time_ns.saturating_sub(e.trigger_publish_time_ns) as f64 / 1e3;
    if json_out {
        serde_json::to_string(&EventLine {
            line: "event",
            robot,
            event: EventRecord::from(e),
            decision_latency_us: decide_us,
            end_to_end_us: e2e_us,
        })
        .unwrap_or_default()
    } else {
        let what = match e.kind() {
            Some(EventKind::Raised) => format!("FAULT RAISED on joint {}", e.joint),
            Some(EventKind::Reassigned) => format!("FAULT REASSIGNED to joint {}", e.joint),
            Some(EventKind::Suspect) => format!(
                "FAULT SUSPECTED, joint not yet isolated (evidence, nats: {})",
                jointwatch_detect::engine::messages::suspect_evidence(e)
            ),
            Some(EventKind::Cleared) => format!("fault on joint {} cleared", e.joint),
            Some(k) => k.name().replace('_', " "),
            None => format!("unknown event kind {}", e.kind),
        };
        let deg = if e.offset_deg.is_finite() {
            format!(", offset {:+.3} deg", e.offset_deg)
        } else {
            String::new()
        };
        let lat = if e.trigger_publish_time_ns > 0 {
            format!(
                " (sample {}; decided {decide_us:.0} us after it was published, received {e2e_us:.0} us after)",
                e.trigger_seq
            )
        } else {
            String::new()
        };
        format!("{robot}: #{} {what}{deg}{lat}", e.event_seq)
    }
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

fn verdict_line(robot: &str, v: &Verdict, json_out: bool) -> String {
    if json_out {
        json!({
            "type": "verdict", "robot": robot, "class": v.class, "raised_joint": v.raised_joint,
            "second_opinion": (v.second_opinion_joint != NO_SECOND_OPINION).then_some(v.second_opinion_joint),
            "deg": finite(v.offset_deg), "verdict_seq": v.verdict_seq, "sample_seq": v.sample_seq,
            "sample_sensor_time_ns": v.sample_sensor_time_ns, "decision_time_ns": v.decision_time_ns,
            "scores": v.scores.map(finite),
        })
        .to_string()
    } else {
        let class = match v.class {
            0 => "healthy".to_string(),
            j => format!("joint {j}"),
        };
        let deg = finite(v.offset_deg).map_or(String::new(), |d| format!(" {d:+.3} deg"));
        format!(
            "{robot}: verdict #{} on sample {}: {class}{deg} (scores {})",
            v.verdict_seq,
            v.sample_seq,
            v.scores.map(|s| format!("{s:.2}")).join(" ")
        )
    }
}

fn liveness_line(robot: &str, change: Liveness, json_out: bool) -> String {
    let now = monotonic_ns();
    match (change, json_out) {
        (Liveness::Silent { heard, since_ns }, true) => json!({
            "type": "daemon_silent", "robot": robot, "heard": heard,
            "silent_for_ms": now.saturating_sub(since_ns) / 1_000_000,
        })
        .to_string(),
        (Liveness::Silent { heard, since_ns }, false) => format!(
            "{robot}: DAEMON SILENT: {} for {} ms; the robot is not being diagnosed",
            if heard {
                "no heartbeat"
            } else {
                "no heartbeat ever"
            },
            now.saturating_sub(since_ns) / 1_000_000
        ),
        (Liveness::Back, true) => json!({"type": "daemon_back", "robot": robot}).to_string(),
        (Liveness::Back, false) => format!("{robot}: daemon back: heartbeats again"),
    }
}

fn status_line(robot: &str, s: &Status, json_out: bool) -> String {
    let state = s.state().map_or("unknown", RobotState::name);
    if json_out {
        json!({
            "type": "status", "robot": robot, "state": state, "joint": s.joint, "seq": s.seq,
            "samples_in": s.samples_in, "rejected": s.rejected, "lost": s.lost, "events_out": s.events_out,
            "processing_ns": {"p50": s.processing_ns[0], "p90": s.processing_ns[1], "p99": s.processing_ns[2], "max": s.processing_ns[3]},
            "model": s.model_name(),
            "joint_offset_deg": s.joint_health().map(|h| h.0),
            "joint_offset_se_deg": s.joint_health().map(|h| h.1),
        })
        .to_string()
    } else {
        let health = s.joint_health().map_or(String::new(), |(x, se)| {
            let joints: Vec<String> = (0..6)
                .map(|j| format!("{}: {:+.4}+-{:.4}", j + 1, x[j], se[j]))
                .collect();
            format!("; joint offsets deg {}", joints.join(", "))
        });
        format!(
            "{robot}: status {state}{}; {} samples, {} rejected, {} lost, {} events; processing p50 {} ns p99 {} ns; model {}{health}",
            if s.joint > 0 {
                format!(" (joint {})", s.joint)
            } else {
                String::new()
            },
            s.samples_in,
            s.rejected,
            s.lost,
            s.events_out,
            s.processing_ns[0],
            s.processing_ns[2],
            s.model_name()
        )
    }
}

pub fn run(a: WatchArgs) -> Result<ExitCode> {
    let robot = RobotName::new(&a.robot)?;
    let node = a
        .ipc
        .domain()?
        .node::<ipc::Service>(&format!("jointwatch-watch-{robot}"))?;
    let outputs = RobotOutputs::open(&node, &robot, a.verdicts)?;
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("waitset: {e:?}"))?;
    let attached = outputs.attach(&waitset)?;
    let deadline = a
        .timeout
        .map(|t| monotonic_ns() + (t.max(0.0) * 1e9) as u64);
    // Ticks for the timeout and for noticing a daemon that falls silent.
    let tick = waitset
        .attach_interval(Duration::from_millis(100))
        .map_err(|e| anyhow!("waitset: {e:?}"))?;
    if !a.json {
        eprintln!(
            "watching robot {robot} ({}, {}); Ctrl-C to stop",
            services::fault_name(&robot),
            services::status_name(&robot)
        );
    }
    let mut exit: Option<u8> = None;
    let mut out = std::io::stdout().lock();
    loop {
        let r = waitset
            .wait_and_process_once(|id| {
                use std::io::Write;
                let ticked = id.has_event_from(&tick);
                let robot = robot.as_str();
                outputs.take(&id, &attached, ticked, monotonic_ns(), |o| {
                    let line = match o {
                        Output::Event(e) => {
                            if a.exit_on_fault
                                && e.kind() == Some(EventKind::Raised)
                                && exit.is_none()
                            {
                                exit = Some(EXIT_FAULT_BASE + e.joint.min(6) as u8);
                            }
                            event_line(robot, &e, a.json)
                        }
                        Output::Status(_) if a.no_status => return,
                        Output::Status(s) => status_line(robot, &s, a.json),
                        Output::Verdict(v) => verdict_line(robot, &v, a.json),
                        Output::Liveness(change) => {
                            if matches!(change, Liveness::Silent { .. })
                                && a.exit_on_fault
                                && exit.is_none()
                            {
                                exit = Some(EXIT_DAEMON_SILENT);
                            }
                            liveness_line(robot, change, a.json)
                        }
                    };
                    let _ = writeln!(out, "{line}");
                });
                let _ = out.flush();
                let timed_out = ticked && deadline.is_some_and(|d| monotonic_ns() >= d);
                if exit.is_some() || timed_out {
                    if timed_out && exit.is_none() {
                        exit = Some(if a.exit_on_fault { 3 } else { 0 });
                    }
                    return CallbackProgression::Stop;
                }
                CallbackProgression::Continue
            })
            .map_err(|e| anyhow!("waitset: {e:?}"))?;
        if let Some(code) = exit {
            return Ok(ExitCode::from(code));
        }
        // Only SIGINT or SIGTERM ends the watch (the next wait reports it as a termination
        // request); any other signal that interrupted the wait (SIGCONT after a stop, a
        // debugger) goes on watching.
        if r == WaitSetRunResult::TerminationRequest {
            return Ok(ExitCode::SUCCESS);
        }
    }
}
