//! The payloads: plain `#[repr(C)]` data with versioned type names. Enumerations travel as
//! integers (any bit pattern is a valid payload); use the accessors to decode them.

use iceoryx2::prelude::ZeroCopySend;

/// Bits of [`PoseSample::flags`].
pub mod flags {
    /// `joints_deg` holds the controller's reported joint angles.
    pub const JOINTS_VALID: u32 = 1 << 0;
    /// The orientation comes from the optical rigid body.
    pub const ORIENTATION_OPTICAL: u32 = 1 << 1;
    /// The orientation comes from the attitude sensor (IMU).
    pub const ORIENTATION_IMU: u32 = 1 << 2;
    /// The sample was replayed from a recorded feed.
    pub const REPLAYED: u32 = 1 << 3;
    // Bit 4 marked a producer's end-of-session sample in earlier builds: the end of a session
    // is now a [`crate::SessionControl`] on the robot's session service.
    /// The pose was not measured: the rigid body lost tracking. The pose fields hold nothing.
    pub const POSE_UNTRACKED: u32 = 1 << 5;
    /// No joints could be paired with the pose: the controller is silent, or its stream has a
    /// gap around the pose's instant.
    pub const JOINTS_STALE: u32 = 1 << 6;
    /// The controller reports the arm not running (not in running mode, or a protective or
    /// emergency stop): it may not be where its joints say.
    pub const ARM_NOT_RUNNING: u32 = 1 << 7;
    /// Any of these says the cell cannot be measured right now: the daemon counts such a
    /// sample, never scores it, and does not take it as a sign of life (so that a cell that
    /// stays unmeasurable goes stale, never faulty).
    pub const NOT_MEASURABLE: u32 = POSE_UNTRACKED | JOINTS_STALE | ARM_NOT_RUNNING;
    /// `joint_torques_nm` holds the torques the controller reports.
    pub const TORQUES_VALID: u32 = 1 << 8;
    /// `joint_temperatures_c` holds the joints' temperatures the controller reports.
    pub const TEMPERATURES_VALID: u32 = 1 << 9;
    /// `payload_kg` and `payload_cog_mm` hold the payload the controller is set to.
    pub const PAYLOAD_VALID: u32 = 1 << 10;
    /// The pose source restarted just before this sample (a Motive restart: its frame
    /// numbers started again), so the samples before are not to be compared with it: the
    /// daemon forgets them and reports the break as a stale period (a `SensorStale` event,
    /// then `SensorBack` with the next measurable sample).
    pub const SOURCE_RESTARTED: u32 = 1 << 11;
}

/// One measured end pose of one robot, in the robot base frame, with the joint angles the
/// controller reported. `Default` is all zeros.
///
/// The joint angles are always in the UR controller's convention (what RTDE's `actual_q`
/// reports, in degrees: `theta_DH = q` plus the arm's own calibration), whatever convention
/// the source recorded them in: producers convert on the way in.
///
/// The controller's own signals that explain how a loaded, warming arm departs from its rigid
/// model (torques, temperatures, payload) travel beside the joints, each group valid only
/// when its flag ([`flags::TORQUES_VALID`], [`flags::TEMPERATURES_VALID`],
/// [`flags::PAYLOAD_VALID`]) is set: a controller or a feed may lack any of them.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("jointwatch::PoseSample@v3")]
pub struct PoseSample {
    /// [`crate::RobotName::id`] of the robot.
    pub robot_id: u32,
    /// [`flags`] bits.
    pub flags: u32,
    /// Per-producer sequence number, from 0, +1 per sample: gaps are losses.
    pub seq: u64,
    /// When the sensor measured the pose (CLOCK_MONOTONIC ns).
    pub sensor_time_ns: u64,
    /// When the producer published the sample (CLOCK_MONOTONIC ns).
    pub publish_time_ns: u64,
    /// When the controller reported `joints_deg` (CLOCK_MONOTONIC ns); 0 when the producer
    /// knows only one time for both (then `sensor_time_ns` stands for it). A producer that
    /// pairs two streams stamps each with its own time; the daemon then pairs the pose with the
    /// joints interpolated at the pose's instant.
    pub joints_time_ns: u64,
    /// Tool position in mm.
    pub position_mm: [f64; 3],
    /// Tool orientation as a unit quaternion (w, x, y, z).
    pub orientation_wxyz: [f64; 4],
    /// Joint angles the controller reported (deg, the UR controller's convention), at
    /// `joints_time_ns` (or `sensor_time_ns` when that is 0).
    pub joints_deg: [f64; 6],
    /// Joint torques the controller reports (RTDE `actual_current_as_torque`, Nm), at the
    /// joints' instant; valid with [`flags::TORQUES_VALID`].
    pub joint_torques_nm: [f64; 6],
    /// Joint temperatures the controller reports (RTDE `joint_temperatures`, deg C); valid
    /// with [`flags::TEMPERATURES_VALID`].
    pub joint_temperatures_c: [f64; 6],
    /// The payload mass the controller is set to (RTDE `payload`, kg); valid with
    /// [`flags::PAYLOAD_VALID`].
    pub payload_kg: f64,
    /// Its centre of gravity in the tool flange frame (RTDE `payload_cog`, here in mm); valid
    /// with [`flags::PAYLOAD_VALID`].
    pub payload_cog_mm: [f64; 3],
}

