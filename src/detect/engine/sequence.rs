//! A robot's sample sequence: samples lost (gaps in the producer's numbers), producer restarts
//! (numbers going back), sessions a producer ended with its final count, and two sources
//! interleaving on one robot (restarts in quick succession).

/// Two restarts of a robot's producer closer than this are two sources interleaving, ns.
pub const SOURCE_CONFLICT_NS: u64 = 1_000_000_000;

/// What a sample's sequence number says about its producer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Continuity {
    /// The same producer (in order, or after a gap that is now counted as lost).
    Same,
    /// The numbers went back: a new producer, whose samples must not be compared with the
    /// old one's.
    Restarted,
}

/// The sequence state and its counts.
#[derive(Debug, Clone, Default)]
pub struct SequenceTracker {
    /// The number the next sample should carry (sessions number from 0).
    expected: u64,
    last_restart_ns: Option<u64>,
    in_conflict: bool,
    lost: u64,
    /// `lost` when the last session ended.
    lost_before_session: u64,
    restarts: u64,
    sessions_ended: u64,
}

impl SequenceTracker {
    /// Before the first sample: what a session sent before its first sample here is lost.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes one sample's sequence number.
    #[inline]
    pub fn take(&mut self, seq: u64) -> Continuity {
        let continuity = if seq < self.expected {
            self.restarts += 1;
            Continuity::Restarted
        } else {
            self.lost += seq - self.expected;
            Continuity::Same
        };
        self.expected = seq + 1;
        continuity
    }

    /// A restart at `now_ns`: true when it begins an episode of two sources interleaving (a
    /// second restart within [`SOURCE_CONFLICT_NS`] of the one before; once per episode, and
    /// a restart after a quiet stretch starts afresh).
    pub(crate) fn conflict_begins(&mut self, now_ns: u64) -> bool {
        let close = self
            .last_restart_ns
            .is_some_and(|t| now_ns.saturating_sub(t) < SOURCE_CONFLICT_NS);
        self.last_restart_ns = Some(now_ns);
        if !close {
            self.in_conflict = false;
            return false;
        }
        !std::mem::replace(&mut self.in_conflict, true)
    }

    /// A producer's final count: what it sent after the last sample received is lost, and the
    /// next session numbers from 0 (not a restart). Returns the samples lost since the last
    /// session ended.
    pub(crate) fn end_session(&mut self, sent: u64) -> u64 {
        self.lost += sent.saturating_sub(self.expected);
        self.sessions_ended += 1;
        self.expected = 0;
        self.lost - std::mem::replace(&mut self.lost_before_session, self.lost)
    }

    /// Samples lost so far.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Producer restarts so far.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// Sessions ended with a final count so far.
    pub fn sessions_ended(&self) -> u64 {
        self.sessions_ended
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_are_lost_going_back_is_a_restart_and_a_final_count_closes_the_session() {
        let mut t = SequenceTracker::new();
        // A session whose first two samples never arrived, then a gap of three.
        for seq in [2, 3, 7, 8] {
            assert_eq!(t.take(seq), Continuity::Same);
        }
        assert_eq!(t.lost(), 5);
        assert_eq!(t.take(0), Continuity::Restarted);
        assert_eq!((t.restarts(), t.lost()), (1, 5));
        // The new session sends 10 and says so; two of them never arrived.
        for seq in 1..8 {
            t.take(seq);
        }
        assert_eq!(t.end_session(10), 7, "lost since the start");
        assert_eq!((t.lost(), t.sessions_ended()), (7, 1));
        // After a clean end, a session from 0 is no restart.
        assert_eq!(t.take(0), Continuity::Same);
        assert_eq!(t.restarts(), 1);
    }

    #[test]
    fn restarts_in_quick_succession_begin_one_conflict_episode() {
        let mut t = SequenceTracker::new();
        let s = 1_000_000_000;
        assert!(!t.conflict_begins(10 * s), "a lone restart");
        assert!(
            t.conflict_begins(10 * s + 1000),
            "a second one close behind"
        );
        assert!(!t.conflict_begins(10 * s + 2000), "the same episode");
        assert!(!t.conflict_begins(20 * s), "a quiet stretch ends it");
        assert!(t.conflict_begins(20 * s + 5), "a new episode");
    }
}
