//! From per-sample class decisions to fault events: a fault is raised after `raise_after`
//! consecutive decisions for the same joint (debounce), moved to another joint only after
//! `switch_after` consecutive decisions for that one, and cleared after `clear_after`
//! consecutive healthy decisions (hysteresis).

use serde::{Deserialize, Serialize};

/// Debounce and hysteresis settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DecisionConfig {
    /// Consecutive decisions for one joint that raise a fault.
    pub raise_after: u32,
    /// Consecutive healthy decisions that clear it.
    pub clear_after: u32,
    /// Consecutive decisions for another joint that move a raised fault to it.
    pub switch_after: u32,
}

impl Default for DecisionConfig {
    fn default() -> Self {
        DecisionConfig {
            raise_after: 5,
            clear_after: 25,
            switch_after: 25,
        }
    }
}

/// The most consecutive decisions a count may ask for: 100 s at 1 kHz. More would leave a
/// fault unraised (or never cleared) for longer than any cell would wait.
pub const MAX_DECISIONS: u32 = 100_000;

impl DecisionConfig {
    /// Each count in 1..=[`MAX_DECISIONS`]; the first that is not, by its key and why.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        for (key, v) in [
            ("raise_after", self.raise_after),
            ("clear_after", self.clear_after),
            ("switch_after", self.switch_after),
        ] {
            if !(1..=MAX_DECISIONS).contains(&v) {
                return Err((
                    key,
                    format!(
                        "{v} must be 1..={MAX_DECISIONS} (consecutive decisions; {MAX_DECISIONS} is 100 s at 1 kHz)"
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// A change of state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transition {
    /// A fault on this joint (1..6) is raised (or the raised joint changes to it).
    Raised(u8),
    /// The fault on this joint cleared.
    Cleared(u8),
}

/// The debouncing state machine.
#[derive(Debug, Clone)]
pub struct Decider {
    cfg: DecisionConfig,
    raised: u8,
    candidate: u8,
    run: u32,
}

impl Decider {
    /// A decider in the healthy state.
    pub fn new(cfg: DecisionConfig) -> Self {
        Decider {
            cfg,
            raised: 0,
            candidate: 0,
            run: 0,
        }
    }

    /// The joint currently raised (0 = none).
    pub fn raised(&self) -> u8 {
        self.raised
    }

    /// Feeds one decision (0 healthy, 1..6 a joint).
    #[inline]
    pub fn step(&mut self, class: u8) -> Option<Transition> {
        if class == self.candidate {
            self.run = self.run.saturating_add(1);
        } else {
            self.candidate = class;
            self.run = 1;
        }
        if class == self.raised {
            return None;
        }
        if class == 0 {
            if self.run >= self.cfg.clear_after.max(1) {
                let j = self.raised;
                self.raised = 0;
                return Some(Transition::Cleared(j));
            }
        } else if self.run
            >= if self.raised == 0 {
                self.cfg.raise_after
            } else {
                self.cfg.switch_after
            }
            .max(1)
        {
            self.raised = class;
            return Some(Transition::Raised(class));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn debounces_raises_and_clears() {
        let mut d = Decider::new(DecisionConfig {
            raise_after: 3,
            clear_after: 2,
            switch_after: 3,
        });
        let seq = [0, 2, 2, 0, 2, 2, 2, 2, 0, 2, 0, 0, 0];
        let out: Vec<Option<Transition>> = seq.iter().map(|&c| d.step(c)).collect();
        assert_eq!(out[6], Some(Transition::Raised(2)));
        assert_eq!(out.iter().filter(|o| o.is_some()).count(), 2);
        assert_eq!(out[11], Some(Transition::Cleared(2)));
        // Switching joints while raised re-raises on the new joint.
        let mut d = Decider::new(DecisionConfig {
            raise_after: 2,
            clear_after: 5,
            switch_after: 2,
        });
        let out: Vec<_> = [1, 1, 4, 4].iter().map(|&c| d.step(c)).collect();
        assert_eq!(
            out,
            vec![
                None,
                Some(Transition::Raised(1)),
                None,
                Some(Transition::Raised(4))
            ]
        );
        assert_eq!(d.raised(), 4);
    }
}
