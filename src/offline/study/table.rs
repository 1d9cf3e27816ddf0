//! The table a study prints: per row and detector the share raised on the right joint, the
//! latency, the wrong and false events; then the sequential test's suspects and the targets.

use std::fmt::Write;

use super::report::{StudyResult, per_8h};

/// The study's table, a line a row and detector, then its targets met or not.
// Long (81 lines): the printed table's parts in order (header, a line per row and detector,
// the sequential suspects, the targets); each a few lines of formatting
pub fn table(result: &StudyResult) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<14} {:<10} {:>6} {:>8} {:>10} {:>10} {:>8} {:>8} {:>14}",
        result.x_name.split(' ').next().unwrap_or("x"),
        "detector",
        "runs",
        "right%",
        "median_ms",
        "p90_ms",
        "wrong%",
        "first%",
        "false/8h"
    );
    for row in &result.rows {
        for (name, s, fa) in [
            (
                "network",
                &row.network,
                row.healthy.map(|h| per_8h(h.network_false, h.hours)),
            ),
            (
                "glrt",
                &row.glrt,
                row.healthy.map(|h| per_8h(h.glrt_false, h.hours)),
            ),
        ]
        .into_iter()
        .chain(row.sequential.as_ref().map(|s| {
            (
                "sequential",
                s,
                row.healthy
                    .and_then(|h| h.sequential_false.map(|c| per_8h(c, h.hours))),
            )
        })) {
            let _ = writeln!(
                out,
                "{:<14} {:<10} {:>6} {:>8.2} {:>10.0} {:>10.0} {:>8.2} {:>8.2} {:>14}",
                row.label,
                name,
                s.runs,
                100.0 * s.right,
                1e3 * s.median_latency_s,
                1e3 * s.p90_latency_s,
                100.0 * s.wrong_raise_runs,
                100.0 * s.wrong_first_runs,
                fa.map_or("-".into(), |v| format!("{v:.2}"))
            );
        }
    }
    for row in &result.rows {
        if let Some(s) = &row.sequential {
            let healthy = row
                .healthy
                .and_then(|h| h.sequential_suspects.map(|c| (c, h.hours)))
                .map_or(String::new(), |(c, h)| {
                    format!("; {c} suspect events in {h:.1} h of healthy running")
                });
            let _ = writeln!(
                out,
                "{:<14} sequential: suspect before the raise in {:.2}% of runs, first event {:.0} ms after onset (median){healthy}",
                row.label,
                100.0 * s.suspected_first_runs,
                1e3 * s.median_first_event_s
            );
        }
    }
    for t in &result.targets {
        let _ = writeln!(
            out,
            "target {}: network {}, glrt {} -> {}",
            t.target,
            t.network,
            t.glrt,
            if t.met { "met" } else { "NOT MET" }
        );
    }
    out
}
