//! What the engine says: fault events and verdicts, numbered per robot, with the opinion of the
//! last inference (the network's scores, the offsets, the reference detector's class) filled in.

use jointwatch_ipc::wire::{NO_SECOND_OPINION, Verdict};
use jointwatch_ipc::{EventKind, FaultEvent};

use super::sample::Measurement;
use crate::class::{Class, JointId};

/// What the last inference thinks, as messages carry it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Opinion {
    /// Class scores: healthy (one minus the largest joint score), then joints 1..6.
    pub scores: [f64; 7],
    /// Estimated offset of each joint where the model gives one, else NaN.
    pub offsets_deg: [f64; 6],
    /// The reference detector's class, `None` for models without one.
    pub reference: Option<Class>,
}

impl Opinion {
    /// From the network's six outputs.
    #[inline]
    pub fn new(outputs: &[f64; 6], offsets_deg: [f64; 6], reference: Option<Class>) -> Self {
        let mut scores = [0.0; 7];
        scores[0] = 1.0 - outputs.iter().copied().fold(0.0, f64::max);
        scores[1..].copy_from_slice(outputs);
        Opinion {
            scores,
            offsets_deg,
            reference,
        }
    }

    fn offset_of(&self, joint: Option<JointId>) -> f64 {
        joint.map_or(f64::NAN, |j| self.offsets_deg[j.index()])
    }

    fn second_opinion(&self) -> u32 {
        self.reference.map_or(NO_SECOND_OPINION, Class::wire)
    }
}

/// Numbers one robot's messages and builds them.
#[derive(Debug, Clone)]
pub struct Messages {
    robot_id: u32,
    events_made: u64,
    verdicts_made: u64,
}

impl Messages {
    /// For robot `robot_id`, numbering from 0.
    pub fn new(robot_id: u32) -> Self {
        Messages {
            robot_id,
            events_made: 0,
            verdicts_made: 0,
        }
    }

    /// Fault events made so far.
    pub(crate) fn events_made(&self) -> u64 {
        self.events_made
    }

    /// Verdicts made so far.
    pub(crate) fn verdicts_made(&self) -> u64 {
        self.verdicts_made
    }

    /// A fault event of `kind` about `joint`, triggered by `trigger` (if a sample did), decided
    /// at `now_ns`. Its offset is `offset_deg` when given, else the opinion's for the joint.
    pub fn event(
        &mut self,
        kind: EventKind,
        joint: Option<JointId>,
        trigger: Option<&Measurement>,
        now_ns: u64,
        opinion: Option<&Opinion>,
        offset_deg: Option<f64>,
    ) -> FaultEvent {
        let e = FaultEvent {
            robot_id: self.robot_id,
            kind: kind as u32,
            event_seq: self.events_made,
            joint: joint.map_or(0, JointId::wire),
            second_opinion_joint: opinion.map_or(NO_SECOND_OPINION, Opinion::second_opinion),
            offset_deg: offset_deg
                .or(opinion.map(|o| o.offset_of(joint)))
                .unwrap_or(f64::NAN),
            scores: opinion.map_or([f64::NAN; 7], |o| o.scores),
            trigger_seq: trigger.map_or(0, |m| m.seq),
            trigger_sensor_time_ns: trigger.map_or(0, |m| m.sensor_time_ns),
            trigger_publish_time_ns: trigger.map_or(0, |m| m.publish_time_ns),
            decision_time_ns: now_ns,
        };
        self.events_made += 1;
        e
    }

    /// The verdict on sample `m`: its class, the joint raised, the opinion behind them.
    pub fn verdict(
        &mut self,
        m: &Measurement,
        class: Class,
        raised: Option<JointId>,
        opinion: &Opinion,
        now_ns: u64,
    ) -> Verdict {
        let v = Verdict {
            robot_id: self.robot_id,
            class: class.wire(),
            raised_joint: raised.map_or(0, JointId::wire),
            second_opinion_joint: opinion.second_opinion(),
            verdict_seq: self.verdicts_made,
            scores: opinion.scores,
            offset_deg: opinion.offset_of(class.joint()),
            sample_seq: m.seq,
            sample_sensor_time_ns: m.sensor_time_ns,
            sample_publish_time_ns: m.publish_time_ns,
            decision_time_ns: now_ns,
        };
        self.verdicts_made += 1;
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_numbered_and_carry_the_opinion() {
        let mut m = Messages::new(7);
        let j = JointId::new(2).unwrap();
        let opinion = Opinion::new(
            &[0.1, 0.8, 0.0, 0.0, 0.0, 0.2],
            [0.0, 0.4, f64::NAN, 0.0, 0.0, 0.0],
            Some(Class::Joint(j)),
        );
        assert_eq!(opinion.scores[0], 1.0 - 0.8);
        let started = m.event(EventKind::DaemonStarted, None, None, 5, None, None);
        assert_eq!(
            (started.event_seq, started.joint, started.robot_id),
            (0, 0, 7)
        );
        assert_eq!(started.second_opinion_joint, NO_SECOND_OPINION);
        assert!(started.scores.iter().all(|s| s.is_nan()) && started.offset_deg.is_nan());
        let sample = Measurement {
            seq: 41,
            sensor_time_ns: 100,
            publish_time_ns: 110,
            ..Measurement::ZERO
        };
        let raised = m.event(
            EventKind::Raised,
            Some(j),
            Some(&sample),
            120,
            Some(&opinion),
            None,
        );
        assert_eq!(
            (raised.event_seq, raised.joint, raised.offset_deg),
            (1, 2, 0.4)
        );
        assert_eq!(
            (raised.trigger_seq, raised.trigger_publish_time_ns),
            (41, 110)
        );
        assert_eq!(raised.second_opinion_joint, 2);
        let estimate = m.event(
            EventKind::Estimate,
            Some(j),
            None,
            130,
            Some(&opinion),
            Some(0.45),
        );
        assert_eq!(estimate.offset_deg, 0.45);
        assert_eq!(m.events_made(), 3);
        let v = m.verdict(&sample, Class::Joint(j), None, &opinion, 125);
        let v2 = m.verdict(&sample, Class::Healthy, Some(j), &opinion, 126);
        assert_eq!(
            (v.verdict_seq, v.class, v.raised_joint, v.offset_deg),
            (0, 2, 0, 0.4)
        );
        assert_eq!((v2.verdict_seq, v2.class, v2.raised_joint), (1, 0, 2));
        assert!(v2.offset_deg.is_nan(), "a healthy class has no offset");
    }
}
