//! The sequential detector's decision ([`super::Detector::Sequential`]): the sample's
//! projections into the per-joint CUSUMs ([`crate::detect::residual::sequential`]), and a
//! joint named the sample its evidence passes the threshold set for the wanted false-alarm
//! rate at the stream's own rate, once its offset, its size fitted on the samples since the
//! onset, explains them better than every other joint's by the isolation margin (until then
//! a suspicion). A raised fault clears when the CUSUM of "no offset" against the offset
//! fitted at the raise passes the threshold, and it is reassigned only when another joint's
//! offset explains the samples since the raise better by the threshold (a generalised
//! likelihood ratio with both sizes fitted). No debounce: the statistics carry the evidence.

use crate::detect::class::{Class, JointId};
use crate::detect::residual::Projection;
use crate::detect::residual::sequential::{
    History, SequentialTest, StreamRate, WRONG_ISOLATION, fitted_nats, isolation_margin_nats,
    threshold_nats,
};
use crate::detect::residual::wander::{Wander, WanderMeasure};

/// The test, the rate its threshold is set at, the recent projections it fits sizes on, and
/// what it follows of a raised fault.
#[derive(Debug, Clone)]
pub struct SequentialDecision {
    /// The false alarms per eight hours the threshold is set for.
    false_alarms_per_8h: f64,
    test: SequentialTest,
    /// Samples the test has taken since it was last reset (the newest of the history).
    taken: usize,
    rate: StreamRate,
    history: History,
    /// How far the healthy cell's joint fits wander: the smallest sizes the test may take.
    wander: Wander,
    /// While raised: the projections since the raise, the offset fitted at the raise (deg)
    /// and the evidence that it has gone (nats).
    since_raise: Projection,
    raised_deg: f64,
    gone_nats: f64,
    /// While raised: a second joint is named beside the raised one, so the raised fault is
    /// no longer moved to another joint (both are off; one joint's fit cannot say which)
    /// and clears when the two-joint test says both have gone: `Some(gone)`.
    held: Option<bool>,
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

impl SequentialDecision {
    /// A decision set for `false_alarms_per_8h` false alarms per eight hours (all joints).
    pub fn new(false_alarms_per_8h: f64) -> Self {
        SequentialDecision {
            false_alarms_per_8h,
            test: SequentialTest::default(),
            taken: 0,
            rate: StreamRate::default(),
            history: History::default(),
            wander: Wander::new(None),
            since_raise: Projection::default(),
            raised_deg: 0.0,
            gone_nats: 0.0,
            held: None,
            suspected: false,
            pending: None,
        }
    }

    /// Takes a sample's projections at its sensor time. With no fault raised: the joint whose
    /// evidence passed the threshold and, its size fitted on the samples since its onset,
    /// explains them better than every other joint by the isolation margin; else healthy.
    /// With one raised (`raised`): healthy once the evidence that its offset has gone passes
    /// the threshold, another joint when the samples since the raise make the case for it,
    /// else the raised joint.
    // Always inlined, as is the test's update: the engine's AVX2 copy of its step then runs
    // them in wide registers (out of line they ran in the baseline copy, 1.9x the window's
    // step instead of 1.4x).
    #[inline(always)]
    pub fn decide(
        &mut self,
        p: &Projection,
        sensor_time_ns: u64,
        raised: Option<JointId>,
    ) -> Class {
        self.decide_naming(p, sensor_time_ns, raised, |_, isolated, _| Some(isolated))
    }

    /// [`Self::decide`], with the joint to raise named by `name` once the evidence has passed
    /// the threshold and isolated a joint: it is given the sum of the projections since the
    /// onset, the isolated joint and the threshold, nats, and names the joint to raise (the
    /// network the design names as the decision-maker: [`super::Detector::NetworkSequential`]) or none
    /// (a suspicion, as when nothing is isolated).
    #[inline(always)]
    pub fn decide_naming<N: FnOnce(&Projection, JointId, f64) -> Option<JointId>>(
        &mut self,
        p: &Projection,
        sensor_time_ns: u64,
        raised: Option<JointId>,
        name: N,
    ) -> Class {
        self.rate.observe(sensor_time_ns);
        self.history.push(p);
        let h = threshold_nats(self.false_alarms_per_8h, self.rate.hz());
        if let Some(j) = raised {
            // The test was reset at the raise and waits, untouched, for the fault to clear.
            return self.follow(p, j, h);
        }
        // Like the window, the test starts once the stream has run a while (its rate known):
        // a stream's first samples (an aligner, a tracker settling) are no evidence.
        if !self.rate.is_known() {
            return Class::Healthy;
        }
        if self.wander.take(p, sensor_time_ns) {
            self.test.allow_sizes_from(self.wander.smallest_size_deg());
        }
        let evidence = self.test.update(p, f64::INFINITY);
        self.taken += 1;
        let (joint, nats) = evidence.best();
        if nats <= h {
            if nats < 0.5 * h {
                // The evidence has fallen well back: a later one is a new suspicion.
                self.suspected = false;
            }
            return Class::Healthy;
        }
        let onset = self
            .history
            .best_run(joint, self.test.largest(joint), self.taken);
        let run = self.history.last(onset);
        match isolate(&run, joint).and_then(|j| name(&run, j, h)) {
            // A joint the samples carry no information on has no offset to fit.
            Some(named) if run.i[named.index()] > 0.0 => {
                let k = named.index();
                self.raise(named, run.s[k] / run.i[k])
            }
            _ => {
                if !self.suspected {
                    self.suspected = true;
                    self.pending = Some(Suspicion {
                        threshold_nats: h,
                        nats: evidence.nats,
                    });
                }
                Class::Healthy
            }
        }
    }

