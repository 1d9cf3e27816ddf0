//! Whether a robot's producer is heard: it turns stale when the daemon has heard nothing for
//! its deadline, and is back with the next sample. Each change is reported once.

/// The state.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Liveness {
    stale: bool,
}

impl Liveness {
    /// Heard (or not yet expected).
    pub fn new() -> Self {
        Self::default()
    }

    /// The producer has gone silent; true the first time (a robot that has never sent
    /// anything does not turn stale).
    pub(crate) fn go_stale(&mut self, has_sent: bool) -> bool {
        if self.stale || !has_sent {
            return false;
        }
        self.stale = true;
        true
    }

    /// A sample arrived; true when it ends a stale period.
    #[inline]
    pub fn heard(&mut self) -> bool {
        std::mem::replace(&mut self.stale, false)
    }

    /// Silent now.
    pub(crate) fn is_stale(&self) -> bool {
        self.stale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_change_is_reported_once() {
        let mut l = Liveness::new();
        assert!(!l.go_stale(false), "never sent: not stale");
        assert!(!l.heard());
        assert!(l.go_stale(true));
        assert!(!l.go_stale(true), "already stale");
        assert!(l.is_stale());
        assert!(l.heard(), "back");
        assert!(!l.heard() && !l.is_stale());
    }
}
