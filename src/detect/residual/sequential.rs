//! The sequential test (docs/detection.md, "A sequential test"): for each joint and each offset
//! size of a grid, both signs, Page's CUSUM on the sample's log-likelihood ratio of that offset
//! against none, `delta * s_j - delta^2 * i_j / 2` (with `s_j = J_j^T W r`, `i_j = J_j^T W J_j`
//! from [`super::Projection`]). Each statistic is the evidence, in nats, that the offset began
//! at the best onset since the last time it was zero; the largest over the grid stands for
//! the unknown size. A CUSUM attains Lorden's bound on the detection delay, `ln(gamma) / I`,
//! for the size it is tuned to, and a grid of sizes a factor of 1.25 apart loses at most 1% between
//! them. Sizes below what the cell's wander allows ([`super::wander`]) are held at zero. O(1)
//! per sample (6 x 2 x [`SIZES_DEG`] updates), no allocation.

use super::Projection;

/// The offset sizes tested, deg (each with both signs): 0.016 deg to 1.1 deg, each 1.25 times
/// the last. A CUSUM tuned to `b` gains `2ab - b^2` of the `a^2` an offset `a` offers; a
/// factor of 1.25 between neighbours keeps that above 99%, so the joint whose offset it is
/// keeps the lead a neighbouring joint's better-fitting size could otherwise take from it.
/// The two below [`ALWAYS_ON_DEG`] are on only where the cell's measured wander allows.
pub const SIZES_DEG: [f64; 20] = [
    0.016, 0.02, 0.025, 0.03125, 0.039, 0.0488, 0.061, 0.0763, 0.0954, 0.1192, 0.149, 0.1863,
    0.2328, 0.291, 0.3638, 0.4547, 0.5684, 0.7105, 0.8882, 1.1102,
];

/// The smallest size every cell's statistics are tuned to, deg, whatever its wander: the
/// grid's smallest before the wander was measured, free of false events on every emulated
/// cell, the loaded arms' wrists (whose one-joint fits wander by up to 0.0093 deg) included.
pub const ALWAYS_ON_DEG: f64 = 0.025;

/// The smallest grid size tuned to where sizes from `smallest_deg` are allowed (and every
/// size from [`ALWAYS_ON_DEG`]).
pub fn smallest_tuned_deg(smallest_deg: f64) -> f64 {
    let from = smallest_deg.min(ALWAYS_ON_DEG) * (1.0 - 1e-9);
    SIZES_DEG
        .iter()
        .copied()
        .find(|&d| d >= from)
        .unwrap_or(ALWAYS_ON_DEG)
}

/// Statistics per joint: each size with either sign.
const PER_JOINT: usize = 2 * SIZES_DEG.len();

/// The threshold, nats, for `false_alarms_per_8h` false alarms in eight hours at `rate_hz`
/// samples a second across six joints and the grid's statistics: a CUSUM's mean time between
/// false alarms is at least `e^h` samples (Lorden), shared out among the `6 x 2 x sizes`
/// statistics by a union bound.
pub(crate) fn threshold_nats(false_alarms_per_8h: f64, rate_hz: f64) -> f64 {
    let samples_per_8h = 8.0 * 3600.0 * rate_hz.max(1.0);
    (samples_per_8h * (6 * PER_JOINT) as f64 / false_alarms_per_8h.max(1e-9)).ln()
}

/// The false alarms the sequential test is set for, per eight hours (all joints together).
pub(crate) const FALSE_ALARMS_PER_8H: f64 = 1.0;

/// The share of raises that may name the wrong joint.
pub(crate) const WRONG_ISOLATION: f64 = 1e-3;

/// The margin, nats, by which the raised joint's evidence must beat every other joint's: the
/// difference of two joints' statistics is the log-likelihood ratio of one offset against the
/// other, which passes `m` under the other with probability at most `e^-m`; five rivals.
pub(crate) fn isolation_margin_nats(wrong_isolation: f64) -> f64 {
    (5.0 / wrong_isolation.clamp(1e-12, 1.0)).ln()
}

/// The stream's sample rate, from its sample times (the threshold depends on it): a running
/// mean of the intervals, ignoring gaps. Until it has seen [`RATE_SAMPLES`] intervals it takes
/// 1 kHz, the fastest stream a cell runs (a higher threshold: fewer false alarms, not more).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct StreamRate {
    last_ns: u64,
    mean_interval_ns: f64,
    intervals: u32,
}

/// Intervals seen before the measured rate is trusted.
pub(crate) const RATE_SAMPLES: u32 = 50;