    /// The cell's commissioned wander, deg per joint ([`crate::detect::residual::wander`]):
    /// the statistics take the sizes it allows, and the healthy samples go on measuring it.
    pub fn with_wander(mut self, commissioned: Option<WanderMeasure>) -> Self {
        self.wander = Wander::new(commissioned);
        self.test.allow_sizes_from(self.wander.smallest_size_deg());
        self
    }

    fn raise(&mut self, joint: JointId, deg: f64) -> Class {
        self.wander.discard_waiting();
        self.test.reset();
        self.taken = 0;
        self.suspected = false;
        (self.since_raise, self.raised_deg, self.gone_nats) = (Projection::default(), deg, 0.0);
        self.held = None;
        Class::Joint(joint)
    }

    /// The decision while `raised` is, at threshold `h`: the offset fitted at the raise has
    /// gone once the CUSUM of "none" against it passes `h`; another joint replaces the raised
    /// one only when its fitted offset explains the samples since the raise better by `h`
    /// (tested every sample, so the margin of one raise is not enough).
    #[inline]
    fn follow(&mut self, p: &Projection, raised: JointId, h: f64) -> Class {
        match self.held {
            Some(true) => return Class::Healthy,
            Some(false) => return Class::Joint(raised),
            None => {}
        }
        let j = raised.index();
        let d = self.raised_deg;
        self.gone_nats = (self.gone_nats - (d * p.s[j] - 0.5 * d * d * p.i[j])).max(0.0);
        if self.gone_nats > h {
            return Class::Healthy;
        }
        self.since_raise.add(p);
        let held = fitted_nats(&self.since_raise, j);
        let (best, lead) = (0..6)
            .filter(|&k| k != j)
            .map(|k| (k, fitted_nats(&self.since_raise, k) - held))
            .fold((j, 0.0), |b, c| if c.1 > b.1 { c } else { b });
        match JointId::from_index(best) {
            Some(other) if lead > h => {
                let s = &self.since_raise;
                self.raised_deg = if s.i[best] > 0.0 {
                    s.s[best] / s.i[best]
                } else {
                    d
                };
                self.gone_nats = 0.0;
                Class::Joint(other)
            }
            _ => Class::Joint(raised),
        }
    }

    /// A second joint is named beside the raised one: the raised fault stays on its joint,
    /// and clears once both offsets have `gone` (the two-joint test's word).
    pub fn hold_raised_joint(&mut self, gone: bool) {
        self.held = Some(gone);
    }

    /// The threshold, nats, at the stream's rate as measured so far.
    pub fn threshold_nats(&self) -> f64 {
        threshold_nats(self.false_alarms_per_8h, self.rate.hz())
    }

    /// The suspicion the last decision found, once: evidence past the threshold on joints
    /// the isolation margin does not yet tell apart.
    pub fn take_suspicion(&mut self) -> Option<Suspicion> {
        self.pending.take()
    }

