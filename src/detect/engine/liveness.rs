//! Whether a robot's producer is heard, the one place it is tracked: when a sign of life last
//! came (a measurable sample; the deadline runs from the first sample, measurable or not),
//! whether the robot is stale (silent for the daemon's `stale_after_ms`), and whether anything
//! at all arrived since the last heartbeat (a daemon that hears nothing while stale may have
//! an unconnected subscriber). Each change of state is reported once.

/// The state.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Liveness {
    stale: bool,
    /// The last sign of life on the daemon's clock, ns; None before the first sample.
    last_heard_ns: Option<u64>,
    heard_since_beat: bool,
}

impl Liveness {
    /// Heard (or not yet expected).
    pub fn new() -> Self {
        Self::default()
    }

    /// A sample arrived at `now_ns`; true when it ends a stale period. A sample that says the
    /// cell cannot be measured is no sign of life (a cell that stays so goes stale), but it is
    /// heard, and starts the deadline if it is the first.
    #[inline]
    pub fn heard(&mut self, now_ns: u64, measurable: bool) -> bool {
        self.heard_since_beat = true;
        if !measurable {
            self.last_heard_ns.get_or_insert(now_ns);
            return false;
        }
        self.last_heard_ns = Some(now_ns);
        std::mem::replace(&mut self.stale, false)
    }

    /// When the producer turns stale if nothing comes (None when it already is, or has never
    /// sent anything).
    pub fn deadline(&self, stale_ns: u64) -> Option<u64> {
        match self.last_heard_ns {
            Some(t) if !self.stale => Some(t.saturating_add(stale_ns)),
            _ => None,
        }
    }

    /// Whether the deadline has passed at `now_ns`.
    pub(crate) fn is_due(&self, now_ns: u64, stale_ns: u64) -> bool {
        self.deadline(stale_ns).is_some_and(|d| now_ns >= d)
    }

    /// The producer has gone silent (or its stream broke); true the first time (a robot that
    /// has never sent anything does not turn stale).
    pub(crate) fn go_stale(&mut self, has_sent: bool) -> bool {
        if self.stale || !has_sent {
            return false;
        }
        self.stale = true;
        true
    }

    /// Silent now.
    pub(crate) fn is_stale(&self) -> bool {
        self.stale
    }

    /// Whether anything arrived since the last call (once a heartbeat).
    pub(crate) fn take_heard_since_beat(&mut self) -> bool {
        std::mem::replace(&mut self.heard_since_beat, false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_change_is_reported_once() {
        let mut l = Liveness::new();
        assert!(!l.go_stale(false), "never sent: not stale");
        assert_eq!(l.deadline(10), None);
        assert!(!l.heard(5, true));
        assert!(l.go_stale(true));
        assert!(!l.go_stale(true), "already stale");
        assert!(l.is_stale());
        assert_eq!(l.deadline(10), None, "stale: no deadline");
        assert!(l.heard(20, true), "back");
        assert!(!l.heard(21, true) && !l.is_stale());
    }

    #[test]
    fn the_deadline_runs_from_the_last_sign_of_life() {
        let mut l = Liveness::new();
        // The first sample starts it, measurable or not; later flagged ones do not move it.
        assert!(!l.heard(100, false));
        assert!(!l.heard(150, false));
        assert_eq!(l.deadline(1_000), Some(1_100));
        assert!(!l.is_due(1_099, 1_000) && l.is_due(1_100, 1_000));
        l.heard(400, true);
        assert_eq!(l.deadline(1_000), Some(1_400));
        assert!(l.take_heard_since_beat());
        assert!(!l.take_heard_since_beat());
    }
}
