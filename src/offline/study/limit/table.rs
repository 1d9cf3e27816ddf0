//! The limit study's table: its header and each cell's lines, and the cells it can run.

use anyhow::{Result, bail};

use super::report::{CellFigures, NAMES};
use crate::study::mismatch::{Condition, conditions};

/// The table's header line.
pub fn header() -> String {
    format!(
        "{:<16} {:>6} {:<18} {:>5} {:>9} {:>9} {:>8} {:>9} {:>9} {:>7} {:>7} {:>7} {:>6}",
        "cell",
        "deg",
        "detector",
        "runs",
        "oracle_ms",
        "oracle2s%",
        "right2s%",
        "right10s%",
        "median_ms",
        "/oracle",
        "per_run",
        "wrong1%",
        "early"
    )
}

/// A cell's lines of the table under [`header`]: per offset and detector, then its smallest
/// offsets, its sets of joints, its ramps and its false events.
pub fn cell_lines(f: &CellFigures) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    for z in &f.sizes {
        for (k, name) in NAMES.iter().enumerate() {
            let st = &z.within_2s[k];
            let _ = writeln!(
                out,
                "{:<16} {:>6} {:<18} {:>5} {:>9.0} {:>9.1} {:>8.1} {:>9.1} {:>9.0} {:>7.2} {:>7.2} {:>7.1} {:>6}",
                f.cell,
                z.deg,
                name,
                z.runs,
                1e3 * z.oracle_median_s,
                100.0 * z.oracle_within_2s,
                100.0 * st.right,
                100.0 * z.within_10s[k],
                1e3 * st.median_latency_s,
                z.over_oracle[k],
                z.per_run_over_oracle[k],
                100.0 * st.wrong_first_runs,
                z.early_raises[k]
            );
        }
    }
    let d = |v: Option<f64>| v.map_or("none".into(), |d| format!("{d} deg"));
    let each = |v: &dyn Fn(usize) -> String| {
        let parts: Vec<String> = NAMES
            .iter()
            .enumerate()
            .map(|(k, n)| format!("{n} {}", v(k)))
            .collect();
        parts.join(", ")
    };
    let _ = writeln!(
        out,
        "{:<16} smallest offset within 2 s in 99% of runs: oracle {}, {}",
        f.cell,
        d(f.smallest_deg[0]),
        each(&|k| d(f.smallest_deg[k + 1]))
    );
    for (what, sets) in [("two", &f.pairs), ("three", &f.triples)] {
        let Some(p) = sets else { continue };
        let _ = writeln!(
            out,
            "{:<16} {what} joints at once ({} runs): all named within 1 s, no other: {}; every offset within 0.02 deg: {}",
            f.cell,
            p.runs,
            each(&|k| format!("{:.1}%", 100.0 * p.all_within_1s[k])),
            each(&|k| format!("{:.1}%", 100.0 * p.offsets_within_002[k]))
        );
    }
    if let Some(r) = &f.ramps {
        let _ = writeln!(
            out,
            "{:<16} 0.05 deg over 10 min ({} ramps): drift before 0.03 deg {:.0}%, fault before 0.03 deg {:.0}%, {} events on another joint (all ramps)",
            f.cell,
            r.runs,
            100.0 * r.drift_before_003,
            100.0 * r.fault_before_003,
            r.wrong_events
        );
    }
    if let Some(fa) = f.false_per_8h {
        let _ = writeln!(
            out,
            "{:<16} false events per 8 h: {}",
            f.cell,
            each(&|k| format!("{:.2}", fa[k]))
        );
    }
    out
}

/// Every cell the study knows, the nominal one first.
pub fn all_cells() -> Vec<Condition> {
    let shift = crate::study::shift::cells::cells()
        .into_iter()
        .filter(|c| c.name != "rigid");
    conditions().into_iter().chain(shift).collect()
}

/// The cells `names` picks (all when empty), or which name is unknown.
pub fn chosen(names: &[String]) -> Result<Vec<Condition>> {
    let all = all_cells();
    if names.is_empty() {
        return Ok(all);
    }
    names
        .iter()
        .map(|n| {
            let Some(c) = all.iter().find(|c| c.name == n.as_str()) else {
                bail!(
                    "--cells {n}: no such cell (use one of {})",
                    all.iter().map(|c| c.name).collect::<Vec<_>>().join(", ")
                );
            };
            Ok(c.clone())
        })
        .collect()
}
