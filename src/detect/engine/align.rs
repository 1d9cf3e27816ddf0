//! Applies the commissioned stream delay, the one place it is applied: the delay says the pose
//! shows the arm `delay` before its time stamp (on the joints' clock), so each pose is paired
//! with the joints at its stamp less the delay, read from a [`JointTrack`] of the joints the
//! samples carried (the same pairing the live producer does at the camera's mid-exposure).
//!
//! When the pose's instant is newer than the newest joints (a negative delay: the joints lag),
//! the pose waits in a fixed queue until the joints catch up, so that the decision is delayed
//! instead of extrapolated; only a lead of at most `MAX_LEAD_NS` (a delay estimated a few
//! microseconds negative on a cell that has none) is extrapolated from the last two readings,
//! rather than holding every decision back by a whole sample. With no delay and one stamp for
//! both, a measurement passes unchanged (the same bits as without alignment). Fixed size, no
//! allocation; a pose that cannot be paired (the start of a stream, a gap in the joints longer
//! than the track's `MAX_GAP_NS`, a full queue) is counted, never used.

use jointwatch_feed::ControllerSignals;
use jointwatch_feed::joint_track::{JointReading, JointTrack, JointsAt};
use jointwatch_util::ring::Ring;

use super::sample::Measurement;

/// Poses that can wait for their joints.
pub(crate) const POSE_QUEUE: usize = 64;
/// The furthest past the newest joint reading a pose's instant is extrapolated to, ns.
pub(crate) const MAX_LEAD_NS: u64 = 500_000;

/// The aligner of one robot.
#[derive(Debug, Clone)]
pub struct StreamAligner {
    delay_ns: i64,
    history: JointTrack,
    queue: Ring<Measurement, POSE_QUEUE>,
    unpaired: u64,
}

impl StreamAligner {
    /// An aligner for a stream delay of `delay_ms` (the pose shows the arm that long before
    /// its time stamp).
    pub fn new(delay_ms: f64) -> Self {
        StreamAligner {
            delay_ns: (delay_ms * 1e6).round() as i64,
            history: JointTrack::default(),
            queue: Ring::filled(Measurement::ZERO),
            unpaired: 0,
        }
    }

    /// Poses dropped because no joints could be paired with them.
    pub fn unpaired(&self) -> u64 {
        self.unpaired
    }

    /// Forgets everything held (a restarted producer).
    pub fn clear(&mut self) {
        self.history.clear();
        self.queue.clear();
    }

    /// Takes a measurement in and, when it needs no pairing (no delay, one stamp for pose and
    /// joints, nothing waiting before it), hands it straight back: the common case costs no
    /// trip through the queue and no history. Otherwise it queues it; [`Self::pop`] then hands out those ready.
    #[inline]
    pub(crate) fn push_or_pass(&mut self, m: Measurement) -> Option<Measurement> {
        if self.delay_ns == 0
            && self.queue.is_empty()
            && m.joints.is_some()
            && m.joints_time_ns == m.sensor_time_ns
        {
            // Nothing will be interpolated from it: the history starts afresh if stamps ever
            // come apart (the first such pose then counts as unpaired).
            self.history.clear();
            return Some(m);
        }
        self.push(m);
        None
    }

    /// Takes a measurement (with joints) in; then [`Self::pop`] hands out those ready.
    #[inline]
    pub fn push(&mut self, m: Measurement) {
        if let Some(q_deg) = m.joints {
            // Only the angles are paired: the torques and temperatures, which change slowly
            // against a delay of milliseconds, stay the pose's own sample's.
            self.history.push(JointReading {
                t_ns: m.joints_time_ns,
                q_deg,
                running: true,
                signals: ControllerSignals::NONE,
            });
        }
        if self.queue.push(m).is_some() {
            // The oldest waiting pose made room: it is never paired.
            self.unpaired += 1;
        }
    }

