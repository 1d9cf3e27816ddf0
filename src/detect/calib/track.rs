//! A recording's joints as a track in time: the reported angles at their own time stamps, read
//! back at any instant between two of them by linear interpolation, with the velocity of that
//! stretch. Calibration reads the joints at each pose's instant less the stream delay.

use jointwatch_kin::Joints;

/// The longest stretch between two joint readings the track interpolates across, s (longer
/// ones are gaps: a pose whose instant falls in one is left out).
pub(crate) const MAX_GAP_S: f64 = 0.05;

/// Joint readings in time order.
#[derive(Debug, Clone, Default)]
pub struct JointTrack {
    t: Vec<f64>,
    q: Vec<Joints>,
}

impl JointTrack {
    /// From `(time s, angles deg)` pairs; sorted by time, repeated times dropped.
    pub fn new(mut points: Vec<(f64, Joints)>) -> Self {
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        points.dedup_by(|b, a| b.0 <= a.0);
        let (t, q) = points.into_iter().unzip();
        JointTrack { t, q }
    }

    /// Readings held.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The angles (deg) and their velocity (deg/ms) at `t`, or `None` outside the track or in
    /// a gap. `hint` is the index of a reading at or before `t` from the previous call (times
    /// asked in order then cost one step each); it is updated.
    pub fn at(&self, t: f64, hint: &mut usize) -> Option<(Joints, Joints)> {
        let n = self.t.len();
        if n < 2 || !(t >= self.t[0] && t <= self.t[n - 1]) {
            return None;
        }
        let mut k = (*hint).min(n - 2);
        if self.t[k] > t {
            k = self
                .t
                .partition_point(|&x| x <= t)
                .saturating_sub(1)
                .min(n - 2);
        }
        while k + 2 < n && self.t[k + 1] <= t {
            k += 1;
        }
        *hint = k;
        let (t0, t1) = (self.t[k], self.t[k + 1]);
        let dt = t1 - t0;
        if dt > MAX_GAP_S {
            return None;
        }
        let w = (t - t0) / dt;
        let (a, b) = (&self.q[k], &self.q[k + 1]);
        Some((
            std::array::from_fn(|i| a[i] + w * (b[i] - a[i])),
            std::array::from_fn(|i| (b[i] - a[i]) / (dt * 1e3)),
        ))
    }

    /// Range of each joint over the track, deg.
    pub fn ranges(&self) -> Joints {
        std::array::from_fn(|i| {
            let (lo, hi) = self
                .q
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| {
                    (lo.min(q[i]), hi.max(q[i]))
                });
            if hi >= lo { hi - lo } else { 0.0 }
        })
    }

    /// Lowest and highest angle of each joint.
    pub fn bounds(&self) -> [(f64, f64); 6] {
        std::array::from_fn(|i| {
            self.q
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| {
                    (lo.min(q[i]), hi.max(q[i]))
                })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_in_order_and_out_of_order_and_refuses_gaps() {
        let pts: Vec<(f64, Joints)> = (0..100)
            .filter(|k| *k != 50)
            .map(|k| (k as f64 * 0.004, [k as f64 * 0.4; 6]))
            .collect();
        let track = JointTrack::new(pts);
        let mut hint = 0;
        let (q, v) = track.at(0.010, &mut hint).unwrap();
        assert!(
            (q[0] - 1.0).abs() < 1e-12 && (v[3] - 0.1).abs() < 1e-12,
            "{q:?} {v:?}"
        );
        // Backwards from the hint.
        let (q, _) = track.at(0.002, &mut hint).unwrap();
        assert!((q[2] - 0.2).abs() < 1e-12);
        // The missing reading leaves an 8 ms stretch: still interpolated (under MAX_GAP_S).
        assert!(track.at(0.199, &mut hint).is_some());
        assert!(track.at(-0.001, &mut hint).is_none());
        assert!(track.at(0.5, &mut hint).is_none());
        let gappy = JointTrack::new(vec![(0.0, [0.0; 6]), (0.1, [1.0; 6])]);
        assert!(gappy.at(0.05, &mut 0).is_none());
        assert_eq!(track.ranges()[0], 99.0 * 0.4);
    }
}
