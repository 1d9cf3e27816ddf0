//! Maps a source's clock (the controller's seconds since start, Motive's camera ticks) to
//! CLOCK_MONOTONIC, as NTP's filters do: each message gives a pair (source time, arrival
//! time) whose difference is the clocks' offset plus a transport delay that is never
//! negative and usually near its minimum. The map follows the lower envelope of those
//! differences: the least delay within each `SEGMENT_S` of source time, over the last
//! `SEGMENTS` segments, fitted by a line whose slope is the drift. Fixed size, no
//! allocation; a source clock that jumps back or by more than `STEP_NS` (a restarted
//! controller) starts the map again.

use jointwatch_util::ring::Ring;

/// Source time per envelope segment, s.
pub(crate) const SEGMENT_S: f64 = 1.0;
/// Segments kept: the fit spans the last 16 s.
pub(crate) const SEGMENTS: usize = 16;
/// A jump of the offset beyond this restarts the map, ns.
pub(crate) const STEP_NS: f64 = 1e9;
/// The largest drift believed, ns per s (200 ppm: crystal clocks are within 100).
pub(crate) const MAX_DRIFT: f64 = 200_000.0;
/// Segments needed before a drift is fitted: until then the map is an offset only (the least
/// delay so far), since a slope over a second or two of jittery delays is mostly noise.
pub(crate) const MIN_SEGMENTS_FOR_DRIFT: usize = 4;

/// One source clock's map.
#[derive(Debug, Clone)]
pub(crate) struct ClockMap {
    /// The first pair: source time (s), arrival (ns).
    origin: Option<(f64, u64)>,
    /// The least delay in the current segment: (x, y), and where the segment began.
    current: (f64, f64),
    current_start: f64,
    /// Earlier segments' least delays, oldest first.
    minima: Ring<(f64, f64), SEGMENTS>,
    /// The fit: delay `y = c + e x` (ns, x in s since the origin).
    c: f64,
    e: f64,
    last_src: f64,
    restarts: u64,
    pairs: u64,
}

impl Default for ClockMap {
    fn default() -> Self {
        ClockMap {
            origin: None,
            current: (0.0, 0.0),
            current_start: 0.0,
            minima: Ring::default(),
            c: 0.0,
            e: 0.0,
            last_src: f64::NEG_INFINITY,
            restarts: 0,
            pairs: 0,
        }
    }
}

impl ClockMap {
    /// Takes one message's source time (s) and arrival (CLOCK_MONOTONIC ns).
    pub fn add(&mut self, src_s: f64, arrival_ns: u64) {
        if !src_s.is_finite() {
            return;
        }
        let Some((src0, arr0)) = self.origin else {
            self.start(src_s, arrival_ns);
            return;
        };
        let x = src_s - src0;
        let y = (arrival_ns as f64 - arr0 as f64) - x * 1e9;
        if src_s < self.last_src || (y - (self.c + self.e * x)).abs() > STEP_NS {
            self.restarts += 1;
            self.start(src_s, arrival_ns);
            return;
        }
        self.last_src = src_s;
        self.pairs += 1;
        if x - self.current_start >= SEGMENT_S {
            self.minima.push(self.current);
            self.current = (x, y);
            self.current_start = x;
            self.fit();
        } else if y < self.current.1 {
            self.current = (x, y);
            if self.minima.len() < MIN_SEGMENTS_FOR_DRIFT {
                self.fit();
            }
        }
    }

    fn start(&mut self, src_s: f64, arrival_ns: u64) {
        *self = ClockMap {
            restarts: self.restarts,
            pairs: self.pairs + 1,
            ..ClockMap::default()
        };
        self.origin = Some((src_s, arrival_ns));
        self.last_src = src_s;
    }

    /// Least squares through the minima of the finished segments (the current one's least
    /// delay is not known until it ends).
    fn fit(&mut self) {
        if self.minima.len() < MIN_SEGMENTS_FOR_DRIFT {
            // Offset only: the least delay seen.
            let least = self.minima.iter().chain(std::iter::once(&self.current));
            self.c = least.map(|p| p.1).fold(f64::INFINITY, f64::min);
            self.e = 0.0;
            return;
        }
        let n = self.minima.len();
        let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
        for &(x, y) in self.minima.iter() {
            sx += x;
            sy += y;
            sxx += x * x;
            sxy += x * y;
        }
        let n = n as f64;
        let d = n * sxx - sx * sx;
        if d.abs() < 1e-9 {
            self.c = sy / n;
            self.e = 0.0;
            return;
        }
        self.e = ((n * sxy - sx * sy) / d).clamp(-MAX_DRIFT, MAX_DRIFT);
        self.c = (sy - self.e * sx) / n;
    }

    /// The CLOCK_MONOTONIC instant (ns) of source time `src_s`; `None` before any pair.
    pub(crate) fn to_monotonic(&self, src_s: f64) -> Option<u64> {
        let (src0, arr0) = self.origin?;
        let x = src_s - src0;
        let t = arr0 as f64 + x * 1e9 + self.c + self.e * x;
        (t.is_finite() && t >= 0.0).then_some(t as u64)
    }

    /// The drift of the source clock against CLOCK_MONOTONIC, ppm (positive: it runs slow,
    /// its seconds take longer on CLOCK_MONOTONIC).
    pub fn drift_ppm(&self) -> f64 {
        self.e / 1e3
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::ChaCha8Rng;
    use rand_distr::{Distribution, Exp};

    #[test]
    fn the_map_finds_offset_and_drift_under_one_sided_delays() {
        // A source running 40 ppm fast, 8143 s ahead; delays of 50 us plus exponential
        // queueing of mean 300 us.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let queue = Exp::new(1.0 / 300e3).unwrap();
        let mut m = ClockMap::default();
        let t0 = 5_000_000_000u64;
        let src = |t_ns: u64| 8143.0 + (t_ns - t0) as f64 * 1e-9 * (1.0 + 40e-6);
        for k in 0..10_000u64 {
            let t = t0 + k * 2_000_000;
            let arrival = t + 50_000 + queue.sample(&mut rng) as u64;
            m.add(src(t), arrival);
        }
        assert!((m.drift_ppm() + 40.0).abs() < 2.0, "{}", m.drift_ppm());
        // A source time maps to its true instant plus about the least delay (50 us).
        let t = t0 + 19_000_000_000;
        let err = m.to_monotonic(src(t)).unwrap() as f64 - t as f64;
        assert!((err - 50e3).abs() < 30e3, "{err} ns");
        assert_eq!(m.restarts, 0);
    }

    #[test]
    fn a_restarted_source_starts_the_map_again() {
        let mut m = ClockMap::default();
        for k in 0..1000u64 {
            m.add(100.0 + k as f64 * 0.002, 1_000_000_000 + k * 2_000_000);
        }
        // The controller restarted: its clock begins again near zero.
        m.add(0.5, 3_000_000_000);
        assert_eq!(m.restarts, 1);
        assert_eq!(m.to_monotonic(0.5), Some(3_000_000_000));
        assert!(ClockMap::default().to_monotonic(1.0).is_none());
    }
}
