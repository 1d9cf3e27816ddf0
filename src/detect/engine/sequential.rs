//! The sequential detector's decision ([`super::Detector::Sequential`]): the sample's
//! projections into the per-joint CUSUMs ([`crate::detect::residual::sequential`]), and a
//! joint named the sample its evidence passes the threshold set for
//! the wanted false-alarm rate at the stream's own rate and beats every other joint's by the
//! isolation margin. Once a fault is raised, the windowed reference says when it clears, and
//! the raised joint is reassigned only when another joint's offset explains the samples since
//! the raise better by the threshold (a generalised likelihood ratio with both sizes fitted).

use crate::detect::class::{Class, JointId};
use crate::detect::residual::Projection;
use crate::detect::residual::sequential::{
    SequentialTest, StreamRate, WRONG_ISOLATION, isolation_margin_nats, threshold_nats,
};

/// The test, the rate its threshold is set at, and the projections since the last raise.
#[derive(Debug, Clone, Copy)]
pub struct SequentialDecision {
    /// The false alarms per eight hours the threshold is set for.
    false_alarms_per_8h: f64,
    test: SequentialTest,
    rate: StreamRate,
    since_raise: Projection,
    /// Whether the current evidence was already reported as a suspicion.
    suspected: bool,
    /// A suspicion not yet taken by [`Self::take_suspicion`].
    pending: Option<Suspicion>,
}

/// Evidence past the threshold that does not yet isolate a joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Suspicion {
    /// The threshold, nats.
    pub threshold_nats: f64,
    /// Each joint's evidence, nats.
    pub nats: [f64; 6],
}

/// The log-likelihood, nats, of an offset on joint `j` of the size that fits `p` best (the
/// sum of a run of samples' projections) against none: `s_j^2 / (2 i_j)`.
#[inline]
fn fitted_nats(p: &Projection, j: usize) -> f64 {
    if p.i[j] > 0.0 {
        p.s[j] * p.s[j] / (2.0 * p.i[j])
    } else {
        0.0
    }
}

impl SequentialDecision {
    /// A decision set for `false_alarms_per_8h` false alarms per eight hours (all joints).
    pub fn new(false_alarms_per_8h: f64) -> Self {
        SequentialDecision {
            false_alarms_per_8h,
            test: SequentialTest::default(),
            rate: StreamRate::default(),
            since_raise: Projection::default(),
            suspected: false,
            pending: None,
        }
    }

    /// Takes a sample's projections at its sensor time. With no fault raised: the joint whose
    /// evidence passed the threshold and the isolation margin, or healthy. With one raised
    /// (`raised`): healthy when the windowed reference (`reference`) says the offset is gone,
    /// another joint when the samples since the raise make the case for it, else the raised
    /// joint.
    #[inline]
    pub fn decide(
        &mut self,
        p: &Projection,
        sensor_time_ns: u64,
        raised: Option<JointId>,
        reference: Option<Class>,
    ) -> Class {
        self.rate.observe(sensor_time_ns);
        if let Some(j) = raised {
            self.test.reset();
            self.suspected = false;
            return self.follow(p, j, reference);
        }
        self.since_raise = Projection::default();
        // Like the window, the test starts once the stream has run a while (its rate known):
        // a stream's first samples (an aligner, a tracker settling) are no evidence.
        if !self.rate.is_known() {
            return Class::Healthy;
        }
        let h = threshold_nats(self.false_alarms_per_8h, self.rate.hz());
        let evidence = self.test.update(p, f64::INFINITY);
        let (joint, nats) = evidence.best();
        // Isolation before raising: the joint must beat the runner-up by the margin, else
        // it stays a suspicion (the parallel joints 2, 3 and 4 look alike for a while).
        if nats > h && nats - evidence.runner_up(joint) > isolation_margin_nats(WRONG_ISOLATION) {
            return JointId::from_index(joint).map_or(Class::Healthy, Class::Joint);
        }
        if nats > h && !self.suspected {
            self.suspected = true;
            self.pending = Some(Suspicion {
                threshold_nats: h,
                nats: evidence.nats,
            });
        } else if nats < 0.5 * h {
            // The evidence has fallen well back: a later one is a new suspicion.
            self.suspected = false;
        }
        Class::Healthy
    }

    /// The suspicion the last decision found, once: evidence past the threshold on joints
    /// the isolation margin does not yet tell apart.
    pub fn take_suspicion(&mut self) -> Option<Suspicion> {
        self.pending.take()
    }

