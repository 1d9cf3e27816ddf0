//! How far a healthy cell's one-joint offset fits wander, and so the smallest offset the
//! sequential test may tune a statistic to on each joint. A commissioned cell's joint zeros
//! are known only to its calibration's accuracy: as the program moves through the workspace,
//! the residual carries a bias that each joint's fit reads as an offset of a few thousandths of
//! a degree. A CUSUM tuned to `b` gains on a bias `mu` once `mu > b / 2`, so the sizes below
//! `FLOOR_OVER_WANDER` times the largest bias measured are off.
//! Commissioning measures it ([`crate::commission`]); the running engine goes on
//! measuring it while healthy and only ever raises it.

use serde::{Deserialize, Serialize};

use super::Projection;

/// A block a joint's offset is fitted on, ns of sensor time.
pub(crate) const BLOCK_NS: u64 = 2_000_000_000;

/// Blocks that wait before they count (10 s of samples): an offset whose onset falls in them
/// is raised before they count, and a raise discards them, so a fault is not measured as
/// wander.
pub(crate) const WAITING_BLOCKS: usize = 5;

/// The smallest size the statistics are tuned to, over the largest bias measured: 2 (a CUSUM
/// tuned to `b` gains on a bias past `b / 2`) x 2 (commissioning sees about 60 blocks, eight
/// hours 14,400: for a bias spread like a normal variable, the largest of those is about 4
/// standard deviations, of 60 about 2.4; 1.7, rounded up) x 1.5 (a margin).
pub(crate) const FLOOR_OVER_WANDER: f64 = 6.0;

/// The largest bias measured online decays by half in this many blocks (one hour), down to
/// the commissioned one: a bias seen once, in a workspace the program has left, does not
/// keep the smallest sizes off for good.
pub(crate) const HALF_LIFE_BLOCKS: f64 = 1800.0;

/// A block's bias on one joint, deg: its fitted offset less twice its standard error (what
/// the noise alone explains), or none.
pub(crate) fn block_bias(block: &Projection, j: usize) -> f64 {
    let i = block.i[j];
    if i <= 0.0 {
        return 0.0;
    }
    ((block.s[j] / i).abs() - 2.0 / i.sqrt()).max(0.0)
}

/// What is known of a cell's wander, per joint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WanderMeasure {
    /// The largest bias a 2-s block's fit showed, deg: it sets the smallest size tuned to.
    pub(crate) largest_deg: [f64; 6],
}

impl WanderMeasure {
    /// None measured.
    pub const NONE: WanderMeasure = WanderMeasure {
        largest_deg: [0.0; 6],
    };

    /// Each joint's largest bias, deg to 4 places, joined by `sep`.
    pub fn largest_text(&self, sep: &str) -> String {
        let each: Vec<String> = self.largest_deg.iter().map(|d| format!("{d:.4}")).collect();
        each.join(sep)
    }

    /// The smallest offset size, deg, the statistics may be tuned to: `FLOOR_OVER_WANDER`
    /// times the largest bias of any joint (a bias on one joint's column leaks into its
    /// neighbours' fits where their columns overlap, as joints 4 and 6 do when the wrist is
    /// near straight).
    pub fn smallest_size_deg(&self) -> f64 {
        FLOOR_OVER_WANDER * self.largest_deg.iter().copied().fold(0.0, f64::max)
    }
}

/// The wander of each joint, from the commissioned one up, and the blocks that are being
/// summed or wait to count.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Wander {
    /// The commissioned wander; `None`: not measured (the smallest sizes stay off).
    commissioned: Option<WanderMeasure>,
    largest: [f64; 6],
    block: Projection,
    block_start_ns: u64,
    waiting: [[f64; 6]; WAITING_BLOCKS],
    waiting_len: usize,
}

impl Wander {
    /// From a commissioned cell's wander (none: the smallest sizes stay off and nothing is
    /// measured).
    pub fn new(commissioned: Option<WanderMeasure>) -> Self {
        let c = commissioned.unwrap_or(WanderMeasure::NONE);
        Wander {
            commissioned,
            largest: c.largest_deg,
            block: Projection::default(),
            block_start_ns: 0,
            waiting: [[0.0; 6]; WAITING_BLOCKS],
            waiting_len: 0,
        }
    }

    /// A measurement from nothing (commissioning's, on its own recording).
    pub fn measuring() -> Self {
        Wander::new(Some(WanderMeasure::NONE))
    }

