//! The controller's recent joints (with its torques, temperatures and payload), on
//! CLOCK_MONOTONIC, read at any instant they bracket: linear interpolation between the two
//! readings around it (the payload is the earlier reading's). A fixed ring of
//! [`JOINT_HISTORY`] readings (128 ms at 500 Hz), no allocation. An instant past the newest
//! reading is `Paired::NotYet` (the pose waits for the next package), one before the
//! oldest or across a gap longer than `MAX_GAP_NS` cannot be paired.

use jointwatch_feed::ControllerSignals;
use jointwatch_util::ring::Ring;

/// Readings kept.
pub const JOINT_HISTORY: usize = 64;
/// The longest stretch between two readings interpolated across, ns (more than six missed
/// packages at 125 Hz).
pub(crate) const MAX_GAP_NS: u64 = 50_000_000;

/// One reading: instant, joints (deg, UR convention), whether the arm was running, the
/// controller's signals.
#[derive(Debug, Clone, Copy, Default)]
struct Reading {
    t_ns: u64,
    q_deg: [f64; 6],
    running: bool,
    signals: ControllerSignals,
}

/// What the joints are at an instant. Returned by value on the producer's hot path: boxing the
/// large variant would allocate per pose.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub(crate) enum Paired {
    /// The joints there, whether the arm was running on both sides, and the controller's
    /// signals there (a group only where both readings have it).
    Joints([f64; 6], bool, ControllerSignals),
    /// Newer than the newest reading.
    NotYet,
    /// Older than the oldest reading, or in a gap.
    Unpairable,
}

/// The ring of readings.
#[derive(Debug, Clone, Default)]
pub(crate) struct JointHistory {
    ring: Ring<Reading, JOINT_HISTORY>,
    out_of_order: u64,
}

impl JointHistory {
    /// Adds a reading; one not newer than the newest is counted and dropped.
    pub fn push(&mut self, t_ns: u64, q_deg: [f64; 6], running: bool, signals: ControllerSignals) {
        if self.newest_ns().is_some_and(|n| t_ns <= n) {
            self.out_of_order += 1;
            return;
        }
        self.ring.push(Reading {
            t_ns,
            q_deg,
            running,
            signals,
        });
    }

    /// Forgets every reading (the controller reconnected: its clock may have restarted).
    pub fn clear(&mut self) {
        self.ring.clear();
    }

    /// The newest reading's instant.
    pub(crate) fn newest_ns(&self) -> Option<u64> {
        self.ring.newest().map(|r| r.t_ns)
    }

    /// The joints at `t_ns`.
    pub fn at(&self, t_ns: u64) -> Paired {
        let Some(newest) = self.newest_ns() else {
            return Paired::NotYet;
        };
        if t_ns > newest {
            return Paired::NotYet;
        }
        // Newest first: the instant asked for is nearly always among the last few.
        for k in 0..self.ring.len() {
            let Some(a) = self.ring.back(k) else { break };
            if a.t_ns == t_ns {
                return Paired::Joints(a.q_deg, a.running, a.signals);
            }
            if a.t_ns < t_ns {
                // k > 0 here: the newest is at or after t_ns.
                let Some(b) = k.checked_sub(1).and_then(|n| self.ring.back(n)) else {
                    break;
                };
                if b.t_ns - a.t_ns > MAX_GAP_NS {
                    return Paired::Unpairable;
                }
                let w = (t_ns - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64;
                let lerp = |x: &[f64; 6], y: &[f64; 6]| -> [f64; 6] {
                    std::array::from_fn(|j| x[j] + w * (y[j] - x[j]))
                };
                let both = |x: Option<[f64; 6]>, y: Option<[f64; 6]>| Some(lerp(&x?, &y?));
                let signals = ControllerSignals {
                    torques_nm: both(a.signals.torques_nm, b.signals.torques_nm),
                    temperatures_c: both(a.signals.temperatures_c, b.signals.temperatures_c),
                    payload: a.signals.payload,
                };
                return Paired::Joints(lerp(&a.q_deg, &b.q_deg), a.running && b.running, signals);
            }
        }
        Paired::Unpairable
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joints_are_interpolated_between_the_readings_around_an_instant() {
        let mut h = JointHistory::default();
        for k in 0..100u64 {
            let signals = ControllerSignals {
                torques_nm: Some([2.0 * k as f64; 6]),
                ..ControllerSignals::NONE
            };
            h.push(1_000_000 + k * 2_000_000, [k as f64; 6], k != 90, signals);
        }
        // 64 kept: readings 36..99.
        let torques = |t: f64| ControllerSignals {
            torques_nm: Some([t; 6]),
            ..ControllerSignals::NONE
        };
        assert_eq!(
            h.at(1_000_000 + 50 * 2_000_000 + 500_000),
            Paired::Joints([50.25; 6], true, torques(100.5))
        );
        assert_eq!(
            h.at(1_000_000 + 99 * 2_000_000),
            Paired::Joints([99.0; 6], true, torques(198.0))
        );
        assert_eq!(h.at(1_000_000 + 99 * 2_000_000 + 1), Paired::NotYet);
        assert_eq!(h.at(1_000_000 + 10 * 2_000_000), Paired::Unpairable);
        // Not running on one side: not running.
        assert!(matches!(
            h.at(1_000_000 + 90 * 2_000_000 + 1),
            Paired::Joints(_, false, _)
        ));
        h.push(5, [0.0; 6], true, ControllerSignals::NONE);
        assert_eq!(h.out_of_order, 1);
        // A gap of 60 ms is not bridged.
        let mut g = JointHistory::default();
        g.push(0, [0.0; 6], true, ControllerSignals::NONE);
        g.push(60_000_000, [1.0; 6], true, ControllerSignals::NONE);
        assert_eq!(g.at(30_000_000), Paired::Unpairable);
    }
}
