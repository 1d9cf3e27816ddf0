//! A controller's recent joint readings on one clock, read at any instant they bracket: the
//! one place a pose is paired with its joints. The live producer keeps the controller's own
//! readings (with its torques, temperatures and payload) and reads them at each pose's
//! mid-exposure instant; the daemon keeps the joints its samples carried and reads them at
//! each pose's instant less the commissioned stream delay.
//!
//! Between the two readings around an instant the joints (and torques, temperatures) are
//! interpolated linearly; the payload is the earlier reading's. An instant past the newest
//! reading is [`JointsAt::NotYet`] (the pose waits for the next package), unless the caller
//! allows a small lead, which is extrapolated from the last two; one before the oldest or
//! across a gap longer than [`MAX_GAP_NS`] is [`JointsAt::Unpairable`]. A fixed ring of
//! [`JOINT_HISTORY`] readings, no allocation.

use jointwatch_util::ring::Ring;

use crate::ControllerSignals;

/// Readings kept: 64 cover 128 ms at 500 Hz, 256 ms at 250 Hz.
pub const JOINT_HISTORY: usize = 64;
/// The longest stretch between two readings interpolated across, ns (more than six missed
/// packages at 125 Hz).
pub const MAX_GAP_NS: u64 = 50_000_000;

/// One reading: its instant, the joints (deg, UR convention), whether the arm was running,
/// the controller's signals.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointReading {
    /// Its instant, ns.
    pub t_ns: u64,
    pub q_deg: [f64; 6],
    pub running: bool,
    pub signals: ControllerSignals,
}

/// What the joints are at an instant. Returned by value on the hot paths: boxing the large
/// variant would allocate per pose.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum JointsAt {
    /// The joints there (stamped with the instant asked for): running only where both
    /// readings around it were, a signal group only where both have it.
    Joints(JointReading),
    /// Newer than the newest reading (beyond the lead allowed).
    NotYet,
    /// Older than the oldest reading, or in a gap.
    Unpairable,
}

/// The ring of readings.
#[derive(Debug, Clone, Default)]
pub struct JointTrack {
    ring: Ring<JointReading, JOINT_HISTORY>,
}

impl JointTrack {
    /// Adds a reading; one not newer than the newest is dropped (false).
    #[inline]
    pub fn push(&mut self, r: JointReading) -> bool {
        if self.newest_ns().is_some_and(|n| r.t_ns <= n) {
            return false;
        }
        self.ring.push(r);
        true
    }

    /// Forgets every reading (a reconnected controller, a restarted producer: its clock may
    /// have started again).
    pub fn clear(&mut self) {
        self.ring.clear();
    }

    /// The newest reading's instant.
    pub fn newest_ns(&self) -> Option<u64> {
        self.ring.newest().map(|r| r.t_ns)
    }

    /// The joints at `t_ns`; up to `lead_ns` past the newest reading they are extrapolated
    /// from the last two.
    #[inline]
    pub fn at(&self, t_ns: u64, lead_ns: u64) -> JointsAt {
        let Some(&newest) = self.ring.newest() else {
            return JointsAt::NotYet;
        };
        if t_ns == newest.t_ns {
            return JointsAt::Joints(newest);
        }
        if t_ns > newest.t_ns {
            if t_ns > newest.t_ns.saturating_add(lead_ns) {
                return JointsAt::NotYet;
            }
            return match self.ring.back(1) {
                Some(earlier) => between(earlier, &newest, t_ns),
                None => JointsAt::Unpairable,
            };
        }
        // Newest first: the instant asked for is nearly always among the last few.
        let mut later = newest;
        for k in 1..self.ring.len() {
            let Some(r) = self.ring.back(k) else { break };
            if r.t_ns <= t_ns {
                return between(r, &later, t_ns);
            }
            later = *r;
        }
        JointsAt::Unpairable
    }
}

