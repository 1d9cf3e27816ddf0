//! The sequential detector's decision ([`super::Detector::Sequential`]): the sample's
//! projections into the per-joint CUSUMs ([`crate::residual::sequential`]), and a
//! joint named the sample its evidence passes the threshold set for the wanted false-alarm
//! rate at the stream's own rate, once its offset, its size fitted on the samples since the
//! onset, explains them better than every other joint's by the isolation margin (until then
//! a suspicion). Where two joints' offsets together explain them better than any one joint's
//! by the margin, the joint raised is the one whose best explanation with it beats the best
//! without it by the margin (raised without the network, which was trained on one joint
//! off). A raised fault clears when the CUSUM of "no offset" against the offset fitted at the
//! raise passes the threshold, and it is reassigned only when another joint's offset
//! explains the samples since the raise better by the threshold (a generalised likelihood
//! ratio with both sizes fitted). No debounce: the statistics carry the evidence.

use crate::class::{Class, JointId};
use crate::residual::sequential::{
    History, SequentialTest, StreamRate, WRONG_ISOLATION, fitted_nats, isolation_margin_nats,
    threshold_nats,
};
use crate::residual::wander::{Wander, WanderMeasure};
use crate::residual::{PAIRS, Projection};

/// The test, the rate its threshold is set at, the recent projections it fits sizes on, and
/// what it follows of a raised fault.
#[derive(Debug, Clone)]
pub(crate) struct SequentialDecision {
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
    /// While raised: another joint is named beside the raised one, so the raised fault is
    /// no longer moved to another joint (both are off; one joint's fit cannot say which)
    /// and clears when the test on what the named offsets leave says the state has changed:
    /// `Some(gone)`.
    held: Option<bool>,
    /// The joint the raised fault is to move to, and its offset (deg): the joints named
    /// beside the raised one explain the samples without it ([`Self::move_raised`]).
    moved: Option<(JointId, f64)>,
    /// While raised: the raise was of one of two joints off ([`isolate`]).
    of_two: bool,
    /// Whether the current evidence was already reported as a suspicion.
    suspected: bool,
    /// A suspicion not yet taken by [`Self::take_suspicion`].
    pending: Option<Suspicion>,
}

