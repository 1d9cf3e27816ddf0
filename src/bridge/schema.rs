//! The bridge's MQTT topics and JSON payloads, version `SCHEMA`; `docs/mqtt.md` is their
//! documentation for consumers. A change that removes or retypes a field is a new version; new
//! fields may appear within one.
//!
//! | topic | payload | QoS | retained |
//! |---|---|---|---|
//! | `jointwatch/<cell>/<robot>/event` | [`EventMessage`] or `DroppedMessage` | 1 | no |
//! | `jointwatch/<cell>/<robot>/status` | `StatusMessage` | 1 | yes |
//! | `jointwatch/<cell>/bridge` | `online` / `offline` (the last will) | 1 | yes |

use jointwatch_ipc::record::EventRecord;
use jointwatch_ipc::{EventKind, FaultEvent, Status};
use serde::{Deserialize, Serialize};

/// The schema name every payload carries in its `schema` field.
pub(crate) const SCHEMA: &str = "jointwatch.mqtt.v1";

/// The bridge's presence payload while it runs.
pub const ONLINE: &str = "online";
/// Its presence payload after a clean stop, and its last will.
pub(crate) const OFFLINE: &str = "offline";

/// `jointwatch/<cell>/<robot>/event`.
pub(crate) fn event_topic(cell: &str, robot: &str) -> String {
    format!("jointwatch/{cell}/{robot}/event")
}

/// `jointwatch/<cell>/<robot>/status`.
pub(crate) fn status_topic(cell: &str, robot: &str) -> String {
    format!("jointwatch/{cell}/{robot}/status")
}

/// `jointwatch/<cell>/bridge`.
pub fn presence_topic(cell: &str) -> String {
    format!("jointwatch/{cell}/bridge")
}

/// Whether `name` can stand in a topic level: non-empty, no `/`, `+`, `#`, NUL or spaces.
pub(crate) fn check_topic_level(name: &str) -> Result<(), String> {
    if name.is_empty() {
        return Err("is empty".into());
    }
    if name.len() > 64 {
        return Err(format!("'{name}' is longer than 64 bytes"));
    }
    match name
        .chars()
        .find(|c| matches!(c, '/' | '+' | '#' | '\0') || c.is_whitespace() || c.is_control())
    {
        Some(c) => Err(format!(
            "'{name}' holds {c:?}, which an MQTT topic level cannot"
        )),
        None => Ok(()),
    }
}

/// Maps the cell PC's CLOCK_MONOTONIC to Unix time, as read when the bridge took a message in.
#[derive(Debug, Clone, Copy)]
pub struct WallClock {
    unix_minus_mono_ns: i128,
}

impl WallClock {
    /// The mapping now.
    pub fn now() -> Self {
        let unix = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i128);
        WallClock {
            unix_minus_mono_ns: unix - jointwatch_ipc::time::monotonic_ns() as i128,
        }
    }

    /// Unix time in ms of a CLOCK_MONOTONIC instant (0 stays 0: "never").
    pub(crate) fn unix_ms(&self, mono_ns: u64) -> u64 {
        if mono_ns == 0 {
            return 0;
        }
        ((mono_ns as i128 + self.unix_minus_mono_ns).max(0) / 1_000_000) as u64
    }
}

/// One fault event of one robot, as the daemon raised it: the event's one JSON form
/// ([`EventRecord`], `docs/events.md`) with the cell, the robot and the wall-clock time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventMessage {
    /// `SCHEMA`.
    pub schema: String,
    pub cell: String,
    pub robot: String,
    /// The event. A gap in its `event_seq` is an event lost (a `DroppedMessage` says which
    /// the bridge dropped); a repeat is a resend.
    #[serde(flatten)]
    pub event: EventRecord,
    /// When the daemon decided, Unix ms (the cell PC's clock).
    pub(crate) decision_time_unix_ms: u64,
}

impl EventMessage {
    /// The message for event `e` of `robot` in `cell`.
    pub fn new(cell: &str, robot: &str, e: &FaultEvent, clock: &WallClock) -> Self {
        EventMessage {
            schema: SCHEMA.into(),
            cell: cell.into(),
            robot: robot.into(),
            event: EventRecord::from(e),
            decision_time_unix_ms: clock.unix_ms(e.decision_time_ns),
        }
    }
}

/// Events of a robot that the bridge dropped (its buffer was full while the broker was away),
/// published on the event topic ahead of the robot's events that were kept.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct DroppedMessage {
    /// [`SCHEMA`].
    pub schema: String,
    pub cell: String,
    pub robot: String,
    /// Always `bridge_dropped`.
    pub kind: String,
    /// The first dropped event's sequence number.
    pub first_event_seq: u64,
    /// The last dropped event's sequence number.
    pub last_event_seq: u64,
    /// How many events were dropped in that range.
    pub count: u64,
}

