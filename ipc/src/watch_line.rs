//! The lines `jointwatch watch` prints for a robot's outputs (feature `serde`): as JSON, one
//! [`WatchLine`] per line, tagged by `type` (`docs/events.md`), which a consumer parses back
//! into this type; and as text, for a person. Events carry the one event form
//! ([`EventRecord`]); statuses, verdicts and the daemon's liveness have theirs here.

use serde::{Deserialize, Serialize};

use crate::heartbeat::Liveness;
use crate::record::{EventRecord, finite};
use crate::wire::{EventKind, FaultEvent, NO_SECOND_OPINION, RobotState, Status, Verdict};

/// One line of `jointwatch watch --json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum WatchLine {
    /// A fault event, with the latencies the watcher saw.
    Event {
        /// The robot's name.
        robot: String,
        /// The event.
        #[serde(flatten)]
        event: EventRecord,
        /// From the triggering sample's publication to the daemon's decision, us.
        decision_latency_us: f64,
        /// From the triggering sample's publication to the watcher's receipt, us.
        end_to_end_us: f64,
    },
    /// A status heartbeat.
    Status(StatusRecord),
    /// A per-sample verdict (`--verdicts`).
    Verdict(VerdictRecord),
    /// The daemon's heartbeats stopped: nothing diagnoses the robot.
    DaemonSilent {
        /// The robot's name.
        robot: String,
        /// Whether a heartbeat was ever heard.
        heard: bool,
        /// How long the heartbeats have been missing, ms.
        silent_for_ms: u64,
    },
    /// Heartbeats again after a silence.
    DaemonBack {
        /// The robot's name.
        robot: String,
    },
}

/// A processing-time summary of a status, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProcessingNs {
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// Largest.
    pub max: u64,
}

/// A [`Status`] as JSON carries it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusRecord {
    /// The robot's name.
    pub robot: String,
    /// The state's name ([`RobotState::name`]), `unknown` for a wire value this build lacks.
    pub state: String,
    /// The raised joint 1..6, else 0.
    pub joint: u32,
    /// The heartbeat's sequence number.
    pub seq: u64,
    /// Samples taken in.
    pub samples_in: u64,
    /// Samples rejected as bad.
    pub rejected: u64,
    /// Samples lost (sequence gaps).
    pub lost: u64,
    /// Events published.
    pub events_out: u64,
    /// Processing time per sample.
    pub processing_ns: ProcessingNs,
    /// The model's name.
    pub model: String,
    /// Each joint's estimated offset against its commissioned zero, deg, once known.
    pub joint_offset_deg: Option<[f64; 6]>,
    /// Their standard errors, deg.
    pub joint_offset_se_deg: Option<[f64; 6]>,
}

impl StatusRecord {
    /// The record of `robot`'s status `s`.
    pub fn new(robot: &str, s: &Status) -> Self {
        let p = s.processing_ns;
        StatusRecord {
            robot: robot.into(),
            state: s.state().map_or("unknown", RobotState::name).into(),
            joint: s.joint,
            seq: s.seq,
            samples_in: s.samples_in,
            rejected: s.rejected,
            lost: s.lost,
            events_out: s.events_out,
            processing_ns: ProcessingNs {
                p50: p[0],
                p90: p[1],
                p99: p[2],
                max: p[3],
            },
            model: s.model_name().into(),
            joint_offset_deg: s.joint_health().map(|h| h.0),
            joint_offset_se_deg: s.joint_health().map(|h| h.1),
        }
    }
}

/// A [`Verdict`] as JSON carries it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VerdictRecord {
    /// The robot's name.
    pub robot: String,
    /// The decided class: 0 healthy, 1..6 a joint.
    pub class: u32,
    /// The raised joint 1..6, else 0.
    pub raised_joint: u32,
    /// What the reference detector named, where the model has one.
    pub second_opinion: Option<u32>,
    /// The estimated offset, deg, where there is one.
    pub deg: Option<f64>,
    /// The verdict's sequence number.
    pub verdict_seq: u64,
    /// The sample it is of.
    pub sample_seq: u64,
    /// That sample's sensor time, ns.
    pub sample_sensor_time_ns: u64,
    /// When the daemon decided, CLOCK_MONOTONIC ns.
    pub decision_time_ns: u64,
    /// The class scores: healthy, then joints 1..6.
    pub scores: [Option<f64>; 7],
}