    /// The decision while `raised` is: the reference says when it clears; another joint
    /// replaces it only when its fitted offset explains the samples since the raise better
    /// by the false-alarm threshold (tested every sample, so the margin of one raise is not
    /// enough).
    #[inline]
    fn follow(&mut self, p: &Projection, raised: JointId, reference: Option<Class>) -> Class {
        self.since_raise.add(p);
        if reference == Some(Class::Healthy) {
            return Class::Healthy;
        }
        let h = threshold_nats(self.false_alarms_per_8h, self.rate.hz());
        let held = fitted_nats(&self.since_raise, raised.index());
        let (best, lead) = (0..6)
            .filter(|&k| k != raised.index())
            .map(|k| (k, fitted_nats(&self.since_raise, k) - held))
            .fold((raised.index(), 0.0), |b, c| if c.1 > b.1 { c } else { b });
        if lead > h {
            JointId::from_index(best).map_or(Class::Joint(raised), Class::Joint)
        } else {
            Class::Joint(raised)
        }
    }

    /// Forgets the evidence (not the rate).
    pub fn reset(&mut self) {
        self.test.reset();
        self.since_raise = Projection::default();
        (self.suspected, self.pending) = (false, None);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::residual::sequential::FALSE_ALARMS_PER_8H;

    /// A projection of `delta` deg on `joint` seen through joints whose columns overlap:
    /// `s_k = c_kj * delta` with `c` the Gram matrix of the columns, no noise.
    fn seen(c: &[[f64; 6]; 6], joint: usize, delta: f64) -> Projection {
        let mut p = Projection::default();
        for k in 0..6 {
            p.s[k] = c[k][joint] * delta;
            p.i[k] = c[k][k];
        }
        p
    }

    /// Joints 2 and 3 alike (columns at 0.95 correlation): a fault raised on joint 3 while
    /// the samples say joint 2 is reassigned to 2, and one raised on the right joint stays.
    #[test]
    fn a_raised_joint_is_reassigned_only_when_another_explains_the_samples_better() {
        let mut c = [[0.0; 6]; 6];
        for (k, row) in c.iter_mut().enumerate() {
            row[k] = 100.0;
        }
        (c[1][2], c[2][1]) = (95.0, 95.0);
        let two = JointId::new(2).unwrap();
        let three = JointId::new(3).unwrap();
        let fault = seen(&c, 1, 0.1);
        let mut d = SequentialDecision::new(FALSE_ALARMS_PER_8H);
        let stays = (0..2000).all(|_| {
            d.decide(&fault, 0, Some(two), Some(Class::Joint(three))) == Class::Joint(two)
        });
        assert!(stays, "the right joint was reassigned");
        let mut d = SequentialDecision::new(FALSE_ALARMS_PER_8H);
        let moved = (1..=2000).find(|_| {
            d.decide(&fault, 0, Some(three), Some(Class::Joint(three))) != Class::Joint(three)
        });
        let n = moved.expect("never reassigned");
        assert_eq!(
            d.decide(&fault, 0, Some(three), None),
            Class::Joint(two),
            "reassigned to the joint the samples say"
        );
        // The lead grows by (1 - 0.95^2) * 100 * 0.1^2 / 2 = 0.049 nats a sample.
        assert!(
            n > 100,
            "reassigned after {n} samples, before the threshold"
        );
        assert_eq!(
            d.decide(&fault, 0, Some(three), Some(Class::Healthy)),
            Class::Healthy
        );
    }

    /// Joints 2 and 3 nearly alike (0.995): the evidence passes the threshold on both before
    /// the margin tells them apart, so a suspicion is reported once, with both joints'
    /// evidence, and the right joint is raised later.
    #[test]
    fn evidence_that_does_not_isolate_a_joint_is_a_suspicion_first() {
        let mut c = [[0.0; 6]; 6];
        for (k, row) in c.iter_mut().enumerate() {
            row[k] = 100.0;
        }
        (c[1][2], c[2][1]) = (99.5, 99.5);
        let fault = seen(&c, 1, 0.1);
        let mut d = SequentialDecision::new(FALSE_ALARMS_PER_8H);
        // 250 Hz stamps, the rate learnt first on healthy samples.
        let mut t = 0;
        for _ in 0..60 {
            t += 4_000_000;
            assert_eq!(
                d.decide(&Projection::default(), t, None, None),
                Class::Healthy
            );
        }
        let (mut suspicions, mut raised) = (Vec::new(), None);
        for n in 0..5000 {
            t += 4_000_000;
            let class = d.decide(&fault, t, None, None);
            suspicions.extend(d.take_suspicion().map(|s| (n, s)));
            if class != Class::Healthy {
                raised = Some((n, class));
                break;
            }
        }
        let (at, class) = raised.expect("never raised");
        assert_eq!(class, Class::Joint(JointId::new(2).unwrap()));
        assert_eq!(suspicions.len(), 1, "{suspicions:?}");
        let (when, s) = suspicions[0];
        assert!(when < at, "suspected at {when}, raised at {at}");
        assert!(
            s.nats[1] > s.threshold_nats && s.nats[2] > s.threshold_nats,
            "{s:?}"
        );
    }
}