/// The `kind` of a [`DroppedMessage`].
pub(crate) const DROPPED_KIND: &str = "bridge_dropped";

/// A robot's latest status heartbeat from the daemon, and whether the daemon still beats.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct StatusMessage {
    /// [`SCHEMA`].
    pub schema: String,
    pub cell: String,
    pub robot: String,
    /// `alive`, or `silent` when the daemon's heartbeat stopped for three of its periods (the
    /// other fields are then the last heartbeat's).
    pub daemon: String,
    /// `waiting`, `healthy`, `faulty`, `stale`, or `unknown_<n>`.
    pub state: String,
    /// The faulty joint while a fault is raised, else 0.
    pub joint: u32,
    /// The heartbeat's sequence number.
    pub seq: u64,
    /// When the daemon made it, Unix ms.
    pub(crate) time_unix_ms: u64,
    /// Samples received, rejected and lost, and events published, since the daemon started.
    pub samples_in: u64,
    /// See `samples_in`.
    pub rejected: u64,
    /// See `samples_in`.
    pub lost: u64,
    /// See `samples_in`.
    pub events_out: u64,
    /// The daemon's per-sample processing time: p50, p90, p99, max, ns.
    pub processing_ns: [u64; 4],
    /// The model's name.
    pub model: String,
    /// Each joint's estimated offset from its commissioned zero, deg (joints 1..6), and its
    /// standard error; `null` until the daemon has one.
    pub joint_offset_deg: Option<[f64; 6]>,
    /// See `joint_offset_deg`.
    pub joint_offset_se_deg: Option<[f64; 6]>,
    /// Events the bridge holds for the broker, and has dropped, over all robots.
    pub(crate) bridge_buffered: u64,
    /// See `bridge_buffered`.
    pub bridge_dropped: u64,
}

impl StatusMessage {
    /// The message for heartbeat `s`.
    pub fn new(
        cell: &str,
        robot: &str,
        s: &Status,
        silent: bool,
        clock: &WallClock,
        (bridge_buffered, bridge_dropped): (u64, u64),
    ) -> Self {
        StatusMessage {
            schema: SCHEMA.into(),
            cell: cell.into(),
            robot: robot.into(),
            daemon: if silent { "silent" } else { "alive" }.into(),
            state: s
                .state()
                .map_or_else(|| format!("unknown_{}", s.state), |k| k.name().into()),
            joint: s.joint,
            seq: s.seq,
            time_unix_ms: clock.unix_ms(s.time_ns),
            samples_in: s.samples_in,
            rejected: s.rejected,
            lost: s.lost,
            events_out: s.events_out,
            processing_ns: s.processing_ns,
            model: s.model_name().into(),
            joint_offset_deg: s.joint_health().map(|h| h.0),
            joint_offset_se_deg: s.joint_health().map(|h| h.1),
            bridge_buffered,
            bridge_dropped,
        }
    }
}

/// The kind name of a wire event kind, for logs.
pub(crate) fn kind_name(e: &FaultEvent) -> &'static str {
    e.kind().map_or("unknown", EventKind::name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use jointwatch_ipc::wire::NO_SECOND_OPINION;

    #[test]
    fn topic_levels_refuse_what_mqtt_cannot_carry() {
        assert!(check_topic_level("cell-7").is_ok());
        for bad in ["", "a/b", "a+", "#", "a b", "x\0"] {
            assert!(check_topic_level(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn an_event_round_trips_through_json_with_nan_as_null() {
        let e = FaultEvent {
            kind: EventKind::Raised as u32,
            joint: 3,
            second_opinion_joint: NO_SECOND_OPINION,
            scores: [0.1, 0.0, 0.0, 0.9, f64::NAN, 0.0, 0.0],
            decision_time_ns: 7_000_000,
            ..FaultEvent::default()
        };
        let m = EventMessage::new("c", "r", &e, &WallClock::now());
        let text = serde_json::to_string(&m).unwrap();
        assert!(
            text.contains("\"kind\":\"raised\"") && text.contains("null"),
            "{text}"
        );
        let back: EventMessage = serde_json::from_str(&text).unwrap();
        assert_eq!(back, m);
        assert_eq!(back.event.second_opinion_joint, None);
        assert!(back.decision_time_unix_ms > 1_600_000_000_000);
    }
}