/// The joints at `t_ns` on the line through readings `a` (earlier) and `b`.
#[inline]
fn between(a: &JointReading, b: &JointReading, t_ns: u64) -> JointsAt {
    if a.t_ns == t_ns {
        return JointsAt::Joints(*a);
    }
    let span = b.t_ns - a.t_ns;
    if span > MAX_GAP_NS {
        return JointsAt::Unpairable;
    }
    let w = (t_ns - a.t_ns) as f64 / span as f64;
    let lerp = |x: &[f64; 6], y: &[f64; 6]| -> [f64; 6] {
        std::array::from_fn(|j| x[j] + w * (y[j] - x[j]))
    };
    let both = |x: Option<[f64; 6]>, y: Option<[f64; 6]>| Some(lerp(&x?, &y?));
    JointsAt::Joints(JointReading {
        t_ns,
        q_deg: lerp(&a.q_deg, &b.q_deg),
        running: a.running && b.running,
        signals: ControllerSignals {
            torques_nm: both(a.signals.torques_nm, b.signals.torques_nm),
            temperatures_c: both(a.signals.temperatures_c, b.signals.temperatures_c),
            payload: a.signals.payload,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(t_ns: u64, q: f64, running: bool, torque: f64) -> JointReading {
        JointReading {
            t_ns,
            q_deg: [q; 6],
            running,
            signals: ControllerSignals {
                torques_nm: Some([torque; 6]),
                ..ControllerSignals::NONE
            },
        }
    }

    fn joints(j: JointsAt) -> ([f64; 6], bool, Option<[f64; 6]>) {
        match j {
            JointsAt::Joints(r) => (r.q_deg, r.running, r.signals.torques_nm),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn joints_are_interpolated_between_the_readings_around_an_instant() {
        let mut h = JointTrack::default();
        for k in 0..100u64 {
            assert!(h.push(reading(
                1_000_000 + k * 2_000_000,
                k as f64,
                k != 90,
                2.0 * k as f64
            )));
        }
        // 64 kept: readings 36..99.
        let at = |t| joints(h.at(t, 0));
        assert_eq!(
            at(1_000_000 + 50 * 2_000_000 + 500_000),
            ([50.25; 6], true, Some([100.5; 6]))
        );
        assert_eq!(
            at(1_000_000 + 99 * 2_000_000),
            ([99.0; 6], true, Some([198.0; 6]))
        );
        assert_eq!(
            at(1_000_000 + 40 * 2_000_000),
            ([40.0; 6], true, Some([80.0; 6]))
        );
        assert_eq!(h.at(1_000_000 + 99 * 2_000_000 + 1, 0), JointsAt::NotYet);
        assert_eq!(h.at(1_000_000 + 10 * 2_000_000, 0), JointsAt::Unpairable);
        // Not running on one side: not running.
        assert!(!at(1_000_000 + 90 * 2_000_000 + 1).1);
        assert!(!h.push(reading(5, 0.0, true, 0.0)), "older than the newest");
        // A gap of 60 ms is not bridged.
        let mut g = JointTrack::default();
        g.push(reading(0, 0.0, true, 0.0));
        g.push(reading(60_000_000, 1.0, true, 0.0));
        assert_eq!(g.at(30_000_000, 0), JointsAt::Unpairable);
    }

    #[test]
    fn a_small_lead_is_extrapolated_from_the_last_two() {
        let mut h = JointTrack::default();
        h.push(reading(10_000_000, 10.0, true, 0.0));
        assert_eq!(
            h.at(10_000_100, 500_000),
            JointsAt::Unpairable,
            "one reading"
        );
        h.push(reading(14_000_000, 14.0, true, 0.0));
        let (q, ..) = joints(h.at(14_011_000, 500_000));
        assert!((q[0] - 14.011).abs() < 1e-9, "{q:?}");
        assert_eq!(h.at(14_600_000, 500_000), JointsAt::NotYet);
        // The instant asked for is the one stamped.
        assert!(matches!(h.at(12_000_000, 0), JointsAt::Joints(r) if r.t_ns == 12_000_000));
    }
}