impl VerdictRecord {
    /// The record of `robot`'s verdict `v`.
    pub fn new(robot: &str, v: &Verdict) -> Self {
        VerdictRecord {
            robot: robot.into(),
            class: v.class,
            raised_joint: v.raised_joint,
            second_opinion: (v.second_opinion_joint != NO_SECOND_OPINION)
                .then_some(v.second_opinion_joint),
            deg: finite(v.offset_deg),
            verdict_seq: v.verdict_seq,
            sample_seq: v.sample_seq,
            sample_sensor_time_ns: v.sample_sensor_time_ns,
            decision_time_ns: v.decision_time_ns,
            scores: v.scores.map(finite),
        }
    }
}

/// Microseconds from the event's triggering sample to its decision, and to `now_ns`.
fn latencies_us(e: &FaultEvent, now_ns: u64) -> (f64, f64) {
    let decide = e.decision_time_ns.saturating_sub(e.trigger_publish_time_ns) as f64 / 1e3;
    let e2e = now_ns.saturating_sub(e.trigger_publish_time_ns) as f64 / 1e3;
    (decide, e2e)
}

impl WatchLine {
    /// The line of `robot`'s event `e`, received at `now_ns` (CLOCK_MONOTONIC).
    pub fn event(robot: &str, e: &FaultEvent, now_ns: u64) -> Self {
        let (decision_latency_us, end_to_end_us) = latencies_us(e, now_ns);
        WatchLine::Event {
            robot: robot.into(),
            event: EventRecord::from(e),
            decision_latency_us,
            end_to_end_us,
        }
    }

    /// The line of a change in whether `robot`'s daemon is heard, at `now_ns`.
    pub fn liveness(robot: &str, change: Liveness, now_ns: u64) -> Self {
        match change {
            Liveness::Silent { heard, since_ns } => WatchLine::DaemonSilent {
                robot: robot.into(),
                heard,
                silent_for_ms: now_ns.saturating_sub(since_ns) / 1_000_000,
            },
            Liveness::Back => WatchLine::DaemonBack {
                robot: robot.into(),
            },
        }
    }
}

/// A `Suspect` event's evidence per joint, against its threshold.
pub fn suspect_evidence(e: &FaultEvent) -> String {
    let joints: Vec<String> = (1..=6)
        .map(|j| format!("{j}: {:.1}", e.scores[j]))
        .collect();
    format!("{}; threshold {:.1}", joints.join(", "), e.scores[0])
}

