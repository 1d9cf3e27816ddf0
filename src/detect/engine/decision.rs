//! From per-sample class decisions to fault events: a fault is raised after `raise_after`
//! consecutive decisions for the same joint (debounce), moved to another joint only after
//! `switch_after` consecutive decisions for that one, and cleared after `clear_after`
//! consecutive healthy decisions (hysteresis).

use serde::{Deserialize, Serialize};

use crate::class::{Class, JointId};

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
    /// The sequential detector's wanted false alarms per eight hours, all joints together
    /// (its threshold follows from it and the stream's rate).
    pub false_alarm_per_8h: f64,
    /// A joint whose estimated offset from its commissioned zero has moved past this with
    /// confidence is reported as drifting (a `Drift` event), deg.
    pub drift_warn_deg: f64,
}

impl Default for DecisionConfig {
    fn default() -> Self {
        DecisionConfig {
            raise_after: 5,
            clear_after: 25,
            switch_after: 25,
            false_alarm_per_8h: crate::residual::sequential::FALSE_ALARMS_PER_8H,
            drift_warn_deg: super::health::DRIFT_WARN_DEG,
        }
    }
}

/// The most consecutive decisions a count may ask for: 100 s at 1 kHz. More would leave a
/// fault unraised (or never cleared) for longer than any cell would wait.
pub(crate) const MAX_DECISIONS: u32 = 100_000;

impl DecisionConfig {
    /// Each count in 1..=`MAX_DECISIONS`; the first that is not, by its key and why.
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
        if !(self.false_alarm_per_8h > 0.0 && self.false_alarm_per_8h <= 1e6) {
            return Err((
                "false_alarm_per_8h",
                format!(
                    "{} must be above 0 and at most 1e6",
                    self.false_alarm_per_8h
                ),
            ));
        }
        if !(self.drift_warn_deg > 0.0 && self.drift_warn_deg <= 10.0) {
            return Err((
                "drift_warn_deg",
                format!("{} deg must be above 0 and at most 10", self.drift_warn_deg),
            ));
        }
        Ok(())
    }
}

/// A change of state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transition {
    /// A fault on this joint is raised.
    Raised(JointId),
    /// The raised fault moves to this joint.
    Reassigned(JointId),
    /// The fault on this joint cleared.
    Cleared(JointId),
}

/// The debouncing state machine.
#[derive(Debug, Clone)]
pub struct Decider {
    cfg: DecisionConfig,
    raised: Option<JointId>,
    candidate: Class,
    run: u32,
}

impl Decider {
    /// A decider in the healthy state.
    pub fn new(cfg: DecisionConfig) -> Self {
        Decider {
            cfg,
            raised: None,
            candidate: Class::Healthy,
            run: 0,
        }
    }

    /// The joint currently raised.
    pub fn raised(&self) -> Option<JointId> {
        self.raised
    }

    /// Feeds one decision.
    #[inline]
    pub fn step(&mut self, class: Class) -> Option<Transition> {
        if class == self.candidate {
            self.run = self.run.saturating_add(1);
        } else {
            self.candidate = class;
            self.run = 1;
        }
        if class == Class::of_joint(self.raised) {
            return None;
        }
        match class {
            Class::Healthy => {
                if self.run >= self.cfg.clear_after.max(1) {
                    return self.raised.take().map(Transition::Cleared);
                }
            }
            Class::Joint(j) => {
                let needed = if self.raised.is_none() {
                    self.cfg.raise_after
                } else {
                    self.cfg.switch_after
                };
                if self.run >= needed.max(1) {
                    let moved = self.raised.replace(j).is_some();
                    return Some(if moved {
                        Transition::Reassigned(j)
                    } else {
                        Transition::Raised(j)
                    });
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn class(label: u8) -> Class {
        JointId::new(label).map_or(Class::Healthy, Class::Joint)
    }

    fn joint(n: u8) -> JointId {
        JointId::new(n).unwrap()
    }

    #[test]
    fn debounces_raises_and_clears() {
        let mut d = Decider::new(DecisionConfig {
            raise_after: 3,
            clear_after: 2,
            switch_after: 3,
            ..DecisionConfig::default()
        });
        let seq = [0, 2, 2, 0, 2, 2, 2, 2, 0, 2, 0, 0, 0];
        let out: Vec<Option<Transition>> = seq.iter().map(|&c| d.step(class(c))).collect();
        assert_eq!(out[6], Some(Transition::Raised(joint(2))));
        assert_eq!(out.iter().filter(|o| o.is_some()).count(), 2);
        assert_eq!(out[11], Some(Transition::Cleared(joint(2))));
        // Switching joints while raised reassigns the fault to the new joint.
        let mut d = Decider::new(DecisionConfig {
            raise_after: 2,
            clear_after: 5,
            switch_after: 2,
            ..DecisionConfig::default()
        });
        let out: Vec<_> = [1, 1, 4, 4].iter().map(|&c| d.step(class(c))).collect();
        assert_eq!(
            out,
            vec![
                None,
                Some(Transition::Raised(joint(1))),
                None,
                Some(Transition::Reassigned(joint(4)))
            ]
        );
        assert_eq!(d.raised(), Some(joint(4)));
    }
}