    /// Takes a healthy sample's projections at its sensor time. True when a block came to
    /// count (the wander may have changed).
    #[inline]
    pub fn take(&mut self, p: &Projection, sensor_time_ns: u64) -> bool {
        // An arm not commissioned carries its model's whole error: nothing to measure.
        if self.commissioned.is_none() {
            return false;
        }
        if self.block_start_ns == 0 || sensor_time_ns < self.block_start_ns {
            self.block_start_ns = sensor_time_ns.max(1);
        }
        self.block.add(p);
        if sensor_time_ns - self.block_start_ns < BLOCK_NS {
            return false;
        }
        let bias: [f64; 6] = std::array::from_fn(|j| block_bias(&self.block, j));
        (self.block, self.block_start_ns) = (Projection::default(), sensor_time_ns);
        if self.waiting_len < WAITING_BLOCKS {
            self.waiting[self.waiting_len] = bias;
            self.waiting_len += 1;
            return false;
        }
        let counted = self.waiting[0];
        self.waiting.copy_within(1.., 0);
        self.waiting[WAITING_BLOCKS - 1] = bias;
        self.count(&counted);
        true
    }

    /// Counts a block's biases into the largest (which decays meanwhile, never below the
    /// commissioned).
    fn count(&mut self, bias: &[f64; 6]) {
        let decay = 0.5f64.powf(1.0 / HALF_LIFE_BLOCKS);
        let c = self.commissioned.unwrap_or(WanderMeasure::NONE);
        for j in 0..6 {
            self.largest[j] = (self.largest[j] * decay).max(c.largest_deg[j]).max(bias[j]);
        }
    }

    /// A fault was raised: the blocks not yet counted may hold its onset.
    pub(crate) fn discard_waiting(&mut self) {
        (self.block, self.block_start_ns, self.waiting_len) = (Projection::default(), 0, 0);
    }

    /// Every block taken counts now (a healthy recording's end, as commissioning measures it).
    pub(crate) fn count_waiting(&mut self) {
        let waiting = self.waiting;
        for bias in &waiting[..self.waiting_len] {
            self.count(bias);
        }
        self.waiting_len = 0;
    }

    /// The wander as measured so far (none while not commissioned).
    pub fn measure(&self) -> WanderMeasure {
        WanderMeasure {
            largest_deg: self.largest,
        }
    }

    /// The smallest offset size, deg, the statistics may be tuned to
    /// ([`WanderMeasure::smallest_size_deg`]); `None` while the wander is not measured.
    pub fn smallest_size_deg(&self) -> Option<f64> {
        self.commissioned
            .map(|_| self.measure().smallest_size_deg())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sample with a bias `mu` deg on joint 5, no noise, each joint's information such
    /// that a block's standard error is 0.00005 deg.
    fn biased(mu: f64) -> Projection {
        let mut p = Projection::default();
        for j in 0..6 {
            p.i[j] = 1e6;
            p.s[j] = 1e6 * if j == 4 { mu } else { 0.0 };
        }
        p
    }

    /// A bias counts only once its block has waited; a raise discards the waiting ones; the
    /// largest decays towards the commissioned one, never below it.
    #[test]
    fn a_bias_counts_after_its_wait_and_a_raise_discards_it() {
        let commissioned = WanderMeasure {
            largest_deg: [0.001; 6],
        };
        let mut w = Wander::new(Some(commissioned));
        let step = 4_000_000; // 250 Hz
        let mut t = step;
        let mut run = |w: &mut Wander, mu: f64, seconds: u64| {
            for _ in 0..seconds * 250 {
                t += step;
                w.take(&biased(mu), t);
            }
        };
        // A 0.01 deg bias on joint 5 for 8 s: waiting, not counted; a raise discards it.
        run(&mut w, 0.01, 8);
        assert_eq!(w.measure().largest_deg[4], 0.001);
        w.discard_waiting();
        run(&mut w, 0.0, 20);
        assert_eq!(
            w.measure().largest_deg[4],
            0.001,
            "a discarded block counted"
        );
        // The same bias for 20 s with no raise counts, 10 s late.
        run(&mut w, 0.01, 20);
        let counted = w.measure().largest_deg[4];
        assert!(counted > 0.009, "{counted}");
        assert_eq!(w.smallest_size_deg().unwrap(), FLOOR_OVER_WANDER * counted);
        // Two hours healthy: back down towards the commissioned one, not below.
        run(&mut w, 0.0, 7200);
        let later = w.measure().largest_deg[4];
        assert!(later < counted / 3.0 && later >= 0.001, "{later}");
        // Not commissioned: no smallest size.
        assert!(Wander::new(None).smallest_size_deg().is_none());
    }
}
