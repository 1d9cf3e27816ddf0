//! A second joint off beside the raised one (after a collision, two joints at once): while a
//! fault is raised, the samples since the raise are fitted with the raised joint's offset
//! alone and with it and each other joint's together. A joint whose offset, fitted beside the
//! raised one, explains the samples better by the threshold, better than every other
//! candidate by the isolation margin, and is past the drift warning level by
//! [`DRIFT_SIGMAS`] standard errors, is named: one `Drift` event (the joint is off; the
//! raised fault stays the raised one). At most one second joint per raise. From then on
//! neither replaces the other (the raised joint's own fit, into which the other offset leaks,
//! cannot say which), and the two offsets, fitted on the samples since the raise, are taken
//! from each sample: the sequential test on what is left passing the threshold means the
//! two-joint state has changed (an offset gone, or a third come), and the fault clears; a
//! joint still off is raised again by the sequential test.
//!
//! It takes the samples the joint health takes ([`super::nuisance::TAKE_EVERY`]), in the
//! projector's whitened coordinates, undecayed since the raise: `A = sum (U J)^T (U J)`,
//! `g = sum (U J)^T (U r)`. The log-likelihood of offsets `x` on a set of joints against
//! none is `g_S^T A_SS^-1 g_S / 2`; the gain of joint `k` beside the raised `j` is that of
//! `{j, k}` less that of `{j}` (a 2 x 2 solve per candidate). Fixed size, no allocation.

use crate::detect::class::JointId;
use crate::detect::residual::Projection;
use crate::detect::residual::projector::{Whitened, dot};
use crate::detect::residual::sequential::SequentialTest;

use super::health::{DRIFT_SIGMAS, Drift, add_normal_equations};

/// The raised joint's samples since its raise, and what has been named beside it.
#[derive(Debug, Clone, Copy, Default)]
pub struct SecondJoint {
    /// The raised joint (0-based) with the threshold and margin (nats) and the warning level
    /// (deg) it was raised under; `None` while nothing is raised.
    raised: Option<Raised>,
    a: [[f64; 6]; 6],
    g: [f64; 6],
    pending: Option<Drift>,
}

#[derive(Debug, Clone, Copy)]
struct Raised {
    joint: usize,
    threshold_nats: f64,
    margin_nats: f64,
    warn_deg: f64,
    /// Once named: the second joint, the two offsets (deg) and whether they still hold.
    named: Option<Named>,
}

#[derive(Debug, Clone, Copy)]
struct Named {
    joint: usize,
    offsets: [f64; 2],
    /// The sequential test on what the two offsets leave of each sample.
    change: SequentialTest,
    changed: bool,
}

/// A candidate beside the raised joint: its gain, nats, offset and standard error, deg.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    joint: usize,
    gain: f64,
    offset: f64,
    se: f64,
    /// The raised joint's offset fitted beside it, deg.
    raised_offset: f64,
}

impl SecondJoint {
    /// Follows a fault raised on `joint`: a second joint must gain `threshold_nats`, beat the
    /// other candidates by `margin_nats` and be past `warn_deg`.
    pub fn start(&mut self, joint: JointId, threshold_nats: f64, margin_nats: f64, warn_deg: f64) {
        *self = SecondJoint {
            raised: Some(Raised {
                joint: joint.index(),
                threshold_nats,
                margin_nats,
                warn_deg,
                named: None,
            }),
            ..SecondJoint::default()
        };
    }

    /// The raised fault moved to `joint`: the samples since the raise stay.
    pub fn reassign(&mut self, joint: JointId) {
        if let Some(r) = self.raised.as_mut() {
            r.joint = joint.index();
        }
    }

    /// Stops (the fault cleared, or a new producer).
    pub fn stop(&mut self) {
        *self = SecondJoint::default();
    }

    /// Takes one whitened sample (nothing while no fault is raised; once a second joint is
    /// named, the evidence that the two offsets have gone).
    #[inline]
    pub fn take(&mut self, w: &Whitened) {
        let Some(r) = self.raised else {
            return;
        };
        add_normal_equations(&mut self.a, &mut self.g, w);
        match r.named {
            Some(n) => self.follow(r, n, w),
            None => self.name(r),
        }
    }

    /// The two offsets fitted on the samples since the raise; the sequential test runs on what
    /// they leave of each sample, and passing the threshold means the two-joint state has
    /// changed. (The fit follows a change only as one sample among all those since the raise,
    /// so what it leaves of a changed state grows the test's evidence.)
    fn follow(&mut self, r: Raised, mut n: Named, w: &Whitened) {
        if let Some(c) = self.beside(r.joint, n.joint) {
            n.offsets = [c.raised_offset, c.offset];
        }
        if !n.changed {
            let (cols, x) = ([&w.joints[r.joint], &w.joints[n.joint]], n.offsets);
            let left: [f64; 6] =
                std::array::from_fn(|i| w.residual[i] - x[0] * cols[0][i] - x[1] * cols[1][i]);
            let p = Projection {
                s: std::array::from_fn(|m| dot(&w.joints[m], &left)),
                i: std::array::from_fn(|m| dot(&w.joints[m], &w.joints[m])),
                ..Projection::default()
            };
            n.changed = n.change.update(&p, f64::INFINITY).best().1 > r.threshold_nats;
        }
        self.raised = Some(Raised {
            named: Some(n),
            ..r
        });
    }

