//! Other joints off beside the raised one (after a collision, two or three joints at once):
//! while a fault is raised, the samples since the raise are fitted with the offsets of the
//! joints named so far (the raised one first) and with those and each other joint's together.
//! A joint whose offset, fitted beside them, explains the samples better by the threshold,
//! better than every other candidate by the isolation margin, and is past the drift warning
//! level by [`DRIFT_SIGMAS`] standard errors, is named: one `Drift` event (the joint is off;
//! the raised fault stays the raised one), and a second later one `Estimate` of its offset
//! fitted beside the others'. From then on none of the named joints replaces another (one
//! joint's own fit, into which the others' offsets leak, cannot say which), and the named
//! offsets, fitted together on the samples since the raise, are taken from each sample: the
//! sequential test on what is left passing the threshold means the state has changed (an
//! offset gone, or moved to another joint), and the fault clears; a joint still off is
//! raised again by the sequential test. In the first second after the raise
//! ([`NAME_AT_ONCE_FITS`]) a further joint that explains what is left is named instead.
//!
//! Every sample's projections carry its normal equations (`J_a^T W J_b`, `J_j^T W r`), so the
//! samples since the raise are summed undecayed: `A = sum J^T W J`, `g = sum J^T W r`. The
//! log-likelihood of offsets `x` on a set `S` of joints against none is
//! `g_S^T A_SS^-1 g_S / 2`; the gain of joint `k` beside `S` is that of `S + k` less that of
//! `S`: one Cholesky solve of at most 6 x 6 per candidate, on every [`FIT_EVERY`]-th sample
//! while a fault is raised. Fixed size, no allocation.

use crate::class::JointId;
use crate::residual::Projection;
use crate::residual::sequential::SequentialTest;

use super::health::{DRIFT_SIGMAS, Drift};

/// Samples between two fits of the named joints and the candidates beside them.
pub(crate) const FIT_EVERY: u32 = 8;

/// Fits after a raise during which a change that a further joint explains waits for that
/// joint to be named (32 fits: about a second at 250 Hz). Joints off from the same instant (a
/// collision) are named within it; later, the samples since the raise mix two states (an
/// offset gone, another come), which constant offsets on more joints would only seem to fit,
/// and the fault clears.
pub(crate) const NAME_AT_ONCE_FITS: u32 = 32;

/// The raised joint's samples since its raise, and the joints named beside it.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct OtherJoints {
    /// The raised joint and what has been named beside it; `None` while nothing is raised.
    raised: Option<Raised>,
    /// The samples' projections summed since the raise: their normal equations.
    sums: Projection,
    until_fit: u32,
    pending: Option<Drift>,
    /// Per joint: the sensor time its naming was handed out, ns, until its refined offset
    /// has been.
    named_at_ns: [Option<u64>; 6],
    /// The joint the raised fault moves to and its offset (deg, fitted beside the others
    /// still named), once, after the raised joint was dropped.
    moved_to: Option<(JointId, f64)>,
}

#[derive(Debug, Clone, Copy)]
struct Raised {
    /// The named joints (0-based), the raised one first; `len` of them.
    joints: [usize; 6],
    len: usize,
    /// The named joints' offsets fitted together, deg, in the order of `joints` (once a
    /// second is named).
    offsets: [f64; 6],
    /// The threshold and margin (nats) and the warning level (deg) the fault was raised
    /// under.
    threshold_nats: f64,
    margin_nats: f64,
    warn_deg: f64,
    /// The sequential test on what the named offsets leave of each sample (once a second
    /// joint is named; restarted when another is).
    change: SequentialTest,
    changed: bool,
    /// Whether the last fit's best candidate gained the threshold (what is left may be
    /// another joint's, not a change).
    explained: bool,
    /// Fits since the raise.
    fits: u32,
}

impl Raised {
    fn named(&self) -> &[usize] {
        &self.joints[..self.len]
    }