/// Evidence past the threshold that does not yet isolate a joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Suspicion {
    pub(crate) threshold_nats: f64,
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
            moved: None,
            of_two: false,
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
    /// (a suspicion, as when nothing is isolated). A joint named other than the isolated one
    /// is not raised either.
    #[inline(always)]
    pub(crate) fn decide_naming<N: FnOnce(&Projection, JointId, f64) -> Option<JointId>>(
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
        // Evidence of two joints off is outside what the network was trained on (one joint):
        // the isolation names the first, and the second-joint search the other.
        // The network names the joint; one other than the isolated joint is not raised (the
        // margin bounds how often the isolation is wrong, not the network): the evidence
        // stays a suspicion until the two agree.
        let named = isolate(&run, joint).and_then(|iso| match iso {
            Isolated::One(j) => name(&run, j, h).filter(|&n| n == j).map(|j| (j, false)),
            Isolated::OfTwo(j) => Some((j, true)),
        });
        match named {
            // A joint the samples carry no information on has no offset to fit.
            Some((named, of_two)) if run.i[named.index()] > 0.0 => {
                let k = named.index();
                self.raise(named, run.s[k] / run.i[k], of_two)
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

    /// The cell's commissioned wander, deg per joint ([`crate::residual::wander`]):
    /// the statistics take the sizes it allows, and the healthy samples go on measuring it.
    pub(crate) fn with_wander(mut self, commissioned: Option<WanderMeasure>) -> Self {
        self.wander = Wander::new(commissioned);
        self.test.allow_sizes_from(self.wander.smallest_size_deg());
        self
    }

    /// Raises `joint` with its offset fitted at `deg`, `of_two` if as one of two joints off.
    fn raise(&mut self, joint: JointId, deg: f64, of_two: bool) -> Class {
        self.of_two = of_two;
        self.wander.discard_waiting();
        self.test.reset();
        self.taken = 0;
        self.suspected = false;
        (self.since_raise, self.raised_deg, self.gone_nats) = (Projection::default(), deg, 0.0);
        (self.held, self.moved) = (None, None);
        Class::Joint(joint)
    }

    /// The decision while `raised` is, at threshold `h`: the offset fitted at the raise has
    /// gone once the CUSUM of "none" against it passes `h`; another joint replaces the raised
    /// one only when its fitted offset explains the samples since the raise better by `h`
    /// (tested every sample, so the margin of one raise is not enough).
    #[inline]
    fn follow(&mut self, p: &Projection, raised: JointId, h: f64) -> Class {
        if let Some((to, deg)) = self.moved.take() {
            (self.raised_deg, self.gone_nats, self.held) = (deg, 0.0, None);
            return Class::Joint(to);
        }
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
        // Raised as one of two joints off: the raised joint's offset, alone or beside
        // another's, against every explanation without it (the second joint is no case
        // against the first); else each other joint's offset against the raised one's (a
        // pair fits a growing offset, or a bending arm's misfit, better than one joint).
        let (best, lead) = if self.of_two {
            let fits = Explanations::of(&self.since_raise);
            let (best, without) = fits.without(j);
            (
                best,
                without - fits.with(j, isolation_margin_nats(WRONG_ISOLATION)),
            )
        } else {
            let held = fitted_nats(&self.since_raise, j);
            (0..6)
                .filter(|&k| k != j)
                .map(|k| (k, fitted_nats(&self.since_raise, k) - held))
                .fold((j, 0.0), |b, c| if c.1 > b.1 { c } else { b })
        };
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

    /// The raised joint's offset refined on a second of samples ([`super::refine`]): the
    /// evidence that it has gone is weighed against it from now on. The offset fitted at the
    /// raise is the largest the test's first samples allowed, and an offset smaller than half
    /// of it looks, to "none against it", as much like none as like it (a -0.05 deg joint-1
    /// offset raised at -0.085 cleared after 0.45 s on the unseen seed 7771 and was raised
    /// again). Kept only where it has the raise's sign.
    pub(crate) fn refine_raised(&mut self, deg: f64) {
        if deg * self.raised_deg > 0.0 {
            self.raised_deg = deg;
        }
    }

    /// Another joint is named beside the raised one: the raised fault stays on its joint,
    /// and clears once the named offsets no longer explain the samples (`gone`,
    /// [`super::other_joints`]'s word).
    pub(crate) fn hold_raised_joint(&mut self, gone: bool) {
        self.held = Some(gone);
    }

    /// The raised fault moves to `joint`, its offset `deg`, on the next sample: the joints
    /// named beside the raised one explain the samples without it
    /// ([`super::other_joints::OtherJoints::take_moved`]).
    pub(crate) fn move_raised(&mut self, joint: JointId, deg: f64) {
        self.moved = Some((joint, deg));
    }

    /// The threshold, nats, at the stream's rate as measured so far.
    pub(crate) fn threshold_nats(&self) -> f64 {
        threshold_nats(self.false_alarms_per_8h, self.rate.hz())
    }

    /// The suspicion the last decision found, once: evidence past the threshold on joints
    /// the isolation margin does not yet tell apart.
    pub(crate) fn take_suspicion(&mut self) -> Option<Suspicion> {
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
        (self.suspected, self.pending, self.moved) = (false, None, None);
    }
}

/// Isolation before raising: over the samples since the candidate's statistic left zero
/// (their projections summed in `run`), each joint's offset with its size fitted (not the
/// grid's: a joint whose offset is smaller than the grid's smallest size would otherwise lose
/// to a neighbour whose larger size fits), and each pair's together. The joint that explains
/// them best must beat the runner-up by the margin: it, not the candidate, is isolated (a
/// joint-2 offset can pass the threshold first on joint 3's statistic, whose larger size
/// moves the tool much the same way). Where a pair explains them better than any one joint by
/// the margin, two joints are off: the joint isolated is then the one whose best explanation
/// with it beats the best without it by the margin (two wrist joints off by opposite amounts,
/// their axes nearly in line, move the tool as a small joint-2 offset would).
fn isolate(run: &Projection, candidate: usize) -> Option<Isolated> {
    let fits = Explanations::of(run);
    let margin = isolation_margin_nats(WRONG_ISOLATION);
    let two = fits.of_two(margin);
    let lead: [f64; 6] = if two {
        std::array::from_fn(|j| fits.with(j, margin) - fits.without(j).1)
    } else {
        std::array::from_fn(|j| fits.single[j] - fits.best_single_but(j))
    };
    let best = (0..6).fold(candidate, |b, k| if lead[k] > lead[b] { k } else { b });
    if lead[best] <= margin || run.i[best] <= 0.0 {
        return None;
    }
    let joint = JointId::from_index(best)?;
    Some(if two {
        Isolated::OfTwo(joint)
    } else {
        Isolated::One(joint)
    })
}

/// How well each joint's offset alone, and each pair's together, explain a run of samples:
/// their log-likelihoods against no offset, nats, the sizes fitted.
struct Explanations {
    single: [f64; 6],
    /// In [`PAIRS`] order.
    pair: [f64; 15],
}

impl Explanations {
    fn of(run: &Projection) -> Self {
        let single = std::array::from_fn(|k| fitted_nats(run, k));
        let pair = std::array::from_fn(|k| fitted_pair_nats(run, k, &single));
        Explanations { single, pair }
    }

    /// The most any one joint but `j` explains alone.
    fn best_single_but(&self, j: usize) -> f64 {
        (0..6)
            .filter(|&k| k != j)
            .map(|k| self.single[k])
            .fold(0.0, f64::max)
    }

    /// Whether two joints are off: a pair explains more than any one joint by `margin`.
    fn of_two(&self, margin: f64) -> bool {
        let one = self.single.iter().fold(0.0, |m: f64, &n| m.max(n));
        self.pair.iter().any(|&n| n - one > margin)
    }

    /// The best explanation with joint `j`'s offset in it: alone, or beside another joint's
    /// where the pair explains more than the other alone by `margin` (a pair with the joint
    /// that is off explains the samples whatever `j`'s own offset, fitted near zero).
    fn with(&self, j: usize, margin: f64) -> f64 {
        PAIRS
            .iter()
            .zip(self.pair)
            .filter_map(|(&(a, b), n)| {
                let other = if a == j { b } else { a };
                ((a == j || b == j) && n - self.single[other] > margin).then_some(n)
            })
            .fold(self.single[j], f64::max)
    }

    /// The best explanation without joint `j`: the joint whose offset is in it (of a pair,
    /// the one that explains more alone) and its nats.
    fn without(&self, j: usize) -> (usize, f64) {
        let singles = (0..6).filter(|&k| k != j).map(|k| (k, self.single[k]));
        let pairs = PAIRS
            .iter()
            .zip(self.pair)
            .filter(|((a, b), _)| *a != j && *b != j)
            .map(|(&(a, b), n)| {
                (
                    if self.single[a] >= self.single[b] {
                        a
                    } else {
                        b
                    },
                    n,
                )
            });
        singles
            .chain(pairs)
            .fold((j, 0.0), |m, c| if c.1 > m.1 { c } else { m })
    }
}

/// The log-likelihood, nats, of the offsets of pair `k` ([`PAIRS`]) fitted together on `run`
/// against none: `s^T G^-1 s / 2` with `G` the pair's 2 x 2 information. Where the two
/// columns are (nearly) in line the pair explains no more than its better joint alone.
fn fitted_pair_nats(run: &Projection, k: usize, single: &[f64; 6]) -> f64 {
    let (a, b) = PAIRS[k];
    let (ia, ib, c) = (run.i[a], run.i[b], run.c[k]);
    let det = ia * ib - c * c;
    let alone = single[a].max(single[b]);
    if det <= 1e-9 * ia * ib {
        return alone;
    }
    let (sa, sb) = (run.s[a], run.s[b]);
    ((ib * sa * sa - 2.0 * c * sa * sb + ia * sb * sb) / (2.0 * det)).max(alone)
}

/// What the isolation found: one joint's offset, or the first of two joints' offsets (a pair
/// explains the samples better than any one joint by the margin).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Isolated {
    One(JointId),
    OfTwo(JointId),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::residual::sequential::FALSE_ALARMS_PER_8H;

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
        for (k, &(a, b)) in PAIRS.iter().enumerate() {
            p.c[k] = c[a][b];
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
        d.raise(two, 0.1, false);
        let stays = (0..2000).all(|_| d.decide(&fault, 0, Some(two)) == Class::Joint(two));
        assert!(stays, "the right joint was reassigned");
        let mut d = SequentialDecision::new(FALSE_ALARMS_PER_8H);
        d.raise(three, 0.095, false);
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
        d.raise(two, 0.1, false);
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

    /// The projections of `offsets` (deg per joint) seen through whitened columns `cols`
    /// (`cols[j]` joint j's), no noise.
    fn through(cols: &[[f64; 6]; 6], offsets: &[f64; 6]) -> Projection {
        let dot = |a: &[f64; 6], b: &[f64; 6]| (0..6).map(|i| a[i] * b[i]).sum::<f64>();
        let r: [f64; 6] =
            std::array::from_fn(|row| (0..6).map(|j| cols[j][row] * offsets[j]).sum());
        let mut p = Projection::default();
        for j in 0..6 {
            (p.s[j], p.i[j]) = (dot(&cols[j], &r), dot(&cols[j], &cols[j]));
        }
        for (k, &(a, b)) in PAIRS.iter().enumerate() {
            p.c[k] = dot(&cols[a], &cols[b]);
        }
        p
    }

    /// Two joints off by opposite amounts, their columns nearly in line (the wrist's axes 4
    /// and 6 near its singularity), move the tool by a translation, as a small offset of
    /// joint 2 or 3 would (their columns mostly that translation): the first raise names one
    /// of the two. The single-joint fits alone tell joint 2 from 3 after about 840 samples
    /// and name joint 2; the pair explains the samples better than any one joint long before.
    #[test]
    fn two_joints_off_that_look_like_a_third_raise_one_of_them() {
        let mut cols = [[0.0; 6]; 6];
        (cols[0][3], cols[4][2]) = (10.0, 10.0);
        cols[1] = [0.0, 9.0, 0.0, 0.0, 0.0, 4.5];
        cols[2] = [0.0, 9.0, 0.0, 0.0, 5.0, 0.0];
        cols[3] = [10.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        cols[5] = [10.0, 3.0, 0.0, 0.0, 0.0, 0.0];
        let fault = through(&cols, &[0.0, 0.0, 0.0, -0.25, 0.0, 0.25]);
        // Alone, joints 2 and 3 explain most of it, far more than either wrist joint.
        let alone: [f64; 6] = std::array::from_fn(|k| fitted_nats(&fault, k));
        assert!(alone[2] > 4.0 * alone[3].max(alone[5]), "{alone:?}");
        assert!(alone[1] > alone[2], "{alone:?}");
        let mut d = SequentialDecision::new(FALSE_ALARMS_PER_8H);
        let mut t = 0;
        for _ in 0..60 {
            t += 4_000_000;
            d.decide(&Projection::default(), t, None);
        }
        let raised = (0..5000).find_map(|n| {
            t += 4_000_000;
            match d.decide(&fault, t, None) {
                Class::Healthy => None,
                class => Some((n, class)),
            }
        });
        let (n, class) = raised.expect("never raised");
        let four_or_six = [4, 6].map(|j| Class::Joint(JointId::new(j).unwrap()));
        assert!(four_or_six.contains(&class), "{class:?} after {n} samples");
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

    /// The network names the joint among those the isolation allows: naming another than the
    /// isolated joint raises nothing (a suspicion), naming it raises it.
    #[test]
    fn a_joint_the_network_names_against_the_isolation_is_not_raised() {
        let c = gram(0.0);
        let fault = seen(&c, 1, 0.1);
        let two = JointId::new(2).unwrap();
        let run = |network: Option<JointId>| {
            let mut d = SequentialDecision::new(FALSE_ALARMS_PER_8H);
            let mut t = 0;
            for _ in 0..60 {
                t += 4_000_000;
                d.decide(&Projection::default(), t, None);
            }
            let (mut suspected, mut isolated) = (false, Vec::new());
            for _ in 0..200 {
                t += 4_000_000;
                let class = d.decide_naming(&fault, t, None, |_, j, _| {
                    isolated.push(j);
                    network.or(Some(j))
                });
                suspected |= d.take_suspicion().is_some();
                if class != Class::Healthy {
                    return (Some(class), suspected, isolated);
                }
            }
            (None, suspected, isolated)
        };
        let (raised, _, isolated) = run(None);
        assert_eq!(raised, Some(Class::Joint(two)));
        assert_eq!(isolated.last(), Some(&two));
        let (raised, suspected, isolated) = run(JointId::new(4));
        assert_eq!(
            raised, None,
            "raised the network's joint 4 against the isolation"
        );
        assert!(
            suspected && isolated.iter().all(|&j| j == two),
            "{isolated:?}"
        );
    }

    /// An offset under half the one fitted at the raise looks gone to the test against it;
    /// weighed against the refined offset it stays raised.
    #[test]
    fn a_raised_offset_refined_smaller_is_not_taken_for_gone() {
        let c = gram(0.0);
        let fault = seen(&c, 1, 0.045);
        let two = JointId::new(2).unwrap();
        let stays = |refined: Option<f64>| {
            let mut d = SequentialDecision::new(FALSE_ALARMS_PER_8H);
            d.raise(two, 0.1, false);
            if let Some(r) = refined {
                d.refine_raised(r);
            }
            (0..5000).all(|_| d.decide(&fault, 0, Some(two)) == Class::Joint(two))
        };
        assert!(!stays(None), "the test against 0.1 deg never cleared");
        assert!(stays(Some(0.045)));
        assert!(
            !stays(Some(-0.045)),
            "a refined offset of the other sign is not kept"
        );
    }
}
