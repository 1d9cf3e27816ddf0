//! A raised fault that keeps growing: the raised joint's offset fitted on its own over the
//! last [`WINDOW_S`] of samples, beside the same fit over the first [`WINDOW_S`] after the
//! raise. A joint raised below the drift warning level whose recent offset has moved past
//! that level with confidence, at least [`MIN_GROWTH_OF_WARN`] of it beyond what it was after
//! the raise and in its direction, is drifting: one `Drift` event per raise. (A fault raised
//! above the level is a fault of that size, not a drift.)
//!
//! The sequential test raises an offset it can isolate at about 0.01 deg, below the warning
//! level, whether it came as a step or creeps; at that size a step and a ramp cannot be told
//! apart by the offset before the onset, which a healthy commissioned cell's estimate wanders
//! through by 0.003-0.005 deg (`docs/detection.md`, "Every joint's health"). What tells them
//! apart is that a creeping offset goes on growing after its raise; a step stays where it
//! was. The fit is the one-joint fit the sequential test makes (`s_j / i_j` over the window,
//! standard error `1 / sqrt(i_j)`), kept as one-second block sums: fixed size, no allocation.

use crate::class::JointId;
use crate::residual::Projection;
use jointwatch_util::ring::Ring;

use super::health::{DRIFT_SIGMAS, Drift};

/// Blocks of a window (each one second of sensor time).
const BLOCKS: usize = 10;

/// How far past its offset after the raise the recent one must have grown, as a share of the
/// warning level (0.005 deg at the default 0.02): more than a healthy cell's estimate wanders.
pub(crate) const MIN_GROWTH_OF_WARN: f64 = 0.25;

/// One joint's fit sums over a stretch of samples.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Sums {
    s: f64,
    i: f64,
}

impl Sums {
    fn add(&mut self, o: Sums) {
        self.s += o.s;
        self.i += o.i;
    }

    /// The fitted offset and its standard error, deg (`None` without information).
    fn fit(&self) -> Option<(f64, f64)> {
        (self.i > 0.0).then(|| (self.s / self.i, self.i.sqrt().recip()))
    }
}

/// The raised joint's offset followed since its raise.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct RaisedDrift {
    joint: Option<JointId>,
    block: Sums,
    block_end_ns: u64,
    /// The last [`BLOCKS`] blocks.
    blocks: Ring<Sums, BLOCKS>,
    /// The first window after the raise, once complete.
    after_raise: Option<Sums>,
    reported: bool,
    pending: Option<Drift>,
}

impl RaisedDrift {
    /// Follows `joint`, raised (or reassigned to) at `sensor_time_ns`.
    pub fn start(&mut self, joint: JointId, sensor_time_ns: u64) {
        *self = RaisedDrift {
            joint: Some(joint),
            block_end_ns: sensor_time_ns + 1_000_000_000,
            ..RaisedDrift::default()
        };
    }

    /// Stops following (the fault cleared, or a new producer).
    pub fn stop(&mut self) {
        *self = RaisedDrift::default();
    }

    /// Takes a sample's projections at its sensor time; `warn_deg` is the drift warning level.
    #[inline]
    pub fn take(&mut self, p: &Projection, sensor_time_ns: u64, warn_deg: f64) {
        let Some(joint) = self.joint else { return };
        let j = joint.index();
        self.block.add(Sums {
            s: p.s[j],
            i: p.i[j],
        });
        if sensor_time_ns >= self.block_end_ns {
            self.block_end_ns = sensor_time_ns + 1_000_000_000;
            self.close_block(joint, warn_deg);
        }
    }

    #[cold]
    fn close_block(&mut self, joint: JointId, warn_deg: f64) {
        self.blocks.push(std::mem::take(&mut self.block));
        if !self.blocks.is_full() {
            return;
        }
        let mut recent = Sums::default();
        self.blocks.iter().for_each(|b| recent.add(*b));
        let Some(after) = self.after_raise else {
            self.after_raise = Some(recent);
            return;
        };
        if self.reported {
            return;
        }
        let (Some((then, _)), Some((now, se))) = (after.fit(), recent.fit()) else {
            return;
        };
        let grown = (now - then) * then.signum();
        if then.abs() < warn_deg
            && now.abs() - DRIFT_SIGMAS * se > warn_deg
            && now.signum() == then.signum()
            && grown > MIN_GROWTH_OF_WARN * warn_deg
        {
            self.reported = true;
            self.pending = Some(Drift {
                joint,
                offset_deg: now,
            });
        }
    }

    /// The drift found, once.
    pub(crate) fn take_drift(&mut self) -> Option<Drift> {
        self.pending.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// Runs `secs` of 250 Hz samples on joint 3, offset `truth(t)` deg, information 800 deg^-2
    /// a sample (0.035 deg of noise a sample); the drift events and when.
    fn run(secs: f64, truth: impl Fn(f64) -> f64) -> Vec<(f64, Drift)> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut d = RaisedDrift::default();
        let joint = JointId::new(3).unwrap();
        d.start(joint, 0);
        let info = 800.0;
        let mut out = Vec::new();
        for k in 0..(secs * 250.0) as u64 {
            let t = k as f64 / 250.0;
            let n: f64 = StandardNormal.sample(&mut rng);
            let mut p = Projection::default();
            p.i[2] = info;
            p.s[2] = info * truth(t) + info.sqrt() * n;
            d.take(&p, k * 4_000_000, 0.02);
            if let Some(e) = d.take_drift() {
                out.push((t, e));
            }
        }
        out
    }

    /// A ramp raised at 0.01 deg (0.05 deg over 10 min) is a drift once past the warning level,
    /// once; a step of the same size, or of twice the level, is not.
    #[test]
    fn a_raised_offset_that_grows_past_the_level_is_a_drift_and_a_step_is_not() {
        let rate = 0.05 / 600.0;
        let drifts = run(300.0, |t| 0.01 + rate * t);
        assert_eq!(drifts.len(), 1, "{drifts:?}");
        let (t, d) = drifts[0];
        assert_eq!(d.joint, JointId::new(3).unwrap());
        let true_then = 0.01 + rate * t;
        assert!(
            true_then > 0.02 && true_then < 0.03,
            "at {t:.0} s, {true_then:.4} deg"
        );
        assert!(run(300.0, |_| 0.01).is_empty());
        assert!(run(300.0, |_| -0.04).is_empty());
        // Raised past the level, it is a fault of that size, grow as it may.
        assert!(run(300.0, |t| if t < 100.0 { 0.04 } else { 0.05 }).is_empty());
        assert_eq!(run(300.0, |t| if t < 100.0 { 0.01 } else { 0.03 }).len(), 1);
        // Growing towards zero is not a drift.
        assert!(run(300.0, |t| -0.04 + rate * t).is_empty());
    }
}