    /// Drops the raised joint when the joints named beside it explain the samples without it
    /// as well, to within the margin (two joints off that moved the tool as a third's offset
    /// would, raised as that third: joints 3 and 4 off by opposite amounts raised as joint 2,
    /// whose offset fitted beside theirs came to 0.000 deg). The first joint named beside it
    /// becomes the raised one; returns it.
    fn drop_unexplaining_raised(&mut self, sums: &Projection) -> Option<JointId> {
        if self.len < 2 {
            return None;
        }
        let with = fit(sums, self.named(), &[])?.gain;
        let without = fit(sums, &self.joints[1..self.len], &[])?.gain;
        if with - without >= self.margin_nats {
            return None;
        }
        self.joints.copy_within(1..self.len, 0);
        self.len -= 1;
        if let Some(f) = fit(sums, self.named(), &[]) {
            self.offsets = f.offset;
        }
        self.change = SequentialTest::default();
        JointId::from_index(self.joints[0])
    }

    /// Names the best candidate beside the named joints if the samples make its case (its
    /// drift event); `explained` is whether any candidate alone gains the threshold (what is
    /// left may be another joint's).
    /// A candidate's case is its best explanation with it (alone, or beside one more joint)
    /// against the best without it (another alone, or a pair of others): two joints off
    /// beside the named ones can mimic a third (wrist joints 4 and 6 a joint 2), as at the
    /// raise.
    fn name_next(&mut self, sums: &Projection) -> Option<Drift> {
        self.explained = false;
        let base = fit(sums, self.named(), &[])?;
        let (n, named) = (self.len, self.joints);
        let free = move |k: &usize| !named[..n].contains(k);
        // Gain over the named joints alone, and the candidate's offset and standard error in
        // that fit: each free joint alone (`[k][k]`), each pair (`[a][b]`, a < b, k = a).
        let mut gain = [[f64::NEG_INFINITY; 6]; 6];
        let mut single = [None::<(f64, f64)>; 6];
        for a in (0..6).filter(free) {
            if let Some(f) = fit(sums, self.named(), &[a]) {
                gain[a][a] = f.gain - base.gain;
                single[a] = Some((f.offset[n], f.last_se));
            }
        }
        let alone = (0..6)
            .filter(free)
            .fold(f64::NEG_INFINITY, |m, k| m.max(gain[k][k]));
        self.explained = alone > self.threshold_nats;
        if !self.explained {
            // No joint alone makes the threshold: nothing to name.
            return None;
        }
        for a in (0..6).filter(free) {
            for b in (a + 1..6).filter(free) {
                if let Some(f) = fit(sums, self.named(), &[a, b]) {
                    gain[a][b] = f.gain - base.gain;
                }
            }
        }
        let pair = |a: usize, b: usize| gain[a.min(b)][a.max(b)];
        let mut best = None::<(usize, f64)>;
        for k in (0..6).filter(free) {
            let others = || (0..6).filter(free).filter(move |&a| a != k);
            let with = others().fold(pair(k, k), |m, a| m.max(pair(k, a)));
            let without = others()
                .flat_map(|a| others().filter(move |&b| b >= a).map(move |b| (a, b)))
                .fold(f64::NEG_INFINITY, |m, (a, b)| m.max(pair(a, b)));
            let lead = with - without;
            if single[k].is_some() && best.is_none_or(|(_, l)| lead > l) {
                best = Some((k, lead));
            }
        }
        let (k, lead) = best?;
        let (offset, se) = single[k].unwrap_or((0.0, f64::INFINITY));
        if !(lead > self.margin_nats && offset.abs() - DRIFT_SIGMAS * se > self.warn_deg) {
            return None;
        }
        if let Some(f) = fit(sums, self.named(), &[k]) {
            self.offsets = f.offset;
        }
        self.joints[n] = k;
        self.len += 1;
        self.change = SequentialTest::default();
        JointId::from_index(k).map(|joint| Drift {
            joint,
            offset_deg: offset,
        })
    }

