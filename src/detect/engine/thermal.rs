//! What the joint temperatures say about the links' growth: the tracked growth against the
//! joints' mean temperature, fitted as a straight line while the arm runs, so that a tracker
//! resumed on an arm warmer or colder than when its state was saved starts from the growth the
//! temperature now implies instead of the saved one.
//!
//! The line is the cell's own: the controller reports its joints' temperatures (drives and
//! gears), not the links', and how far the links follow them is not published, so no factor
//! is assumed; the slope is only given once the recorded temperatures span enough to fix it.
//! The temperature is averaged over the growth's own window before it is paired with the
//! growth estimate, so that both lag the arm alike. Fixed size, no allocation.

use serde::{Deserialize, Serialize};

/// The spread of the mean temperature (standard deviation, K) the fit needs before it gives
/// a slope: below it the growth's own noise (a few 1e-6) would dominate the slope.
pub(crate) const MIN_SPREAD_K: f64 = 1.0;
/// The fit's window, in updates of the tracker (64 samples each: about eight hours at
/// 250 Hz): long against a warm-up, so that a warm-up's rise stays in it while the arm then
/// runs warm for hours.
const FIT_UPDATES: f64 = 112_500.0;

/// The temperature averaged over the growth's window, and the line of growth against it.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GrowthByTemperature {
    /// The exponentially weighted mean temperature (its sum and weight), over the growth's
    /// window.
    lagged: (f64, f64),
    /// Exponentially weighted sums over the fit's window: weight, t, g, t*t, t*g (t taken
    /// about `origin_c` to keep the sums well conditioned).
    sums: [f64; 5],
    /// The temperature the sums are taken about (the first one seen), deg C.
    origin_c: f64,
}

impl GrowthByTemperature {
    /// Takes one sample's mean joint temperature into the lagged mean; `keep` is the growth
    /// window's weight kept per sample.
    #[inline]
    pub(crate) fn take_temperature(&mut self, mean_c: f64, keep: f64) {
        if self.lagged.1 == 0.0 && self.sums[0] == 0.0 {
            self.origin_c = mean_c;
        }
        self.lagged = (self.lagged.0 * keep + mean_c, self.lagged.1 * keep + 1.0);
    }

    /// The mean temperature over the growth's window, once one was seen.
    pub(crate) fn lagged_c(&self) -> Option<f64> {
        (self.lagged.1 > 0.0).then(|| self.lagged.0 / self.lagged.1)
    }

    /// Pairs the growth estimate now with the lagged temperature (an update of the tracker).
    #[inline]
    pub(crate) fn take_growth(&mut self, growth: f64) {
        let Some(t) = self.lagged_c() else {
            return;
        };
        let t = t - self.origin_c;
        let keep = 1.0 - 1.0 / FIT_UPDATES;
        let add = [1.0, t, growth, t * t, t * growth];
        for (s, a) in self.sums.iter_mut().zip(add) {
            *s = *s * keep + a;
        }
    }

    /// The fitted growth per K, once the temperatures seen spread by `MIN_SPREAD_K`.
    pub fn slope_per_k(&self) -> Option<f64> {
        let [w, t, g, tt, tg] = self.sums;
        if w < 2.0 {
            return None;
        }
        let (mt, mg) = (t / w, g / w);
        let var = tt / w - mt * mt;
        let slope = (tg / w - mt * mg) / var;
        (var >= MIN_SPREAD_K * MIN_SPREAD_K && slope.is_finite()).then_some(slope)
    }

    /// The growth the fitted line puts at `mean_c`, given the growth `now` at the lagged
    /// temperature: `now + slope (mean_c - lagged)`; `None` until there is a slope and a
    /// lagged temperature.
    pub(crate) fn growth_at(&self, mean_c: f64, now: f64) -> Option<f64> {
        Some(now + self.slope_per_k()? * (mean_c - self.lagged_c()?))
    }

    /// Starts the lagged mean again at `mean_c` (a resumed tracker's first temperature), the
    /// fit kept.
    pub(crate) fn restart_lag_at(&mut self, mean_c: f64) {
        self.lagged = (mean_c, 1.0);
    }

    /// Whether the numbers are all finite (a saved state read back).
    pub fn is_finite(&self) -> bool {
        self.lagged.0.is_finite()
            && self.lagged.1.is_finite()
            && self.origin_c.is_finite()
            && self.sums.iter().all(|v| v.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A warm-up whose growth is 3e-5 per K of the mean joint temperature (plus the tracker's
    /// noise): the slope is found once the temperature has spread, not before, and the growth
    /// at another temperature follows the line.
    #[test]
    fn the_slope_is_found_once_the_temperature_spreads() {
        let mut f = GrowthByTemperature::default();
        let keep = 1.0 - 1.0 / 1875.0;
        let mut noise = 0.37_f64;
        for update in 0..20_000 {
            let t = 25.0 + 12.0 * (1.0 - (-(update as f64) / 3000.0).exp());
            for _ in 0..8 {
                f.take_temperature(t, keep);
            }
            if update == 20 {
                assert_eq!(f.slope_per_k(), None, "too early");
            }
            noise = (noise * 7919.0).fract();
            let lagged = f.lagged_c().unwrap();
            f.take_growth(3e-5 * (lagged - 25.0) + 2e-6 * (noise - 0.5));
        }
        let slope = f.slope_per_k().unwrap();
        assert!((slope - 3e-5).abs() < 1e-6, "{slope}");
        let now = 3e-5 * (f.lagged_c().unwrap() - 25.0);
        let at_30 = f.growth_at(30.0, now).unwrap();
        assert!((at_30 - 1.5e-4).abs() < 1e-5, "{at_30}");
    }

    #[test]
    fn a_constant_temperature_gives_no_slope() {
        let mut f = GrowthByTemperature::default();
        for k in 0..10_000 {
            f.take_temperature(31.0, 0.99);
            f.take_growth(1e-4 + 1e-6 * f64::from(k % 3));
        }
        assert_eq!(f.slope_per_k(), None);
        assert_eq!(f.growth_at(35.0, 1e-4), None);
    }
}
