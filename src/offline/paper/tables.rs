//! The tables `jointwatch paper` prints: Table IV's cells, section 4.2's comparison with
//! inverse kinematics, Fig. 7's KPCA and section 5's experiment.

use std::fmt::Write;

use super::experiment::{Experiment, PAPER_EXPERIMENT_PSI};
use super::ik_compare::IkCompare;
use super::kpca_study::KpcaStudy;
use super::table4::{Table4Cell, Table4Run};

/// A Table IV cell as it is done (the progress line).
pub fn table4_progress(c: &Table4Cell) -> String {
    format!(
        "  {:>6} Hz {:>4} deg {:>3}: psi {:6.2}% (paper {:6.2}%)  top-1 {:6.2}%  {} epochs, {:.1} s",
        c.freq_hz, c.fault_deg, c.trainer, c.psi, c.paper_psi, c.top1, c.epochs, c.train_seconds
    )
}

/// Table IV: a row per cell and trainer.
pub fn table4(run: &Table4Run) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:>6} {:>5} {:>4} {:>9} {:>8} {:>8} {:>9}",
        "f_hz", "deg", "tr", "paper_psi", "psi", "top1", "zero_psi"
    );
    for (c, _) in &run.cells {
        let _ = writeln!(
            out,
            "{:>6} {:>5} {:>4} {:>9.2} {:>8.2} {:>8.2} {:>9.2}",
            c.freq_hz, c.fault_deg, c.trainer, c.paper_psi, c.psi, c.top1, c.zero_baseline_psi
        );
    }
    out
}

/// Section 4.2: per measurement-error case, inverse kinematics beside the network.
pub fn ik_compare(r: &IkCompare) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<8} {:>10} {:>12} {:>10} {:>10}",
        "case", "ik_right", "ik_sample%", "net_psi%", "net_top1%"
    );
    for c in &r.cases {
        let _ = writeln!(
            out,
            "{:<8} {:>8}/6 {:>12.1} {:>10.2} {:>10.2}",
            c.name,
            c.ik_correct_joints,
            100.0 * c.ik_sample_top1,
            100.0 * c.network.psi,
            100.0 * c.network.top1
        );
    }
    out
}

/// Fig. 7: per faulty joint what KPCA names, beside the network.
pub fn kpca(r: &KpcaStudy) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "faulty_joint  kpca_names  own_contribution%  spe_detect%"
    );
    for j in 0..6 {
        let _ = writeln!(
            out,
            "{:>12}  {:>10}  {:>17.1}  {:>11.1}",
            j + 1,
            r.kpca_decision[j],
            100.0 * r.contribution[j][j],
            100.0 * r.spe_detection[j + 1]
        );
    }
    let _ = writeln!(
        out,
        "kpca per-sample top-1 (faulty rows) {:.1}%, network {:.1}%",
        100.0 * r.kpca_top1_faulty,
        100.0 * r.network_top1_faulty
    );
    out
}

/// Section 5: each model on the emulated rig's measurements, beside the paper's.
pub fn experiment(r: &Experiment) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<48} {:<8} {:>8} {:>8}",
        "model", "attitude", "psi%", "top1%"
    );
    let _ = writeln!(
        out,
        "{:<48} {:<8} {:>8.2} {:>8}",
        "the paper (experiment)", "imu", PAPER_EXPERIMENT_PSI, "-"
    );
    for c in &r.cases {
        let _ = writeln!(
            out,
            "{:<48} {:<8} {:>8.2} {:>8.2}",
            c.model,
            c.orientation,
            100.0 * c.eval.psi,
            100.0 * c.eval.top1
        );
    }
    out
}
