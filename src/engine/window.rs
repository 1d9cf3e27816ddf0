//! A fixed-capacity ring of the latest measurements of one robot: no allocation after start.

use super::sample::Measurement;

/// The last up to `N` measurements, oldest first when iterated.
#[derive(Debug, Clone)]
pub struct PoseWindow<const N: usize> {
    buf: [Measurement; N],
    head: usize,
    len: usize,
}

impl<const N: usize> Default for PoseWindow<N> {
    fn default() -> Self {
        PoseWindow {
            buf: [Measurement::ZERO; N],
            head: 0,
            len: 0,
        }
    }
}

impl<const N: usize> PoseWindow<N> {
    /// Capacity.
    pub const CAPACITY: usize = N;

    /// Adds a measurement, dropping the oldest when full.
    #[inline]
    pub fn push(&mut self, m: Measurement) {
        self.buf[self.head] = m;
        self.head = (self.head + 1) % N;
        self.len = (self.len + 1).min(N);
    }

    /// Number of measurements held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Forgets everything (a restarted producer).
    pub fn clear(&mut self) {
        self.len = 0;
        self.head = 0;
    }

    /// The newest measurement.
    pub fn latest(&self) -> Option<&Measurement> {
        (self.len > 0).then(|| &self.buf[(self.head + N - 1) % N])
    }

    /// The newest `k` measurements (fewer if the window holds fewer), oldest first.
    pub fn last(&self, k: usize) -> impl Iterator<Item = &Measurement> {
        let k = k.min(self.len);
        let start = (self.head + N - k) % N;
        (0..k).map(move |i| &self.buf[(start + i) % N])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_newest_in_order() {
        let mut w = PoseWindow::<3>::default();
        assert!(w.latest().is_none());
        for seq in 1..=5 {
            w.push(Measurement {
                seq,
                ..Measurement::ZERO
            });
        }
        assert_eq!(w.len(), 3);
        assert_eq!(w.latest().unwrap().seq, 5);
        let seqs: Vec<u64> = w.last(10).map(|m| m.seq).collect();
        assert_eq!(seqs, vec![3, 4, 5]);
        let seqs: Vec<u64> = w.last(2).map(|m| m.seq).collect();
        assert_eq!(seqs, vec![4, 5]);
        w.clear();
        assert!(w.is_empty());
    }
}