/// `robot`'s event `e`, received at `now_ns`, as text.
pub fn event_text(robot: &str, e: &FaultEvent, now_ns: u64) -> String {
    let (decide_us, e2e_us) = latencies_us(e, now_ns);
    let what = match e.kind() {
        Some(EventKind::Raised) => format!("FAULT RAISED on joint {}", e.joint),
        Some(EventKind::Reassigned) => format!("FAULT REASSIGNED to joint {}", e.joint),
        Some(EventKind::Suspect) => format!(
            "FAULT SUSPECTED, joint not yet isolated (evidence, nats: {})",
            suspect_evidence(e)
        ),
        Some(EventKind::Cleared) => format!("fault on joint {} cleared", e.joint),
        Some(k) => k.name().replace('_', " "),
        None => format!("unknown event kind {}", e.kind),
    };
    let deg = finite(e.offset_deg).map_or(String::new(), |d| format!(", offset {d:+.3} deg"));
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

/// `robot`'s verdict as text.
pub fn verdict_text(robot: &str, v: &Verdict) -> String {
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

/// A change in whether `robot`'s daemon is heard, at `now_ns`, as text.
pub fn liveness_text(robot: &str, change: Liveness, now_ns: u64) -> String {
    match change {
        Liveness::Silent { heard, since_ns } => format!(
            "{robot}: DAEMON SILENT: {} for {} ms; the robot is not being diagnosed",
            if heard {
                "no heartbeat"
            } else {
                "no heartbeat ever"
            },
            now_ns.saturating_sub(since_ns) / 1_000_000
        ),
        Liveness::Back => format!("{robot}: daemon back: heartbeats again"),
    }
}

/// `robot`'s status as text.
pub fn status_text(robot: &str, s: &Status) -> String {
    let state = s.state().map_or("unknown", RobotState::name);
    let health = s.joint_health().map_or(String::new(), |(x, se)| {
        let joints: Vec<String> = (0..6)
            .map(|j| format!("{}: {:+.4}+-{:.4}", j + 1, x[j], se[j]))
            .collect();
        format!("; joint offsets deg {}", joints.join(", "))
    });
    let joint = if s.joint > 0 {
        format!(" (joint {})", s.joint)
    } else {
        String::new()
    };
    format!(
        "{robot}: status {state}{joint}; {} samples, {} rejected, {} lost, {} events; processing p50 {} ns p99 {} ns; model {}{health}",
        s.samples_in,
        s.rejected,
        s.lost,
        s.events_out,
        s.processing_ns[0],
        s.processing_ns[2],
        s.model_name()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_line_goes_to_json_tagged_by_type_and_back() {
        let e = FaultEvent {
            kind: EventKind::Raised as u32,
            joint: 3,
            offset_deg: 0.5,
            trigger_publish_time_ns: 1_000,
            decision_time_ns: 3_000,
            ..FaultEvent::default()
        };
        let status = Status {
            state: RobotState::Faulty as u32,
            joint: 3,
            joint_offset_deg: [f64::NAN; 6],
            joint_offset_se_deg: [f64::NAN; 6],
            ..Status::default()
        };
        let verdict = Verdict {
            robot_id: 0,
            class: 3,
            raised_joint: 3,
            second_opinion_joint: NO_SECOND_OPINION,
            verdict_seq: 9,
            scores: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, f64::NAN],
            offset_deg: 0.5,
            sample_seq: 90,
            sample_sensor_time_ns: 1,
            sample_publish_time_ns: 2,
            decision_time_ns: 3,
        };
        let lines = [
            WatchLine::event("r1", &e, 11_000),
            WatchLine::Status(StatusRecord::new("r1", &status)),
            WatchLine::Verdict(VerdictRecord::new("r1", &verdict)),
            WatchLine::liveness(
                "r1",
                Liveness::Silent {
                    heard: true,
                    since_ns: 0,
                },
                5_000_000,
            ),
            WatchLine::liveness("r1", Liveness::Back, 0),
        ];
        let types = ["event", "status", "verdict", "daemon_silent", "daemon_back"];
        for (line, ty) in lines.iter().zip(types) {
            let text = serde_json::to_string(line).unwrap();
            assert!(
                text.starts_with(&format!(r#"{{"type":"{ty}","robot":"r1""#)),
                "{text}"
            );
            assert_eq!(&serde_json::from_str::<WatchLine>(&text).unwrap(), line);
        }
        let WatchLine::Event {
            decision_latency_us,
            end_to_end_us,
            ..
        } = lines[0]
        else {
            unreachable!()
        };
        assert_eq!((decision_latency_us, end_to_end_us), (2.0, 10.0));
        let WatchLine::Status(s) = &lines[1] else {
            unreachable!()
        };
        assert_eq!((s.state.as_str(), s.joint_offset_deg), ("faulty", None));
        assert!(
            event_text("r1", &e, 11_000).contains("FAULT RAISED on joint 3, offset +0.500 deg")
        );
    }
}
