//! The one fixed-capacity ring of the data path: the newest `N` values of a stream, held in an
//! array, no allocation. A push onto a full ring drops the oldest and hands it back. Indexing
//! counts from the oldest held (0) or, with [`Ring::back`], from the newest (0).

/// The newest `N` values pushed.
#[derive(Debug, Clone, Copy)]
pub struct Ring<T, const N: usize> {
    slots: [T; N],
    /// The slot the next push writes.
    head: usize,
    len: usize,
}

impl<T: Copy + Default, const N: usize> Default for Ring<T, N> {
    fn default() -> Self {
        Ring::filled(T::default())
    }
}

impl<T: Copy, const N: usize> Ring<T, N> {
    /// An empty ring whose slots hold `fill` until written.
    pub fn filled(fill: T) -> Self {
        const { assert!(N > 0, "a ring holds at least one value") };
        Ring {
            slots: [fill; N],
            head: 0,
            len: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn is_full(&self) -> bool {
        self.len == N
    }

    /// Forgets every value.
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Adds `v` as the newest; on a full ring the oldest is dropped and returned.
    #[inline]
    pub fn push(&mut self, v: T) -> Option<T> {
        let dropped = self.is_full().then(|| self.slots[self.head]);
        self.slots[self.head] = v;
        self.head = (self.head + 1) % N;
        self.len = (self.len + 1).min(N);
        dropped
    }

    /// Takes the oldest out.
    #[inline]
    pub fn pop_oldest(&mut self) -> Option<T> {
        let v = self.get(0).copied()?;
        self.len -= 1;
        Some(v)
    }

    /// The `i`-th oldest (0: the oldest held).
    #[inline]
    pub fn get(&self, i: usize) -> Option<&T> {
        (i < self.len).then(|| &self.slots[(self.head + N - self.len + i) % N])
    }

    /// The `k`-th newest (0: the newest).
    #[inline]
    pub fn back(&self, k: usize) -> Option<&T> {
        (k < self.len).then(|| &self.slots[(self.head + N - 1 - k) % N])
    }

    pub fn oldest(&self) -> Option<&T> {
        self.get(0)
    }

    /// The oldest, to change in place.
    pub fn oldest_mut(&mut self) -> Option<&mut T> {
        let i = (self.head + N - self.len) % N;
        (self.len > 0).then(|| &mut self.slots[i])
    }

    pub fn newest(&self) -> Option<&T> {
        self.back(0)
    }

    /// Oldest to newest.
    pub fn iter(&self) -> impl DoubleEndedIterator<Item = &T> + ExactSizeIterator {
        (0..self.len).map(|i| &self.slots[(self.head + N - self.len + i) % N])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_newest_n_are_held_in_order_and_a_full_ring_hands_back_the_oldest() {
        let mut r: Ring<u32, 3> = Ring::default();
        assert!(r.is_empty() && r.newest().is_none() && r.get(0).is_none());
        assert_eq!(r.push(1), None);
        assert_eq!(r.push(2), None);
        assert_eq!(r.push(3), None);
        assert!(r.is_full());
        assert_eq!(r.push(4), Some(1));
        assert_eq!(r.iter().copied().collect::<Vec<_>>(), [2, 3, 4]);
        assert_eq!(r.iter().rev().copied().collect::<Vec<_>>(), [4, 3, 2]);
        assert_eq!((r.get(0), r.get(2), r.get(3)), (Some(&2), Some(&4), None));
        assert_eq!(
            (r.back(0), r.back(2), r.back(3)),
            (Some(&4), Some(&2), None)
        );
        assert_eq!((r.oldest(), r.newest()), (Some(&2), Some(&4)));
        *r.oldest_mut().unwrap() = 20;
        assert_eq!(r.oldest(), Some(&20));
        *r.oldest_mut().unwrap() = 2;
        assert_eq!(r.pop_oldest(), Some(2));
        assert_eq!(r.len(), 2);
        assert_eq!(r.push(5), None);
        assert_eq!(r.iter().copied().collect::<Vec<_>>(), [3, 4, 5]);
        r.clear();
        assert!(r.is_empty() && r.pop_oldest().is_none());
        r.push(6);
        assert_eq!(r.iter().copied().collect::<Vec<_>>(), [6]);
    }

    #[test]
    fn it_agrees_with_a_double_ended_queue_on_any_sequence() {
        use std::collections::VecDeque;
        let mut r: Ring<u64, 5> = Ring::default();
        let mut q = VecDeque::new();
        let mut x = 12345u64;
        for step in 0..10_000u64 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            match x >> 62 {
                0 => {
                    assert_eq!(r.pop_oldest(), q.pop_front(), "step {step}");
                }
                1 if x % 97 == 0 => {
                    r.clear();
                    q.clear();
                }
                _ => {
                    let dropped = if q.len() == 5 { q.pop_front() } else { None };
                    q.push_back(step);
                    assert_eq!(r.push(step), dropped, "step {step}");
                }
            }
            assert!(r.iter().eq(q.iter()), "step {step}");
            assert_eq!(r.newest(), q.back());
        }
    }
}
