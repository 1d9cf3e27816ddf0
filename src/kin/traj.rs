//! Joint-space motions: a point-to-point move with quintic or linear time scaling, and the
//! paper's trajectory (Table II start to end in T = 4 s).

use serde::{Deserialize, Serialize};

use crate::Joints;

/// Time scaling of a point-to-point move. The paper does not say which it used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Interp {
    /// Quintic polynomial with zero velocity and acceleration at both ends (MATLAB's `jtraj`).
    #[default]
    Quintic,
    /// Constant joint velocity.
    Linear,
}

impl Interp {
    /// Progress s in [0, 1] at normalised time tau in [0, 1].
    pub fn progress(self, tau: f64) -> f64 {
        let t = tau.clamp(0.0, 1.0);
        match self {
            Interp::Quintic => t * t * t * (10.0 - 15.0 * t + 6.0 * t * t),
            Interp::Linear => t,
        }
    }

    /// Name as used on the command line and in comment lines.
    pub fn name(self) -> &'static str {
        match self {
            Interp::Quintic => "quintic",
            Interp::Linear => "linear",
        }
    }
}

impl jointwatch_util::named::Named for Interp {
    const ALL: &'static [Self] = &[Interp::Quintic, Interp::Linear];

    fn name(self) -> &'static str {
        Interp::name(self)
    }
}

/// A joint-space move from `start` to `end` taking `duration_s` seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointMove {
    /// Configuration at t = 0 (deg).
    pub start: Joints,
    /// Configuration at t = duration (deg).
    pub end: Joints,
    /// Length of the move in seconds.
    pub duration_s: f64,
    /// Time scaling.
    pub interp: Interp,
}

/// Table II start configuration (paper convention, deg).
pub const PAPER_START: Joints = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0];
/// Table II end configuration (paper convention, deg).
pub const PAPER_END: Joints = [30.0, -120.0, 130.0, -30.0, 40.0, 30.0];
/// The paper's motion time T in seconds.
pub const PAPER_DURATION_S: f64 = 4.0;

impl JointMove {
    /// The paper's trajectory in the `ur10-paper` joint convention.
    pub fn paper(interp: Interp) -> Self {
        JointMove {
            start: PAPER_START,
            end: PAPER_END,
            duration_s: PAPER_DURATION_S,
            interp,
        }
    }

    /// Configuration at time `t_s` (held at the ends outside [0, duration]).
    pub fn at(&self, t_s: f64) -> Joints {
        let s = self.interp.progress(t_s / self.duration_s);
        std::array::from_fn(|i| self.start[i] + (self.end[i] - self.start[i]) * s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quintic_starts_and_ends_at_rest() {
        let i = Interp::Quintic;
        assert_eq!(i.progress(0.0), 0.0);
        assert_eq!(i.progress(1.0), 1.0);
        assert!((i.progress(0.5) - 0.5).abs() < 1e-15);
        let h = 1e-6;
        assert!(i.progress(h) / h < 1e-9, "velocity at start must vanish");
        let m = JointMove::paper(Interp::Linear);
        assert_eq!(m.at(2.0)[4], 20.0);
        assert_eq!(m.at(10.0), PAPER_END);
    }
}