/// What a [`FaultEvent`] announces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum EventKind {
    /// A joint fault was raised.
    Raised = 1,
    /// The raised fault cleared.
    Cleared = 2,
    /// No sample arrived within the deadline.
    SensorStale = 3,
    /// Samples arrive again after a stale period.
    SensorBack = 4,
    /// The daemon started serving this robot.
    DaemonStarted = 5,
    // 6 was a benchmark tick in earlier builds; benchmarks now read the verdict stream.
    /// A refined offset estimate (`offset_deg`) of the raised fault, from a full second of
    /// samples since its onset, or of a joint a `Drift` event named beside it, a second after
    /// that event (with several joints off, each offset fitted beside the others').
    Estimate = 7,
    /// Samples of two sources interleave on one robot (their sequence numbers keep going
    /// back): the diagnosis cannot be trusted until one stops.
    SourceConflict = 8,
    /// A producer ended its session cleanly: `trigger_seq` is the number of samples it sent,
    /// every one of them now counted as received or lost.
    SessionEnded = 9,
    /// The raised fault is on another joint than the one raised (`joint`, with its offset):
    /// the evidence for it has overtaken the raised joint's by the isolation margin. The
    /// fault stays raised; a line controller sends maintenance to this joint instead.
    Reassigned = 10,
    /// The evidence of an offset has passed the false-alarm threshold but does not yet tell
    /// which joint it is on (the sequential detector: two joints' evidence within the
    /// isolation margin). No joint is named (`joint` 0): `scores[0]` is the threshold and
    /// `scores[1..=6]` each joint's evidence, in nats. A line controller may stop on it; a
    /// `Raised` follows once one joint is isolated. Once per suspicion.
    Suspect = 11,
    /// A joint's estimated offset from its commissioned zero (`offset_deg`) has moved past
    /// the warning level with confidence, however slowly it got there: `joint` is drifting.
    /// Maintenance, not a stop. Three cases: with no fault raised, the estimate of all six
    /// joints over the last minute or so (once per joint until it falls back); the raised
    /// joint itself, raised below the level and grown past it since (once per raise); a
    /// second joint off beside the raised one, fitted with it on the samples since the raise
    /// (once per raise; the raised fault stays the one fault).
    Drift = 12,
}

impl EventKind {
    /// Decodes a wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            1 => EventKind::Raised,
            2 => EventKind::Cleared,
            3 => EventKind::SensorStale,
            4 => EventKind::SensorBack,
            5 => EventKind::DaemonStarted,
            7 => EventKind::Estimate,
            8 => EventKind::SourceConflict,
            9 => EventKind::SessionEnded,
            10 => EventKind::Reassigned,
            11 => EventKind::Suspect,
            12 => EventKind::Drift,
            _ => return None,
        })
    }

    /// Lower-case name, as printed by `jointwatch watch`.
    pub fn name(self) -> &'static str {
        match self {
            EventKind::Raised => "raised",
            EventKind::Cleared => "cleared",
            EventKind::SensorStale => "sensor_stale",
            EventKind::SensorBack => "sensor_back",
            EventKind::DaemonStarted => "daemon_started",
            EventKind::Estimate => "estimate",
            EventKind::SourceConflict => "source_conflict",
            EventKind::SessionEnded => "session_ended",
            EventKind::Reassigned => "reassigned",
            EventKind::Suspect => "suspect",
            EventKind::Drift => "drift",
        }
    }
}