    /// Forgets the evidence (not the rate).
    pub fn reset(&mut self) {
        self.wander.discard_waiting();
        self.test.reset();
        self.taken = 0;
        self.history.clear();
        self.since_raise = Projection::default();
        self.gone_nats = 0.0;
        (self.suspected, self.pending) = (false, None);
    }
}

/// Isolation before raising: over the samples since the candidate's statistic left zero
/// (their projections summed in `run`), each joint's offset with its size fitted (not the
/// grid's: a joint whose offset is smaller than the grid's smallest size would otherwise lose
/// to a neighbour whose larger size fits), the joint that explains them best must beat the
/// runner-up by the margin: it, not the candidate, is isolated (a joint-2 offset can pass the
/// threshold first on joint 3's statistic, whose larger size moves the tool much the same
/// way).
fn isolate(run: &Projection, candidate: usize) -> Option<JointId> {
    let fit: [f64; 6] = std::array::from_fn(|k| fitted_nats(run, k));
    let best = (0..6).fold(candidate, |b, k| if fit[k] > fit[b] { k } else { b });
    let rival = (0..6)
        .filter(|&k| k != best)
        .map(|k| fit[k])
        .fold(0.0, f64::max);
    let isolated = fit[best] - rival > isolation_margin_nats(WRONG_ISOLATION);
    let joint = JointId::from_index(best)?;
    (isolated && run.i[best] > 0.0).then_some(joint)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::residual::sequential::FALSE_ALARMS_PER_8H;

    /// Six joints' columns, each of information 100, joints 2 and 3 overlapping by `overlap`.
    fn gram(overlap: f64) -> [[f64; 6]; 6] {
        let mut c = [[0.0; 6]; 6];
        for (k, row) in c.iter_mut().enumerate() {
            row[k] = 100.0;
        }
        (c[1][2], c[2][1]) = (overlap, overlap);
        c
    }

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
    /// the samples say joint 2 is reassigned to 2, and one raised on the right joint stays;
    /// once the offset has gone, the raised fault clears, after the evidence of that passes
    /// the threshold, not at once.
    #[test]
    fn a_raised_joint_is_reassigned_only_when_another_explains_the_samples_better() {
        let c = gram(95.0);
        let two = JointId::new(2).unwrap();
        let three = JointId::new(3).unwrap();
        let fault = seen(&c, 1, 0.1);
        let mut d = SequentialDecision::new(FALSE_ALARMS_PER_8H);
        d.raise(two, 0.1);
        let stays = (0..2000).all(|_| d.decide(&fault, 0, Some(two)) == Class::Joint(two));
        assert!(stays, "the right joint was reassigned");
        let mut d = SequentialDecision::new(FALSE_ALARMS_PER_8H);
        d.raise(three, 0.095);
        let moved = (1..=2000).find(|_| d.decide(&fault, 0, Some(three)) != Class::Joint(three));
        let n = moved.expect("never reassigned");
        assert_eq!(
            d.decide(&fault, 0, Some(three)),
            Class::Joint(two),
            "reassigned to the joint the samples say"
        );
        // The lead grows by (1 - 0.95^2) * 100 * 0.1^2 / 2 = 0.049 nats a sample.
        assert!(
            n > 100,
            "reassigned after {n} samples, before the threshold"
        );
        // The offset gone: 0.5 nats a sample that the fitted 0.1 deg is not there.
        let gone = seen(&c, 1, 0.0);
        let mut d = SequentialDecision::new(FALSE_ALARMS_PER_8H);
        d.raise(two, 0.1);
        let cleared = (1..=1000).find(|_| d.decide(&gone, 0, Some(two)) == Class::Healthy);
        let n = cleared.expect("never cleared");
        assert!(n > 20, "cleared after {n} samples");
    }

    /// Where commissioning measured a small wander, an offset of 0.012 deg (below the
    /// grid's 0.025 deg, which gains nothing on it) is raised on its joint; where it was not
    /// measured, or measured too large for the smaller sizes, it is not.
    #[test]
    fn a_small_measured_wander_lets_an_offset_below_0_025_deg_be_raised() {
        let mut c = gram(0.0);
        for (k, row) in c.iter_mut().enumerate() {
            row[k] = 1000.0;
        }
        let fault = seen(&c, 4, 0.012);
        let small = WanderMeasure {
            largest_deg: [0.001; 6],
        };
        let large = WanderMeasure {
            largest_deg: [0.004; 6],
        };
        let raised = |wander: Option<WanderMeasure>| {
            let mut d = SequentialDecision::new(FALSE_ALARMS_PER_8H).with_wander(wander);
            let mut t = 0;
            for _ in 0..60 {
                t += 4_000_000;
                d.decide(&Projection::default(), t, None);
            }
            (0..2500).find_map(|_| {
                t += 4_000_000;
                match d.decide(&fault, t, None) {
                    Class::Healthy => None,
                    class => Some(class),
                }
            })
        };
        assert_eq!(
            raised(Some(small)),
            Some(Class::Joint(JointId::new(5).unwrap()))
        );
        assert_eq!(raised(None), None);
        assert_eq!(raised(Some(large)), None);
    }

    /// Joints 2 and 3 nearly alike (0.99): the evidence passes the threshold on both before
    /// the margin tells them apart, so a suspicion is reported once, with both joints'
    /// evidence, and the right joint is raised later (once its fitted offset explains the
    /// samples better by the margin).
    #[test]
    fn evidence_that_does_not_isolate_a_joint_is_a_suspicion_first() {
        let c = gram(99.0);
        let fault = seen(&c, 1, 0.1);
        let mut d = SequentialDecision::new(FALSE_ALARMS_PER_8H);
        // 250 Hz stamps, the rate learnt first on healthy samples.
        let mut t = 0;
        for _ in 0..60 {
            t += 4_000_000;
            assert_eq!(d.decide(&Projection::default(), t, None), Class::Healthy);
        }
        let (mut suspicions, mut raised) = (Vec::new(), None);
        for n in 0..5000 {
            t += 4_000_000;
            let class = d.decide(&fault, t, None);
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
        // Joint 2 past the threshold, joint 3 within the margin of it.
        let margin = isolation_margin_nats(WRONG_ISOLATION);
        assert!(
            s.nats[1] > s.threshold_nats && s.nats[1] - s.nats[2] < margin,
            "{s:?}"
        );
    }
}
