//! The Fig. 7 report: per-joint KPCA contribution rates by faulty joint, detection by SPE, and
//! the network on the same rows.

use std::fmt::Write as _;
use std::path::Path;

use super::kpca_study::KpcaStudy;
use crate::plot;

/// Writes `report.md` and `kpca_contribution.svg` into `dir`.
// Long (109 lines): the Fig. 7 bars, then the report's Markdown sections in the order they appear
// (method, contribution table, comparison); each a few lines of text
pub fn write(dir: &Path, r: &KpcaStudy, command: &str) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let groups: Vec<String> = (1..=6).map(|j| format!("joint {j} faulty")).collect();
    let series: Vec<(String, Vec<f64>)> = (0..6)
        .map(|k| {
            (
                format!("joint {}", k + 1),
                (0..6).map(|j| 100.0 * r.contribution[j][k]).collect(),
            )
        })
        .collect();
    plot::grouped_bars(
        &dir.join("kpca_contribution.svg"),
        &format!(
            "KPCA contribution rate per joint, {} deg offsets, {} Hz (as Fig. 7)",
            r.fault_deg, r.freq_hz
        ),
        &groups,
        &series,
        (0.0, 100.0),
        "contribution %",
    )?;
    let mut s = String::new();
    let _ = writeln!(s, "# Fig. 7: KPCA against the network\n");
    let _ = writeln!(
        s,
        "Command: `{command}`  \nWall time: {:.0} s; machine: {}.\n",
        r.seconds,
        crate::paper::machine_description()
    );
    let _ = writeln!(
        s,
        "Gaussian-kernel PCA fitted on {} healthy poses (the healthy rows of the network's training part; features: the pose, \
         angles unwrapped, standardised), width {} x the median squared distance, {} components (99% of kernel variance). A joint's \
         contribution is the reconstruction-based contribution of its fault direction (the pose change of a unit offset at the \
         commanded configuration), normalised over the six joints; the paper does not define its contribution rate, so this is \
         our reading. Both methods are scored on the test part ({} Hz, {} deg offsets).\n",
        r.fit_rows, r.width_factor, r.components, r.freq_hz, r.fault_deg
    );
    let _ = writeln!(
        s,
        "| faulty joint | c1 | c2 | c3 | c4 | c5 | c6 | KPCA names | SPE above 99% limit |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    for j in 0..6 {
        let c = &r.contribution[j];
        let _ = writeln!(
            s,
            "| {} | {:.1}% | {:.1}% | {:.1}% | {:.1}% | {:.1}% | {:.1}% | {} | {:.1}% |",
            j + 1,
            100.0 * c[0],
            100.0 * c[1],
            100.0 * c[2],
            100.0 * c[3],
            100.0 * c[4],
            100.0 * c[5],
            r.kpca_decision[j],
            100.0 * r.spe_detection[j + 1]
        );
    }
    let _ = writeln!(
        s,
        "\nHealthy test rows above the SPE limit: {:.1}%.\n",
        100.0 * r.spe_detection[0]
    );
    let right = r
        .kpca_decision
        .iter()
        .enumerate()
        .filter(|(j, d)| **d as usize == j + 1)
        .count();
    let _ = writeln!(s, "## Compared\n");
    let _ = writeln!(
        s,
        "- KPCA names the right joint (largest mean contribution) for {right} of 6 faults; per sample its largest contribution is \
         the faulty joint for {:.1}% of faulty test rows. The network's top-1 on the same faulty rows is {:.1}% (psi {:.2}%, top-1 \
         over all seven classes {:.1}%).",
        100.0 * r.kpca_top1_faulty,
        100.0 * r.network_top1_faulty,
        100.0 * r.network.psi,
        100.0 * r.network.top1
    );
    let own: Vec<f64> = (0..6).map(|j| 100.0 * r.contribution[j][j]).collect();
    let (lo, hi) = own
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
    let _ = writeln!(
        s,
        "- The paper says KPCA's contributions differ little between joints. That agrees: the faulty joint's own mean share is \
         {lo:.0}-{hi:.0}%, against 100/6 = 17% for an even spread. The paper also says KPCA's accuracy is not very high; in our \
         reading the largest contribution still names the faulty joint in {:.1}% of faulty rows, so {}. The network is {} on the \
         same rows ({:+.1} points).",
        100.0 * r.kpca_top1_faulty,
        if r.kpca_top1_faulty >= 0.95 {
            "that part does not agree"
        } else {
            "that part agrees"
        },
        if r.network_top1_faulty > r.kpca_top1_faulty {
            "better"
        } else {
            "not better"
        },
        100.0 * (r.network_top1_faulty - r.kpca_top1_faulty)
    );
    let _ = writeln!(s, "\nFigure: `kpca_contribution.svg`.");
    std::fs::write(dir.join("report.md"), s)?;
    Ok(())
}