impl StreamRate {
    /// Takes a sample time.
    #[inline]
    pub(crate) fn observe(&mut self, t_ns: u64) {
        let dt = t_ns.saturating_sub(self.last_ns) as f64;
        // A gap (a pause, a restart) is no interval of the stream.
        let gap = self.intervals > 0 && dt > 10.0 * self.mean_interval_ns;
        if self.last_ns > 0 && dt > 0.0 && !gap {
            let n = f64::from(self.intervals.min(1000) + 1);
            self.mean_interval_ns += (dt - self.mean_interval_ns) / n;
            self.intervals = self.intervals.saturating_add(1);
        }
        self.last_ns = t_ns;
    }

    /// Whether enough intervals were seen for [`Self::hz`] to be the stream's.
    pub(crate) fn is_known(&self) -> bool {
        self.intervals >= RATE_SAMPLES && self.mean_interval_ns > 0.0
    }

    /// Samples a second.
    pub fn hz(&self) -> f64 {
        if self.intervals < RATE_SAMPLES || self.mean_interval_ns <= 0.0 {
            1000.0
        } else {
            1e9 / self.mean_interval_ns
        }
    }
}

/// What the test says after a sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Evidence {
    /// Per joint, the largest statistic over the grid, nats.
    pub nats: [f64; 6],
}

/// The longest run a statistic counts, samples (4 s at 250 Hz): the history the isolation
/// looks back over ([`History`]).
pub(crate) const MAX_RUN: u32 = 1024;

/// The last [`MAX_RUN`] samples' projections as running totals, so that the sum over any
/// recent run is one subtraction: what the isolation fits each joint's offset size on, and
/// each pair's (the projections carry the pairs' cross terms).
#[derive(Debug, Clone)]
pub(crate) struct History {
    /// [`MAX_RUN`] + 1 totals, on the heap (too large for a worker thread's stack).
    totals: Box<[Projection]>,
    /// Slot of the newest total, and how many are valid.
    head: usize,
    len: usize,
}

impl Default for History {
    fn default() -> Self {
        History {
            totals: vec![Projection::default(); MAX_RUN as usize + 1].into_boxed_slice(),
            head: 0,
            len: 1,
        }
    }
}

impl History {
    /// Adds a sample.
    #[inline]
    pub fn push(&mut self, p: &Projection) {
        let mut t = self.totals[self.head];
        t.add(p);
        self.head = (self.head + 1) % self.totals.len();
        self.totals[self.head] = t;
        self.len = (self.len + 1).min(self.totals.len());
    }

    /// The sum over the last `n` samples (at most those held).
    pub fn last(&self, n: usize) -> Projection {
        let n = n.min(self.len - 1);
        let k = self.totals.len();
        let mut s = self.totals[self.head];
        s.sub(&self.totals[(self.head + k - n) % k]);
        s
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.totals[0] = Projection::default();
        (self.head, self.len) = (0, 1);
    }

    /// The run of the last samples (at most `within`, at most those held) over which the
    /// log-likelihood ratio of an offset `deg` on joint `j` against none sums to the most:
    /// the samples since a CUSUM of that offset, started `within` samples ago, was last zero
    /// (its statistic is that sum; of equal sums, the shortest run, as the CUSUM's last zero).
    pub(crate) fn best_run(&self, j: usize, deg: f64, within: usize) -> usize {
        let k = self.totals.len();
        let newest = &self.totals[self.head];
        let (mut best, mut best_nats) = (0, 0.0);
        for n in 1..=within.min(self.len - 1) {
            let old = &self.totals[(self.head + k - n) % k];
            let nats = deg * (newest.s[j] - old.s[j]) - 0.5 * deg * deg * (newest.i[j] - old.i[j]);
            if nats > best_nats {
                (best, best_nats) = (n, nats);
            }
        }
        best
    }
}

/// The log-likelihood, nats, of an offset on joint `j` of the size that fits `p` best (the
/// sum of a run of samples' projections) against none: `s_j^2 / (2 i_j)`.
#[inline]
pub(crate) fn fitted_nats(p: &Projection, j: usize) -> f64 {
    if p.i[j] > 0.0 {
        p.s[j] * p.s[j] / (2.0 * p.i[j])
    } else {
        0.0
    }
}

impl Evidence {
    /// The joint (0-based) with the most evidence, and its evidence.
    pub fn best(&self) -> (usize, f64) {
        (0..6).fold((0, f64::NEG_INFINITY), |(bj, bn), j| {
            if self.nats[j] > bn {
                (j, self.nats[j])
            } else {
                (bj, bn)
            }
        })
    }
}