    /// The named offsets, fitted on the samples since the raise, are taken from the sample;
    /// the sequential test runs on what is left, and its passing the threshold means the
    /// state has changed (in the first [`NAME_AT_ONCE_FITS`] fits, unless a further joint
    /// explains it). (The fit follows a change only as one
    /// sample among all those since the raise, so what it leaves of a changed state grows the
    /// test's evidence.) What is left projects as `J_m^T W (r - sum x_n J_n)`.
    fn follow(&mut self, p: &Projection) {
        let mut left = Projection {
            s: p.s,
            i: p.i,
            ..Projection::default()
        };
        for (&n, &x) in self.named().iter().zip(&self.offsets) {
            for (m, s) in left.s.iter_mut().enumerate() {
                *s -= x * p.cross(m, n);
            }
        }
        let crossed = self.change.update(&left, f64::INFINITY).best().1 > self.threshold_nats;
        self.changed = crossed && !(self.explained && self.fits <= NAME_AT_ONCE_FITS);
    }
}

/// A fit of the offsets of a set of joints: the gain (nats) over no offsets, each offset in
/// the set's order, and the last one's standard error (deg).
#[derive(Debug, Clone, Copy)]
struct Fit {
    gain: f64,
    offset: [f64; 6],
    last_se: f64,
}

impl OtherJoints {
    /// Follows a fault raised on `joint`: another joint must gain `threshold_nats`, beat the
    /// other candidates by `margin_nats` and be past `warn_deg`.
    pub fn start(&mut self, joint: JointId, threshold_nats: f64, margin_nats: f64, warn_deg: f64) {
        let mut joints = [0; 6];
        joints[0] = joint.index();
        *self = OtherJoints {
            raised: Some(Raised {
                joints,
                len: 1,
                offsets: [0.0; 6],
                threshold_nats,
                margin_nats,
                warn_deg,
                change: SequentialTest::default(),
                changed: false,
                explained: false,
                fits: 0,
            }),
            ..OtherJoints::default()
        };
    }

    /// The raised fault moved to `joint`: the samples since the raise stay. (Once another
    /// joint is named the raised one is held, so this comes before any is.)
    pub(crate) fn reassign(&mut self, joint: JointId) {
        if let Some(r) = self.raised.as_mut().filter(|r| r.len == 1) {
            r.joints[0] = joint.index();
        }
    }

    /// Stops (the fault cleared, or a new producer).
    pub fn stop(&mut self) {
        *self = OtherJoints::default();
    }

    /// Takes one sample's projections (nothing while no fault is raised).
    #[inline]
    pub fn take(&mut self, p: &Projection) {
        let Some(r) = self.raised.as_mut() else {
            return;
        };
        self.sums.add(p);
        if r.changed {
            return;
        }
        self.until_fit = self.until_fit.saturating_sub(1);
        if self.until_fit == 0 {
            self.until_fit = FIT_EVERY;
            r.fits += 1;
            if let Some(d) = r.name_next(&self.sums) {
                self.pending = Some(d);
            }
            if let Some(j) = r.drop_unexplaining_raised(&self.sums) {
                self.moved_to = Some((j, r.offsets[0]));
            }
            if let Some(f) = fit(&self.sums, r.named(), &[]).filter(|_| r.len > 1) {
                r.offsets = f.offset;
            }
        }
        if r.len > 1 {
            r.follow(p);
        }
    }

    /// Whether another joint has been named beside the raised one, and if so whether the
    /// state has since changed (an offset gone).
    pub fn named(&self) -> Option<bool> {
        self.raised
            .as_ref()
            .filter(|r| r.len > 1)
            .map(|r| r.changed)
    }

    /// `joint`'s offset fitted beside the other named joints, deg, once another is named.
    pub(crate) fn offset_of(&self, joint: JointId) -> Option<f64> {
        let r = self.raised.as_ref().filter(|r| r.len > 1)?;
        let p = r.named().iter().position(|&j| j == joint.index())?;
        Some(r.offsets[p])
    }