/// What a [`SessionControl`] says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum SessionKind {
    /// The producer's last word: `count` samples were sent in this session.
    End = 1,
    /// The daemon's answer: it has taken every sample of the session it will ever get.
    Ended = 2,
}

/// Session control between a robot's producer and its daemon, on the robot's session service
/// ([`crate::services::session`]), beside (never in) the pose stream.
///
/// A producer ends its session with [`SessionKind::End`] and its `count` (one past its last
/// sequence number), so that the daemon counts the samples it never received as lost instead
/// of nowhere, and starts the next session at sequence number 0; the daemon answers with
/// [`SessionKind::Ended`], the same `count` and how many of them it lost, once it has drained
/// every sample queued before the end. Line controllers see the end as a
/// [`EventKind::SessionEnded`] fault event.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("jointwatch::SessionControl@v1")]
pub struct SessionControl {
    /// [`crate::RobotName::id`] of the robot.
    pub robot_id: u32,
    /// [`SessionKind`] as an integer; see [`Self::kind`].
    pub kind: u32,
    /// The samples the producer sent in the session.
    pub count: u64,
    /// Of those, the ones the daemon never received ([`SessionKind::Ended`] only).
    pub lost: u64,
    /// When it was sent (CLOCK_MONOTONIC ns).
    pub time_ns: u64,
}

impl SessionControl {
    /// The kind, when it is one this build knows.
    pub fn kind(&self) -> Option<SessionKind> {
        match self.kind {
            1 => Some(SessionKind::End),
            2 => Some(SessionKind::Ended),
            _ => None,
        }
    }
}

/// A change of a robot's diagnosis, raised by the daemon.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("jointwatch::FaultEvent@v1")]
pub struct FaultEvent {
    /// [`crate::RobotName::id`] of the robot.
    pub robot_id: u32,
    /// [`EventKind`] as an integer.
    pub kind: u32,
    /// Per-daemon event sequence number for this robot, from 0.
    pub event_seq: u64,
    /// Faulty joint 1..6 for `Raised` and `Reassigned` (the joint that cleared for `Cleared`,
    /// the drifting one for `Drift`), else 0.
    pub joint: u32,
    /// What the model-based reference detector (windowed GLRT) names at the decision time:
    /// joint 1..6, 0 for healthy, [`NO_SECOND_OPINION`] when the model has none.
    pub second_opinion_joint: u32,
    /// Estimated offset in degrees where the model gives one, else NaN.
    pub offset_deg: f64,
    /// Class scores: healthy, then joints 1..6 (the model's outputs).
    pub scores: [f64; 7],
    /// Sequence number of the sample that triggered the event.
    pub trigger_seq: u64,
    /// Its sensor time (CLOCK_MONOTONIC ns).
    pub trigger_sensor_time_ns: u64,
    /// Its publish time (CLOCK_MONOTONIC ns).
    pub trigger_publish_time_ns: u64,
    /// When the daemon decided (CLOCK_MONOTONIC ns).
    pub decision_time_ns: u64,
}

/// [`FaultEvent::second_opinion_joint`] when there is no reference detector.
pub const NO_SECOND_OPINION: u32 = u32::MAX;

impl FaultEvent {
    /// The event kind, if the wire value is a known one.
    pub fn kind(&self) -> Option<EventKind> {
        EventKind::from_u32(self.kind)
    }
}

/// The daemon's decision on one sample, before debouncing: published on a robot's verdict
/// service for every k-th sample it infers on when the daemon is asked to (`verdict_every`),
/// for plots of the scores over time and for latency measurements. A consumer that only needs
/// to know about faults reads the [`FaultEvent`]s instead.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("jointwatch::Verdict@v1")]
pub struct Verdict {
    /// [`crate::RobotName::id`] of the robot.
    pub robot_id: u32,
    /// This sample's class: 0 healthy, 1..6 the joint the detector names.
    pub class: u32,
    /// The joint raised after debouncing (what the fault events have said so far), else 0.
    pub raised_joint: u32,
    /// What the model-based reference detector (windowed GLRT) names for this sample: joint
    /// 1..6, 0 for healthy, [`NO_SECOND_OPINION`] when the model has none.
    pub second_opinion_joint: u32,
    /// Per-daemon verdict sequence number for this robot, from 0: gaps are verdicts lost.
    pub verdict_seq: u64,
    /// Class scores: healthy, then joints 1..6 (the model's outputs).
    pub scores: [f64; 7],
    /// Estimated offset of the class's joint in degrees where the model gives one, else NaN.
    pub offset_deg: f64,
    /// Sequence number of the sample decided on.
    pub sample_seq: u64,
    /// Its sensor time (CLOCK_MONOTONIC ns).
    pub sample_sensor_time_ns: u64,
    /// Its publish time (CLOCK_MONOTONIC ns).
    pub sample_publish_time_ns: u64,
    /// When the daemon decided (CLOCK_MONOTONIC ns).
    pub decision_time_ns: u64,
}