/// The CUSUMs of six joints over the size grid. Their run lengths (the onsets) are not
/// kept per sample: the one that matters, past the threshold, is found in the history
/// ([`History::best_run`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct SequentialTest {
    g: [[f64; PER_JOINT]; 6],
    /// Per statistic, 1 where it is tuned to a size the cell allows, else 0.
    on: [f64; PER_JOINT],
}

impl Default for SequentialTest {
    fn default() -> Self {
        let mut t = SequentialTest {
            g: [[0.0; PER_JOINT]; 6],
            on: [0.0; PER_JOINT],
        };
        t.allow_sizes_from(None);
        t
    }
}

/// The signed size of each statistic: each size with either sign.
const SIGNED: [f64; PER_JOINT] = {
    let mut out = [0.0; PER_JOINT];
    let mut k = 0;
    while k < PER_JOINT {
        let d = SIZES_DEG[k / 2];
        out[k] = if k % 2 == 0 { d } else { -d };
        k += 1;
    }
    out
};

/// Half the square of each statistic's size (the information term's factor).
const HALF_SQUARED: [f64; PER_JOINT] = {
    let mut out = [0.0; PER_JOINT];
    let mut k = 0;
    while k < PER_JOINT {
        out[k] = 0.5 * SIGNED[k] * SIGNED[k];
        k += 1;
    }
    out
};

impl SequentialTest {
    /// Takes one sample's projections; returns the evidence after it. Each statistic is held
    /// at most at `cap` nats: evidence beyond what a decision needs would only delay seeing
    /// that an offset went away or moved to another joint (a statistic falls by about the
    /// information of a sample per sample once its offset is gone). Always inlined, so that
    /// the engine's AVX2 copy of its step ([`crate::engine::RobotEngine::process`])
    /// runs it in wide registers too.
    #[inline(always)]
    pub fn update(&mut self, p: &Projection, cap: f64) -> Evidence {
        let mut e = Evidence::default();
        for j in 0..6 {
            let (s, i) = (p.s[j], p.i[j]);
            // A plain pass the compiler vectorises, then the largest.
            let (g, on) = (&mut self.g[j], &self.on);
            for k in 0..PER_JOINT {
                g[k] = (g[k] + SIGNED[k] * s - HALF_SQUARED[k] * i).clamp(0.0, cap) * on[k];
            }
            // The largest, four lanes at a time (which one it is only matters past the
            // threshold: [`Self::largest`]).
            let mut lanes = [0.0f64; 4];
            for chunk in g.chunks_exact(4) {
                for (l, v) in lanes.iter_mut().zip(chunk) {
                    *l = l.max(*v);
                }
            }
            e.nats[j] = lanes.iter().copied().fold(0.0, f64::max);
        }
        e
    }

    /// The signed size, deg, of joint `j`'s (0-based) largest statistic.
    pub fn largest(&self, j: usize) -> f64 {
        let g = &self.g[j];
        let k = (0..PER_JOINT).fold(0, |b, k| if g[k] > g[b] { k } else { b });
        SIGNED[k]
    }

    /// Forgets all evidence (a new producer, a restarted source, a fault cleared).
    pub fn reset(&mut self) {
        self.g = [[0.0; PER_JOINT]; 6];
    }