    /// Names the best candidate if the samples make its case.
    fn name(&mut self, r: Raised) {
        let (mut best, mut runner_up) = (None::<Candidate>, 0.0f64);
        for k in (0..6).filter(|&k| k != r.joint) {
            let Some(c) = self.beside(r.joint, k) else {
                continue;
            };
            match best {
                Some(b) if c.gain <= b.gain => runner_up = runner_up.max(c.gain),
                _ => {
                    runner_up = runner_up.max(best.map_or(0.0, |b| b.gain));
                    best = Some(c);
                }
            }
        }
        let Some(b) = best else { return };
        if b.gain > r.threshold_nats
            && b.gain - runner_up > r.margin_nats
            && b.offset.abs() - DRIFT_SIGMAS * b.se > r.warn_deg
        {
            let named = Named {
                joint: b.joint,
                offsets: [b.raised_offset, b.offset],
                change: SequentialTest::default(),
                changed: false,
            };
            self.raised = Some(Raised {
                named: Some(named),
                ..r
            });
            self.pending = JointId::from_index(b.joint).map(|joint| Drift {
                joint,
                offset_deg: b.offset,
            });
        }
    }

    /// Joint `k` fitted beside `j` on the samples since the raise.
    fn beside(&self, j: usize, k: usize) -> Option<Candidate> {
        let (ajj, akk, ajk) = (self.a[j][j], self.a[k][k], self.a[j.min(k)][j.max(k)]);
        let (gj, gk) = (self.g[j], self.g[k]);
        let det = ajj * akk - ajk * ajk;
        if ajj <= 0.0 || det <= 1e-12 * ajj * akk {
            return None;
        }
        let xj = (akk * gj - ajk * gk) / det;
        let xk = (ajj * gk - ajk * gj) / det;
        let gain = 0.5 * (xj * gj + xk * gk) - 0.5 * gj * gj / ajj;
        Some(Candidate {
            joint: k,
            gain,
            offset: xk,
            se: (ajj / det).sqrt(),
            raised_offset: xj,
        })
    }

    /// Whether a second joint has been named beside the raised one, and if so whether the
    /// two-joint state has since changed (an offset gone, or another come).
    pub fn named(&self) -> Option<bool> {
        self.raised?.named.map(|n| n.changed)
    }

    /// The second joint named, once.
    pub fn take_drift(&mut self) -> Option<Drift> {
        self.pending.take()
    }
}

#[cfg(test)]
mod tests {
    use super::super::health::tests::sample;
    use super::*;
    use rand::SeedableRng;

    fn run(truth: [f64; 6], raised: u8, samples: usize) -> Vec<(usize, Drift)> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(41);
        let mut s = SecondJoint::default();
        s.start(JointId::new(raised).unwrap(), 20.0, 8.5, 0.02);
        let mut out = Vec::new();
        for k in 0..samples {
            s.take(&sample(&mut rng, &truth));
            if let Some(d) = s.take_drift() {
                out.push((k, d));
            }
        }
        out
    }

    /// With two joints off, the one beside the raised joint is named, once, with its offset;
    /// with one, nothing is; nor is a second joint below the warning level.
    #[test]
    fn the_second_of_two_joints_off_is_named_and_a_single_offset_names_none() {
        let named = run([0.0, 0.25, -0.25, 0.0, 0.0, 0.0], 2, 400);
        assert_eq!(named.len(), 1, "{named:?}");
        let (k, d) = named[0];
        assert_eq!(d.joint, JointId::new(3).unwrap());
        assert!((d.offset_deg + 0.25).abs() < 0.02, "{d:?}");
        assert!(k < 50, "named after {k} samples");
        assert!(run([0.0, 0.25, 0.0, 0.0, 0.0, 0.0], 2, 4000).is_empty());
        assert!(run([0.0, 0.25, 0.0, 0.0, 0.01, 0.0], 2, 4000).is_empty());
        let mut s = SecondJoint::default();
        s.take(&sample(
            &mut rand::rngs::StdRng::seed_from_u64(1),
            &[0.3; 6],
        ));
        assert_eq!(s.take_drift(), None, "nothing raised");
    }

    /// Once named, the two offsets hold while both are off, and the state has changed soon
    /// after one of them goes (the fault moved to one joint) or both do.
    #[test]
    fn two_offsets_hold_until_one_of_them_goes() {
        for after in [
            [0.0, 0.25, 0.0, 0.0, 0.0, 0.0],
            [0.0; 6],
            [0.0, 0.0, -0.25, 0.0, 0.0, 0.0],
        ] {
            let mut rng = rand::rngs::StdRng::seed_from_u64(43);
            let mut s = SecondJoint::default();
            s.start(JointId::new(2).unwrap(), 20.0, 8.5, 0.02);
            let both = [0.0, 0.25, -0.25, 0.0, 0.0, 0.0];
            for _ in 0..100 {
                s.take(&sample(&mut rng, &both));
            }
            assert_eq!(s.named(), Some(false));
            for _ in 0..4000 {
                s.take(&sample(&mut rng, &both));
                assert_eq!(s.named(), Some(false), "both still off");
            }
            let gone = (0..2000).find(|_| {
                s.take(&sample(&mut rng, &after));
                s.named() == Some(true)
            });
            assert!(gone.is_some_and(|k| k < 10), "{after:?}: {gone:?}");
        }
    }
}