    /// The joint the raised fault is to move to, once: the raised joint was dropped, the
    /// joints named beside it explaining the samples without it
    /// ([`Raised::drop_unexplaining_raised`]).
    pub(crate) fn take_moved(&mut self) -> Option<(JointId, f64)> {
        self.moved_to.take()
    }

    /// A joint newly named, once (handed out at sensor time `t_ns`).
    pub(crate) fn take_drift(&mut self, t_ns: u64) -> Option<Drift> {
        let d = self.pending.take()?;
        self.named_at_ns[d.joint.index()] = Some(t_ns);
        Some(d)
    }

    /// A named joint's refined offset, fitted beside the others, once `after_ns` of sensor
    /// time has passed since it was named (once per joint; the naming's own offset comes
    /// from the first samples after the onset, into which a joint named later leaks).
    pub(crate) fn take_estimate(&mut self, t_ns: u64, after_ns: u64) -> Option<(JointId, f64)> {
        let j = (0..6)
            .find(|&j| self.named_at_ns[j].is_some_and(|at| t_ns.saturating_sub(at) >= after_ns))?;
        self.named_at_ns[j] = None;
        let joint = JointId::from_index(j)?;
        Some((joint, self.offset_of(joint)?))
    }
}

/// The offsets of `set` and `extra` (after it) fitted together on the samples summed in
/// `sums`; `None` where the samples do not tell them apart.
fn fit(sums: &Projection, set: &[usize], extra: &[usize]) -> Option<Fit> {
    let n = set.len() + extra.len();
    if n == 0 || n > 6 {
        return None;
    }
    let mut idx = [0usize; 6];
    idx[..set.len()].copy_from_slice(set);
    idx[set.len()..n].copy_from_slice(extra);
    let (mut m, mut g) = ([[0.0f64; 6]; 6], [0.0f64; 6]);
    for p in 0..n {
        g[p] = sums.s[idx[p]];
        for q in 0..=p {
            m[p][q] = sums.cross(idx[p], idx[q]);
        }
    }
    let (x, y, l_last) = solve_normal(&m, &g, n)?;
    Some(Fit {
        gain: 0.5 * y[..n].iter().map(|v| v * v).sum::<f64>(),
        offset: std::array::from_fn(|p| if p < n { x[p] } else { 0.0 }),
        last_se: 1.0 / l_last,
    })
}

/// Solves the `n x n` normal equations `m x = g` (the lower triangle of the top left of
/// `m`) by Cholesky,
/// `m = L L^T`: `x`, `y = L^-1 g` (so `g^T m^-1 g = |y|^2`) and `L_nn` (the last offset's
/// variance is `1 / L_nn^2`). `None` for near-collinear columns: column `p` leaving under
/// 1e-12 of its information once those before it are fitted (`L_pp^2`). Six at most, on the
/// stack (a fixed 6 x 6 factorisation costs several times this one for two or three).
fn solve_normal(m: &[[f64; 6]; 6], g: &[f64; 6], n: usize) -> Option<([f64; 6], [f64; 6], f64)> {
    let mut l = [[0.0f64; 6]; 6];
    for i in 0..n {
        for j in 0..=i {
            let sum = m[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if sum.is_nan() || sum <= 1e-12 * m[i][i] {
                    return None;
                }
                l[i][i] = sum.sqrt();
            } else {
                l[i][j] = sum / l[j][j];
            }
        }
    }
    let mut y = [0.0f64; 6];
    for i in 0..n {
        y[i] = (g[i] - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>()) / l[i][i];
    }
    let mut x = [0.0f64; 6];
    for i in (0..n).rev() {
        x[i] = (y[i] - (i + 1..n).map(|k| l[k][i] * x[k]).sum::<f64>()) / l[i][i];
    }
    Some((x, y, l[n - 1][n - 1]))
}

