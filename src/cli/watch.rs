//! `jointwatch watch`: prints a robot's fault events and status heartbeats as they arrive, and
//! with `--verdicts` its per-sample verdicts, sleeping on a WaitSet.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Result, anyhow};
use clap::Args;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use jointwatch_ipc::heartbeat::{HeartbeatMonitor, Liveness};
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
    let faults = services::fault(&node, &robot)?;
    let status = services::status(&node, &robot)?;
    let (fsub, flis) = (faults.subscriber()?, faults.listener()?);
    let (ssub, slis) = (status.subscriber()?, status.listener()?);
    let verdicts = match a.verdicts {
        true => {
            let ch = services::verdict(&node, &robot)?;
            Some((ch.subscriber()?, ch.listener()?))
        }
        false => None,
    };
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("waitset: {e:?}"))?;
    let fg = waitset
        .attach_notification(&flis)
        .map_err(|e| anyhow!("waitset: {e:?}"))?;
    let sg = waitset
        .attach_notification(&slis)
        .map_err(|e| anyhow!("waitset: {e:?}"))?;
    let vg = match &verdicts {
        Some((_, l)) => Some(
            waitset
                .attach_notification(l)
                .map_err(|e| anyhow!("waitset: {e:?}"))?,
        ),
        None => None,
    };
    let deadline = a
        .timeout
        .map(|t| monotonic_ns() + (t.max(0.0) * 1e9) as u64);
    // Ticks for the timeout and for noticing a daemon that falls silent.
    let tick = waitset
        .attach_interval(Duration::from_millis(100))
        .map_err(|e| anyhow!("waitset: {e:?}"))?;
    let mut heartbeats = HeartbeatMonitor::new(monotonic_ns());
    if !a.json {
        eprintln!(
            "watching robot {robot} ({}, {}); Ctrl-C to stop",
            faults.name(),
            status.name()
        );
    }
    let mut exit: Option<u8> = None;
    let mut out = std::io::stdout().lock();
    loop {
        let r = waitset
            .wait_and_process_once(|id| {
                use std::io::Write;
                // Each tick looks at both queues too: a wake-up iceoryx2 never connected (it
                // gives up silently when the first attempt fails) costs a tick, not an event.
                let ticked = id.has_event_from(&tick);
                if id.has_event_from(&fg) || ticked {
                    let _ = flis.try_wait(|_| {});
                    while let Ok(Some(s)) = fsub.receive() {
                        let e = *s;
                        let _ = writeln!(out, "{}", event_line(robot.as_str(), &e, a.json));
                        if a.exit_on_fault && e.kind() == Some(EventKind::Raised) && exit.is_none()
                        {
                            exit = Some(EXIT_FAULT_BASE + e.joint.min(6) as u8);
                        }
                    }
                }
                if id.has_event_from(&sg) || ticked {
                    let _ = slis.try_wait(|_| {});
                    while let Ok(Some(s)) = ssub.receive() {
                        if let Some(change) = heartbeats.heartbeat(&s, monotonic_ns()) {
                            let _ =
                                writeln!(out, "{}", liveness_line(robot.as_str(), change, a.json));
                        }
                        if !a.no_status {
                            let _ = writeln!(out, "{}", status_line(robot.as_str(), &s, a.json));
                        }
                    }
                }
                if let (Some((vsub, vlis)), Some(vg)) = (&verdicts, &vg)
                    && (id.has_event_from(vg) || ticked)
                {
                    let _ = vlis.try_wait(|_| {});
                    while let Ok(Some(v)) = vsub.receive() {
                        let _ = writeln!(out, "{}", verdict_line(robot.as_str(), &v, a.json));
                    }
                }
                if ticked && let Some(change) = heartbeats.check(monotonic_ns()) {
                    let _ = writeln!(out, "{}", liveness_line(robot.as_str(), change, a.json));
                    if a.exit_on_fault && exit.is_none() {
                        exit = Some(EXIT_DAEMON_SILENT);
                    }
                }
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