    /// Tunes the statistics to the sizes from `smallest_deg` up (never below the grid's, and
    /// [`ALWAYS_ON_DEG`] and up always); `None`: from [`ALWAYS_ON_DEG`]. A size turned off
    /// loses its evidence.
    pub(crate) fn allow_sizes_from(&mut self, smallest_deg: Option<f64>) {
        let from = smallest_tuned_deg(smallest_deg.unwrap_or(ALWAYS_ON_DEG));
        for k in 0..PER_JOINT {
            self.on[k] = f64::from(u8::from(SIZES_DEG[k / 2] >= from));
            for g in &mut self.g {
                g[k] *= self.on[k];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, StandardNormal};

    /// A joint's whitened sample: `s = i * delta + sqrt(i) * n`, `n ~ N(0, 1)`.
    fn sample(rng: &mut impl Rng, info: &[f64; 6], delta: &[f64; 6]) -> Projection {
        let mut p = Projection::default();
        for j in 0..6 {
            let n: f64 = StandardNormal.sample(rng);
            p.s[j] = info[j] * delta[j] + info[j].sqrt() * n;
            p.i[j] = info[j];
        }
        p
    }

    /// Samples until the evidence first passes `h` (at most `limit`).
    fn run_length(
        rng: &mut impl Rng,
        info: &[f64; 6],
        delta: &[f64; 6],
        h: f64,
        limit: usize,
    ) -> usize {
        let mut t = SequentialTest::default();
        for n in 1..=limit {
            if t.update(&sample(rng, info, delta), f64::INFINITY).best().1 > h {
                return n;
            }
        }
        limit
    }

    /// The onset found in the history is the CUSUM's own: the samples since its statistic was
    /// last zero, for runs shorter than the history and for a test started part-way into it.
    #[test]
    fn the_onset_in_the_history_is_where_the_cusum_was_last_zero() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(31);
        let info = [200.0, 150.0, 120.0, 40.0, 30.0, 20.0];
        for (delta, start) in [(0.0, 0usize), (0.03, 0), (-0.05, 300), (0.1, 2000)] {
            let mut d = [0.0; 6];
            d[2] = delta;
            let mut history = History::default();
            let deg = 0.0488;
            let (mut g, mut run, mut checked) = (0.0f64, 0usize, 0);
            for n in 0..3000 {
                let p = sample(&mut rng, &info, &d);
                history.push(&p);
                if n < start {
                    continue;
                }
                g = (g + deg * p.s[2] - 0.5 * deg * deg * p.i[2]).max(0.0);
                run = if g > 0.0 { run + 1 } else { 0 };
                if run < MAX_RUN as usize {
                    let got = history.best_run(2, deg, n + 1 - start);
                    assert_eq!(got, run, "{delta} deg from {start}, sample {n}");
                    checked += 1;
                }
            }
            assert!(checked > 500, "{checked}");
        }
    }

    /// On healthy white noise, false alarms come no more often than the threshold promises:
    /// at a threshold set for one false alarm per 20,000 samples, the mean run length
    /// before one is at least that (Lorden's bound with the union over the statistics is
    /// conservative).
    #[test]
    fn false_alarms_are_no_more_frequent_than_the_threshold_says() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(29);
        // 0.1 deg gives 1 nat per sample on every joint: information 200 deg^-2.
        let info = [200.0; 6];
        // One per 20,000 samples: rate and duration chosen so.
        let h = threshold_nats(1.0, 20_000.0 / (8.0 * 3600.0));
        let runs: Vec<usize> = (0..40)
            .map(|_| run_length(&mut rng, &info, &[0.0; 6], h, 200_000))
            .collect();
        let mean = runs.iter().sum::<usize>() as f64 / runs.len() as f64;
        eprintln!("healthy: mean run length {mean:.0} samples at h = {h:.2} nats");
        assert!(
            mean >= 20_000.0,
            "mean run length {mean} at h = {h:.2} nats"
        );
    }

    /// An offset of a size on the grid, or between two sizes, is detected within twice the
    /// delay of the CUSUM that knows the joint and the size (the oracle), on the same samples,
    /// and on its joint.
    #[test]
    fn an_offset_is_detected_close_to_the_oracles_delay_on_its_joint() {
        let h = threshold_nats(1.0, 250.0);
        let info = [200.0, 150.0, 120.0, 40.0, 30.0, 20.0];
        for (joint, delta) in [(1usize, 0.1), (3, -0.07), (0, 0.035), (5, 0.25)] {
            let mut d = [0.0; 6];
            d[joint] = delta;
            let (mut ours, mut oracle, mut right) = (Vec::new(), Vec::new(), 0);
            let mut rng = rand::rngs::StdRng::seed_from_u64(7 + joint as u64);
            for _ in 0..60 {
                let samples: Vec<Projection> =
                    (0..20_000).map(|_| sample(&mut rng, &info, &d)).collect();
                let mut t = SequentialTest::default();
                let (at, best) = samples
                    .iter()
                    .enumerate()
                    .map(|(n, p)| (n, t.update(p, 2.0 * h).best()))
                    .find(|(_, (_, nats))| *nats > h)
                    .unwrap();
                right += usize::from(best.0 == joint);
                ours.push(at + 1);
                // The oracle: one CUSUM, the true joint and size, the threshold of one statistic
                // per joint.
                let h1 = threshold_nats(1.0, 250.0) - (PER_JOINT as f64).ln();
                let mut g = 0.0f64;
                let n = samples
                    .iter()
                    .position(|p| {
                        g = (g + delta * p.s[joint] - 0.5 * delta * delta * p.i[joint]).max(0.0);
                        g > h1
                    })
                    .unwrap();
                oracle.push(n + 1);
            }
            ours.sort_unstable();
            oracle.sort_unstable();
            let (m, o) = (ours[30] as f64, oracle[30] as f64);
            eprintln!(
                "joint {} {delta} deg: median {m} samples, oracle {o}, right joint {right}/60",
                joint + 1
            );
            assert!(
                m <= 2.0 * o,
                "joint {} {delta} deg: median {m} vs oracle {o}",
                joint + 1
            );
            assert!(
                right >= 57,
                "joint {} {delta} deg: right joint {right} of 60",
                joint + 1
            );
        }
    }
}
