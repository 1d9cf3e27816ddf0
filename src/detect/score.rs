//! How a diagnosis is scored: the paper's lambda_j and psi (eqs. 11-12) and what a user needs
//! beside them: top-1 accuracy over all seven classes, the confusion matrix, and the false-alarm
//! rate on healthy samples.

use serde::{Deserialize, Serialize};

use crate::class::{Class, JointId};
use crate::features::target;

/// Decision rule: healthy when every output is below 0.5, else the joint of the largest output.
pub fn decide(outputs: &[f64]) -> Class {
    let (best, &v) = outputs
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .expect("at least one output");
    match JointId::from_index(best) {
        Some(j) if v >= 0.5 => Class::Joint(j),
        _ => Class::Healthy,
    }
}

/// Scores of a set of labelled outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Samples scored.
    pub samples: usize,
    /// The paper's comprehensive accuracy psi (eq. 12), over the faulty classes only.
    pub psi: f64,
    /// The paper's lambda_j (eq. 11) for joints 1..6.
    pub lambda: [f64; 6],
    /// Share of samples whose decided class is the true one, over all seven classes.
    pub top1: f64,
    /// `confusion[true][decided]`, classes 0 (healthy) .. 6.
    pub confusion: [[u64; 7]; 7],
    /// Share of healthy samples decided faulty (`None` without healthy samples).
    pub false_alarm_rate: Option<f64>,
    /// Mean squared error over all samples and outputs.
    pub mse: f64,
}

/// Accumulates outputs and labels into an [`Evaluation`].
#[derive(Debug, Clone, Default)]
pub struct Scorer {
    sq_err: [f64; 7],
    count: [u64; 7],
    confusion: [[u64; 7]; 7],
    total_sq: f64,
}

impl Scorer {
    /// Adds one sample's six outputs and its true label.
    pub fn add(&mut self, outputs: &[f64], label: u8) {
        let t = target(label);
        let e: f64 = outputs.iter().zip(&t).map(|(y, t)| (y - t) * (y - t)).sum();
        let c = label as usize;
        self.sq_err[c] += e;
        self.count[c] += 1;
        self.total_sq += e;
        self.confusion[c][usize::from(decide(outputs).label())] += 1;
    }

    /// The scores so far.
    pub fn finish(&self) -> Evaluation {
        let n: u64 = self.count.iter().sum();
        let lambda: [f64; 6] = std::array::from_fn(|j| {
            let m = self.count[j + 1];
            if m == 0 {
                f64::NAN
            } else {
                1.0 - self.sq_err[j + 1] / (2.0 * m as f64 * 6.0)
            }
        });
        let present: Vec<f64> = lambda.iter().copied().filter(|v| v.is_finite()).collect();
        let psi = if present.is_empty() {
            f64::NAN
        } else {
            present.iter().sum::<f64>() / present.len() as f64
        };
        let correct: u64 = (0..7).map(|c| self.confusion[c][c]).sum();
        let healthy = self.count[0];
        Evaluation {
            samples: n as usize,
            psi,
            lambda,
            top1: if n == 0 {
                f64::NAN
            } else {
                correct as f64 / n as f64
            },
            confusion: self.confusion,
            false_alarm_rate: (healthy > 0)
                .then(|| (healthy - self.confusion[0][0]) as f64 / healthy as f64),
            mse: if n == 0 {
                f64::NAN
            } else {
                self.total_sq / (n as f64 * 6.0)
            },
        }
    }
}

impl Evaluation {
    /// A plain-text report: psi beside top-1, lambda per joint, the confusion matrix.
    pub fn to_text(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(s, "samples           {}", self.samples);
        let _ = writeln!(
            s,
            "psi (eq. 12)      {:.2}%   (faulty classes only; all-zero output scores 91.67%)",
            100.0 * self.psi
        );
        let _ = writeln!(s, "top-1 (7 classes) {:.2}%", 100.0 * self.top1);
        if let Some(fa) = self.false_alarm_rate {
            let _ = writeln!(s, "false alarms      {:.2}% of healthy samples", 100.0 * fa);
        }
        let _ = writeln!(
            s,
            "lambda_j (eq. 11) {}",
            self.lambda
                .iter()
                .map(|l| format!("{:.2}%", 100.0 * l))
                .collect::<Vec<_>>()
                .join("  ")
        );
        let _ = writeln!(s, "confusion (rows: true class, columns: decided)");
        let _ = writeln!(
            s,
            "{:>9} {}",
            "",
            (0..7)
                .map(|c| format!("{:>7}", crate::features::CLASS_NAMES[c]))
                .collect::<String>()
        );
        for (c, row) in self.confusion.iter().enumerate() {
            let _ = writeln!(
                s,
                "{:>9} {}",
                crate::features::CLASS_NAMES[c],
                row.iter().map(|v| format!("{v:>7}")).collect::<String>()
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_all_zero_network_scores_eleven_twelfths() {
        let mut s = Scorer::default();
        for label in 0..=6 {
            for _ in 0..10 {
                s.add(&[0.0; 6], label);
            }
        }
        let e = s.finish();
        assert!((e.psi - 11.0 / 12.0).abs() < 1e-12, "{}", e.psi);
        assert!(
            (e.top1 - 1.0 / 7.0).abs() < 1e-12,
            "everything decided healthy"
        );
        assert_eq!(e.false_alarm_rate, Some(0.0));
    }

    #[test]
    fn a_perfect_network_scores_one_and_decisions_follow_the_rule() {
        let mut s = Scorer::default();
        for label in 0..=6u8 {
            s.add(&target(label), label);
        }
        let e = s.finish();
        assert_eq!((e.psi, e.top1), (1.0, 1.0));
        assert_eq!(decide(&[0.1, 0.49, 0.2, 0.0, 0.0, 0.0]), Class::Healthy);
        assert_eq!(decide(&[0.1, 0.6, 0.9, 0.0, 0.0, 0.0]).label(), 3);
        let mut s = Scorer::default();
        s.add(&[0.0, 1.0, 0.0, 0.0, 0.0, 0.0], 0);
        assert_eq!(s.finish().false_alarm_rate, Some(1.0));
    }
}