    /// The next waiting pose whose joints are known, with the joints at its instant; poses
    /// that can never be paired are dropped (and counted) on the way.
    #[inline]
    pub fn pop(&mut self) -> Option<Measurement> {
        while let Some(&m) = self.queue.oldest() {
            let instant = m.sensor_time_ns.saturating_add_signed(-self.delay_ns);
            if self.delay_ns == 0 && instant == m.joints_time_ns && m.joints.is_some() {
                // Stamped together, no delay: the sample's own joints.
                self.queue.pop_oldest();
                return Some(m);
            }
            match self.history.at(instant, MAX_LEAD_NS) {
                // The joints have not got there yet.
                JointsAt::NotYet => return None,
                JointsAt::Joints(r) => {
                    self.queue.pop_oldest();
                    return Some(Measurement {
                        joints: Some(r.q_deg),
                        joints_time_ns: instant,
                        ..m
                    });
                }
                JointsAt::Unpairable => {
                    self.queue.pop_oldest();
                    self.unpaired += 1;
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(seq: u64, t_ns: u64, joints_t_ns: u64, q0: f64) -> Measurement {
        Measurement {
            seq,
            sensor_time_ns: t_ns,
            joints: Some([q0; 6]),
            joints_time_ns: joints_t_ns,
            ..Measurement::ZERO
        }
    }

    #[test]
    fn no_delay_passes_measurements_unchanged() {
        let mut a = StreamAligner::new(0.0);
        for k in 0..200u64 {
            let x = m(k, 1_000 + k * 4_000_000, 1_000 + k * 4_000_000, k as f64);
            if k % 2 == 0 {
                assert_eq!(a.push_or_pass(x), Some(x));
            } else {
                a.push(x);
                assert_eq!(a.pop(), Some(x));
            }
            assert_eq!(a.pop(), None);
        }
        assert_eq!(a.unpaired(), 0);
    }

    #[test]
    fn a_lagging_pose_gets_the_joints_of_its_instant() {
        // Joints q0 = t in ms; the pose shows the arm 6 ms before its stamp.
        let mut a = StreamAligner::new(6.0);
        let mut out = Vec::new();
        for k in 0..100u64 {
            let t = 100_000_000 + k * 4_000_000;
            a.push(m(k, t, t, t as f64 / 1e6));
            while let Some(x) = a.pop() {
                out.push(x);
            }
        }
        // The first two poses come before any joints around their instant.
        assert_eq!(a.unpaired(), 2);
        assert_eq!(out.len(), 98);
        for x in &out {
            let want = (x.sensor_time_ns - 6_000_000) as f64 / 1e6;
            assert!((x.joints.unwrap()[3] - want).abs() < 1e-9, "{x:?}");
        }
    }

    #[test]
    fn a_leading_pose_waits_for_the_joints() {
        // The pose shows the arm 6 ms after its stamp: the joints must catch up first.
        let mut a = StreamAligner::new(-6.0);
        let mut released = Vec::new();
        for k in 0..50u64 {
            let t = 100_000_000 + k * 4_000_000;
            a.push(m(k, t, t, t as f64 / 1e6));
            while let Some(x) = a.pop() {
                released.push((k, x));
            }
        }
        assert_eq!(a.unpaired(), 0);
        // Pose k is released with sample k + 2 (8 ms later, the first joints past its instant).
        for (k, x) in &released {
            assert_eq!(x.seq + 2, *k);
            let want = (x.sensor_time_ns + 6_000_000) as f64 / 1e6;
            assert!((x.joints.unwrap()[0] - want).abs() < 1e-9);
        }
        assert_eq!(released.len(), 48);
    }

    #[test]
    fn a_lead_of_microseconds_is_extrapolated_not_waited_for() {
        let mut a = StreamAligner::new(-0.011);
        let mut n = 0;
        for k in 0..20u64 {
            let t = 100_000_000 + k * 4_000_000;
            a.push(m(k, t, t, t as f64 / 1e6));
            // Released with its own sample, from the second one on (two readings to go by).
            if let Some(x) = a.pop() {
                assert_eq!(x.seq, k);
                let want = (x.sensor_time_ns + 11_000) as f64 / 1e6;
                assert!((x.joints.unwrap()[0] - want).abs() < 1e-9);
                n += 1;
            }
            assert_eq!(a.pop(), None);
        }
        assert_eq!((n, a.unpaired()), (19, 1));
    }

    #[test]
    fn separate_stamps_and_gaps() {
        // Joints stamped 2 ms after the pose; a 60 ms hole in the stream.
        let mut a = StreamAligner::new(0.0);
        let mut n = 0;
        for k in 0..100u64 {
            if (40..55).contains(&k) {
                continue;
            }
            let t = 100_000_000 + k * 4_000_000;
            a.push(m(k, t, t + 2_000_000, (t + 2_000_000) as f64 / 1e6));
            while let Some(x) = a.pop() {
                assert!((x.joints.unwrap()[1] - x.sensor_time_ns as f64 / 1e6).abs() < 1e-9);
                n += 1;
            }
        }
        // The first pose has no joints before it; the one after the hole neither (gap > 50 ms).
        assert_eq!(a.unpaired(), 2, "{n}");
    }
}
