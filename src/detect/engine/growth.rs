//! The links' slow uniform growth as the arm warms, tracked online: thermal growth is, to
//! first order, one scale on every link length (a, d), which moves the tool along its
//! position from the base and turns nothing, a direction no single joint's offset takes.
//! Each healthy sample gives the whitened least-squares step of that scale from its residual
//! against the chain as currently grown; the steps are averaged over an exponential window
//! (by their information), and the chain is grown by the estimate every
//! [`UPDATE_EVERY`] samples. Fixed size, no allocation.
//!
//! A joint offset is never taken in. While the decision is healthy every sample counts; while
//! the reference test suspects a fault not yet raised, none does (the window is long, minutes,
//! against the milliseconds a fault takes to be raised); while a fault is raised on a joint,
//! each sample gives only the scale's information orthogonal to that joint's column (the
//! scale and that joint's offset estimated together), so the arm's growth goes on being
//! followed under a fault of any size and length and the fault is not absorbed.

/// The window the tracker averages over, samples (a minute at 250 Hz): long against the
/// milliseconds a fault takes to be raised, short against a warm-up's tens of minutes.
pub const TIME_CONSTANT_SAMPLES: f64 = 15_000.0;
/// Samples between two updates of the chain's lengths.
pub const UPDATE_EVERY: u32 = 64;
/// The largest growth the tracker takes (a 40 K rise of aluminium is 9.2e-4).
pub const MAX_SCALE: f64 = 2e-3;

/// Which of a sample's growth information the tracker takes, by the decision on the sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GrowthGate {
    /// Nothing raised or suspected: all of it.
    Healthy,
    /// A fault raised on this joint (index 0..6): the part its offset cannot explain.
    Raised(usize),
    /// A fault suspected, not yet raised: none.
    Hold,
}

/// The tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GrowthTracker {
    /// The scale the chain is grown by.
    scale: f64,
    /// Exponentially weighted sums of each sample's `g^T W r` and `g^T W g`.
    num: f64,
    den: f64,
    /// The weight kept per sample.
    keep: f64,
    since_update: u32,
}

impl GrowthTracker {
    /// A tracker averaging over about `time_constant_samples` samples.
    pub fn new(time_constant_samples: f64) -> Self {
        GrowthTracker {
            scale: 0.0,
            num: 0.0,
            den: 0.0,
            keep: 1.0 - 1.0 / time_constant_samples.max(1.0),
            since_update: 0,
        }
    }

    /// The scale tracked.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Takes one healthy sample's terms `[g^T W r, g^T W g]` (its residual against the chain
    /// grown by [`Self::scale`]); returns the new scale when the chain is to be grown by it.
    #[inline]
    pub fn take(&mut self, [gr, gg]: [f64; 2]) -> Option<f64> {
        if !(gr.is_finite() && gg.is_finite()) || gg <= 0.0 {
            return None;
        }
        // The sample's estimate of the whole scale is the current one plus its step: keep
        // the information-weighted mean of those estimates.
        self.num = self.keep * self.num + gr + gg * self.scale;
        self.den = self.keep * self.den + gg;
        self.since_update += 1;
        if self.since_update < UPDATE_EVERY {
            return None;
        }
        self.since_update = 0;
        self.scale = (self.num / self.den).clamp(-MAX_SCALE, MAX_SCALE);
        Some(self.scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_steady_growth_is_found_and_noise_averages_out() {
        use rand::rngs::ChaCha8Rng;
        use rand::{RngExt, SeedableRng};
        let mut t = GrowthTracker::new(2000.0);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let truth = 2.5e-4;
        // g^T W g of a metre-long arm against 0.2 mm noise: about (1000 mm / 0.2 mm)^2.
        let gg: f64 = 2.5e7;
        for _ in 0..20_000 {
            // The residual holds what the chain has not grown yet, plus noise.
            let noise = rng.random_range(-1.0..1.0) * gg.sqrt();
            let _ = t.take([gg * (truth - t.scale()) + noise, gg]);
        }
        assert!((t.scale() - truth).abs() < 5e-6, "{}", t.scale());
        // Nonsense is not taken.
        assert_eq!(t.take([f64::NAN, gg]), None);
        assert_eq!(t.take([1.0, 0.0]), None);
    }
}
