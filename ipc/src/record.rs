//! The one JSON form of a [`FaultEvent`] (feature `serde`), version [`EVENT_SCHEMA`]: what
//! `jointwatch watch --json`, `jointwatch diagnose --json` and the MQTT bridge write for an
//! event, each with its own fields around it (`docs/events.md`). A consumer parses it back with
//! serde into this type, not by field names of its own.
//!
//! Within one version fields may be added, never removed or retyped. Values the wire marks as
//! absent (a NaN offset or score, no reference detector) are `null`.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::wire::{EventKind, FaultEvent, NO_SECOND_OPINION};

/// The version of [`EventRecord`]'s fields.
pub const EVENT_SCHEMA: &str = "jointwatch.event.v1";

/// An event's kind as JSON writes it: the [`EventKind::name`] (`"raised"`, `"drift"`, ...),
/// or `"unknown_<n>"` for a wire value this build does not know (a newer daemon's).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KindName {
    /// A kind this build knows.
    Known(EventKind),
    /// The wire value of one it does not.
    Unknown(u32),
}

impl KindName {
    /// The kind of a wire value.
    pub fn of(wire: u32) -> Self {
        EventKind::from_u32(wire).map_or(KindName::Unknown(wire), KindName::Known)
    }

    /// The known kind, if it is one.
    pub fn known(self) -> Option<EventKind> {
        match self {
            KindName::Known(k) => Some(k),
            KindName::Unknown(_) => None,
        }
    }
}

impl PartialEq<EventKind> for KindName {
    fn eq(&self, other: &EventKind) -> bool {
        *self == KindName::Known(*other)
    }
}

impl std::fmt::Display for KindName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            KindName::Known(k) => f.write_str(k.name()),
            KindName::Unknown(n) => write!(f, "unknown_{n}"),
        }
    }
}

impl Serialize for KindName {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for KindName {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        if let Some(n) = name.strip_prefix("unknown_") {
            return n
                .parse()
                .map(KindName::Unknown)
                .map_err(|_| serde::de::Error::custom(format!("bad event kind '{name}'")));
        }
        (0..64)
            .filter_map(EventKind::from_u32)
            .find(|k| k.name() == name)
            .map(KindName::Known)
            .ok_or_else(|| serde::de::Error::custom(format!("unknown event kind '{name}'")))
    }
}

/// A [`FaultEvent`] as JSON carries it (all but the robot id, which the robot's name around
/// it replaces).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    /// What happened.
    pub kind: KindName,
    /// The daemon's event sequence number for this robot, from 0 at its start: a gap is an
    /// event lost; a repeat a resend.
    pub event_seq: u64,
    /// The joint 1..6 the kind names ([`FaultEvent::joint`]), else 0.
    pub joint: u32,
    /// The estimated offset, deg, where the model gives one.
    pub offset_deg: Option<f64>,
    /// What the reference detector (the GLRT) named: 0 healthy, 1..6 a joint; `null` when the
    /// model has none.
    pub second_opinion_joint: Option<u32>,
    /// The class scores: healthy, then joints 1..6 (for `suspect`: the threshold, then each
    /// joint's evidence in nats).
    pub scores: [Option<f64>; 7],
    /// The sequence number of the pose sample that decided it.
    pub trigger_seq: u64,
    /// That sample's sensor time, CLOCK_MONOTONIC ns (0 when none).
    pub trigger_sensor_time_ns: u64,
    /// When the daemon decided, CLOCK_MONOTONIC ns of the cell PC.
    pub decision_time_ns: u64,
}

pub(crate) fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

impl From<&FaultEvent> for EventRecord {
    fn from(e: &FaultEvent) -> Self {
        EventRecord {
            kind: KindName::of(e.kind),
            event_seq: e.event_seq,
            joint: e.joint,
            offset_deg: finite(e.offset_deg),
            second_opinion_joint: (e.second_opinion_joint != NO_SECOND_OPINION)
                .then_some(e.second_opinion_joint),
            scores: e.scores.map(finite),
            trigger_seq: e.trigger_seq,
            trigger_sensor_time_ns: e.trigger_sensor_time_ns,
            decision_time_ns: e.decision_time_ns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_event_goes_to_json_and_back_with_absent_values_null() {
        let e = FaultEvent {
            robot_id: 3,
            kind: EventKind::Raised as u32,
            event_seq: 4,
            joint: 2,
            second_opinion_joint: NO_SECOND_OPINION,
            offset_deg: 0.25,
            scores: [0.1, f64::NAN, 0.9, 0.0, 0.0, 0.0, 0.0],
            trigger_seq: 77,
            trigger_sensor_time_ns: 5,
            trigger_publish_time_ns: 6,
            decision_time_ns: 7,
        };
        let r = EventRecord::from(&e);
        let text = serde_json::to_string(&r).unwrap();
        assert!(text.starts_with(r#"{"kind":"raised","event_seq":4,"joint":2,"offset_deg":0.25,"second_opinion_joint":null,"scores":[0.1,null,0.9"#), "{text}");
        assert_eq!(serde_json::from_str::<EventRecord>(&text).unwrap(), r);
        assert_eq!(r.kind, EventKind::Raised);
        // A kind a newer daemon sends is named by its number, and read back as such.
        let newer = EventRecord::from(&FaultEvent { kind: 99, ..e });
        let text = serde_json::to_string(&newer).unwrap();
        assert!(text.contains(r#""kind":"unknown_99""#), "{text}");
        assert_eq!(
            serde_json::from_str::<EventRecord>(&text).unwrap().kind,
            KindName::Unknown(99)
        );
        let bad = text.replace("unknown_99", "exploded");
        let err = serde_json::from_str::<EventRecord>(&bad)
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown event kind 'exploded'"), "{err}");
    }
}