/// What the daemon thinks of a robot, in [`Status::state`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum RobotState {
    /// No sample yet.
    Waiting = 0,
    /// Samples arrive and no fault is raised.
    Healthy = 1,
    /// A fault is raised.
    Faulty = 2,
    /// The producer has gone silent.
    Stale = 3,
}

impl RobotState {
    /// Decodes a wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            0 => RobotState::Waiting,
            1 => RobotState::Healthy,
            2 => RobotState::Faulty,
            3 => RobotState::Stale,
            _ => return None,
        })
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            RobotState::Waiting => "waiting",
            RobotState::Healthy => "healthy",
            RobotState::Faulty => "faulty",
            RobotState::Stale => "stale",
        }
    }
}

/// The daemon's periodic heartbeat for one robot.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("jointwatch::Status@v2")]
pub struct Status {
    /// [`crate::RobotName::id`] of the robot.
    pub robot_id: u32,
    /// [`RobotState`] as an integer.
    pub state: u32,
    /// Heartbeat sequence number.
    pub seq: u64,
    /// When the heartbeat was made (CLOCK_MONOTONIC ns).
    pub time_ns: u64,
    /// Samples received.
    pub samples_in: u64,
    /// Samples rejected as invalid.
    pub rejected: u64,
    /// Samples lost: gaps in the producer's sequence numbers.
    pub lost: u64,
    /// Fault events published.
    pub events_out: u64,
    /// Faulty joint while a fault is raised, else 0.
    pub joint: u32,
    /// The heartbeat period, ms: a consumer that hears nothing for three periods knows the
    /// daemon is gone ([`crate::heartbeat::HeartbeatMonitor`]).
    pub interval_ms: u32,
    /// Per-sample processing time percentiles in ns: p50, p90, p99, max (since start).
    pub processing_ns: [u64; 4],
    /// Model name, UTF-8, NUL padded.
    pub model_name: [u8; 32],
    /// SHA-256 of the model file.
    pub model_sha256: [u8; 32],
    /// Each joint's estimated offset from its commissioned zero (joints 1..6, deg), estimated
    /// together over about the last minute; NaN until the motion has told them apart (or for
    /// a model without residuals).
    pub joint_offset_deg: [f64; 6],
    /// Their standard errors, deg (NaN likewise). What they leave out is the commissioning's
    /// own accuracy, a few thousandths of a degree on a well-calibrated cell.
    pub joint_offset_se_deg: [f64; 6],
}

impl Status {
    /// The state, if the wire value is a known one.
    pub fn state(&self) -> Option<RobotState> {
        RobotState::from_u32(self.state)
    }

    /// Each joint's estimated offset and its standard error (deg), once known.
    pub fn joint_health(&self) -> Option<([f64; 6], [f64; 6])> {
        let known = self
            .joint_offset_deg
            .iter()
            .chain(&self.joint_offset_se_deg)
            .all(|v| v.is_finite());
        known.then_some((self.joint_offset_deg, self.joint_offset_se_deg))
    }

    /// The model name as text.
    pub fn model_name(&self) -> &str {
        let end = self.model_name.iter().position(|&b| b == 0).unwrap_or(32);
        std::str::from_utf8(&self.model_name[..end]).unwrap_or("?")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_stable_and_enums_round_trip() {
        assert_eq!(std::mem::size_of::<PoseSample>(), 272);
        assert_eq!(std::mem::size_of::<FaultEvent>(), 120);
        assert_eq!(std::mem::size_of::<Status>(), 256);
        assert_eq!(std::mem::size_of::<Verdict>(), 120);
        for k in (1..=5).chain(7..=12) {
            assert_eq!(EventKind::from_u32(k).unwrap() as u32, k);
        }
        assert_eq!(EventKind::from_u32(6), None);
        assert_eq!(EventKind::from_u32(99), None);
        assert_eq!(RobotState::from_u32(2), Some(RobotState::Faulty));
    }
}