#[cfg(test)]
mod tests {
    use super::super::health::tests;
    use super::*;
    use crate::residual::PAIRS;
    use crate::residual::projector::{Whitened, dot};
    use rand::SeedableRng;

    /// A sample's projections (as the projector gives them) from its whitened columns.
    fn projection(w: &Whitened) -> Projection {
        Projection {
            s: std::array::from_fn(|j| dot(&w.joints[j], &w.residual)),
            i: std::array::from_fn(|j| dot(&w.joints[j], &w.joints[j])),
            c: std::array::from_fn(|k| dot(&w.joints[PAIRS[k].0], &w.joints[PAIRS[k].1])),
        }
    }

    fn sample(rng: &mut impl rand::Rng, offsets: &[f64; 6]) -> Projection {
        projection(&tests::sample(rng, offsets))
    }

    /// The small Cholesky solve agrees with nalgebra's on the same block, for every size.
    #[test]
    fn the_normal_equations_are_solved_as_nalgebra_solves_them() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let w = tests::sample(&mut rng, &[0.1, -0.2, 0.05, 0.0, 0.3, -0.1]);
        let mut m = [[0.0; 6]; 6];
        let mut g = [0.0; 6];
        for r in 0..6 {
            g[r] = dot(&w.joints[r], &w.residual);
            for c in 0..6 {
                m[r][c] = dot(&w.joints[r], &w.joints[c]) + if r == c { 1.0 } else { 0.0 };
            }
        }
        for n in 1..=6 {
            let (x, y, l) = solve_normal(&m, &g, n).unwrap();
            let a = nalgebra::DMatrix::from_fn(n, n, |r, c| m[r][c]);
            let b = nalgebra::DVector::from_fn(n, |r, _| g[r]);
            let want = a.clone().cholesky().unwrap().solve(&b);
            for p in 0..n {
                assert!(
                    (x[p] - want[p]).abs() < 1e-9 * (1.0 + want[p].abs()),
                    "{n}: {x:?}"
                );
            }
            let quad = b.dot(&want);
            let got: f64 = y[..n].iter().map(|v| v * v).sum();
            assert!((got - quad).abs() < 1e-9 * quad.abs().max(1.0));
            let var = a.try_inverse().unwrap()[(n - 1, n - 1)];
            assert!((1.0 / (l * l) - var).abs() < 1e-9 * var);
        }
        // Two equal columns: not told apart.
        let mut same = m;
        for r in 0..6 {
            same[r][1] = same[r][0];
            same[1][r] = same[0][r];
        }
        assert!(solve_normal(&same, &g, 2).is_none());
    }

    #[test]
    fn the_cross_term_of_two_joints_is_their_pair_s() {
        let p = sample(&mut rand::rngs::StdRng::seed_from_u64(3), &[0.0; 6]);
        for (k, &(a, b)) in PAIRS.iter().enumerate() {
            assert_eq!((p.cross(a, b), p.cross(b, a)), (p.c[k], p.c[k]));
        }
        assert_eq!(p.cross(4, 4), p.i[4]);
    }

    fn run(truth: [f64; 6], raised: u8, samples: usize) -> (OtherJoints, Vec<(usize, Drift)>) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(41);
        let mut s = OtherJoints::default();
        s.start(JointId::new(raised).unwrap(), 20.0, 8.5, 0.02);
        let mut out = Vec::new();
        for k in 0..samples {
            s.take(&sample(&mut rng, &truth));
            if let Some(d) = s.take_drift(k as u64) {
                out.push((k, d));
            }
        }
        (s, out)
    }

    /// With two joints off, the one beside the raised joint is named, once, with its offset,
    /// and the raised joint's offset is fitted beside it; with one, nothing is; nor is a
    /// second joint below the warning level.
    #[test]
    fn the_second_of_two_joints_off_is_named_and_a_single_offset_names_none() {
        let (mut s, named) = run([0.0, 0.25, -0.25, 0.0, 0.0, 0.0], 2, 400);
        assert_eq!(named.len(), 1, "{named:?}");
        assert_eq!(s.take_moved(), None, "the raised joint, off, is kept");
        let (k, d) = named[0];
        assert_eq!(d.joint, JointId::new(3).unwrap());
        assert!((d.offset_deg + 0.25).abs() < 0.02, "{d:?}");
        assert!(k < 50, "named after {k} samples");
        let raised = s.offset_of(JointId::new(2).unwrap()).unwrap();
        assert!(
            (raised - 0.25).abs() < 0.01,
            "raised joint's offset {raised}"
        );
        assert!(run([0.0, 0.25, 0.0, 0.0, 0.0, 0.0], 2, 4000).1.is_empty());
        assert!(run([0.0, 0.25, 0.0, 0.0, 0.01, 0.0], 2, 4000).1.is_empty());
        let mut s = OtherJoints::default();
        s.take(&sample(
            &mut rand::rngs::StdRng::seed_from_u64(1),
            &[0.3; 6],
        ));
        assert_eq!(s.take_drift(0), None, "nothing raised");
    }

    /// Two joints off, raised as a third that is not: once both are named, the raised joint
    /// adds nothing beside them and is dropped, the first named becoming the raised one with
    /// its offset fitted beside the other's, once.
    #[test]
    fn a_raised_joint_the_named_ones_explain_without_is_dropped() {
        let (mut s, named) = run([0.0, 0.0, -0.25, 0.25, 0.0, 0.0], 2, 400);
        let joints: Vec<_> = named.iter().map(|(_, d)| d.joint.index()).collect();
        assert_eq!(joints.len(), 2, "{named:?}");
        assert!(joints.contains(&2) && joints.contains(&3), "{named:?}");
        let (to, deg) = s.take_moved().expect("the raised joint is dropped");
        let truth = if to.index() == 2 { -0.25 } else { 0.25 };
        assert_eq!(to.index(), joints[0]);
        assert!((deg - truth).abs() < 0.01, "{to:?} {deg}");
        assert_eq!(s.take_moved(), None, "once");
        assert_eq!(s.offset_of(JointId::new(2).unwrap()), None);
    }

    /// Three joints off at once: the two beside the raised one are named, each once, with
    /// their offsets, and the state holds (no change while all three are off).
    #[test]
    fn three_joints_off_are_each_named_with_their_offsets() {
        let truth = [0.0, 0.25, -0.25, 0.0, 0.0, 0.25];
        let (mut s, named) = run(truth, 2, 2000);
        let mut joints: Vec<u8> = named.iter().map(|(_, d)| d.joint.number()).collect();
        joints.sort_unstable();
        assert_eq!(joints, [3, 6], "{named:?}");
        for (k, d) in &named {
            let want = truth[d.joint.index()];
            assert!((d.offset_deg - want).abs() < 0.03, "{d:?}");
            assert!(*k < 100, "named after {k} samples");
        }
        assert_eq!(s.named(), Some(false), "all three still off");
        for j in [2, 3, 6] {
            let x = s.offset_of(JointId::new(j).unwrap()).unwrap();
            assert!((x - truth[j as usize - 1]).abs() < 0.01, "joint {j}: {x}");
        }
        // The two named beside the raised one are refined once each, after their time.
        let first_named = named.iter().map(|(k, _)| *k as u64).min().unwrap();
        assert_eq!(s.take_estimate(first_named + 9, 10), None, "too soon");
        let mut refined: Vec<u8> = std::iter::from_fn(|| s.take_estimate(10_000, 10))
            .map(|(j, x)| {
                assert!((x - truth[j.index()]).abs() < 0.01, "{j:?}: {x}");
                j.number()
            })
            .collect();
        refined.sort_unstable();
        assert_eq!(refined, [3, 6]);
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
            let mut s = OtherJoints::default();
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
