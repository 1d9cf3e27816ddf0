//! Study results as tables, target checks, a Markdown report and SVG figures.

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::{HealthyResult, Stats};
use crate::plot::{self, Panel};

/// One setting of a study (one offset size, noise level or window).
#[derive(Debug, Clone, Serialize)]
pub struct StudyRow {
    /// Human label, e.g. `0.1 deg`.
    pub label: String,
    /// The swept value.
    pub x: f64,
    /// Network figures.
    pub network: Stats,
    /// Reference figures.
    pub glrt: Stats,
    /// The sequential test's figures, where the study ran it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sequential: Option<Stats>,
    /// Healthy running at this setting, if measured.
    pub healthy: Option<HealthyResult>,
    /// Every run.
    pub runs: Vec<super::FaultRun>,
}

/// A target and whether it is met.
#[derive(Debug, Clone, Serialize)]
pub struct TargetCheck {
    /// What is required.
    pub target: String,
    /// The network's figure.
    pub network: String,
    /// The reference's figure.
    pub glrt: String,
    /// Whether the network meets it.
    pub met: bool,
}

/// A figure of line series beside the standard ones.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// File name in the report's directory (`shift_growth.svg`).
    pub file: String,
    pub(crate) title: String,
    /// Axis labels.
    pub(crate) x_label: String,
    /// Of the values.
    pub(crate) y_label: String,
    /// One panel per entry.
    pub(crate) panels: Vec<FigurePanel>,
}

/// A named series of (x, y) points.
pub type Series = (String, Vec<(f64, f64)>);

/// A panel's title and its series.
pub(crate) type FigurePanel = (String, Vec<Series>);

/// A whole study.
#[derive(Debug, Clone, Serialize)]
pub struct StudyResult {
    /// `magnitude`, `noise` or `window`.
    pub kind: String,
    /// What was swept and how the runs were made.
    pub description: String,
    /// Name of the swept quantity (with unit).
    pub x_name: String,
    pub rows: Vec<StudyRow>,
    /// Target checks.
    pub targets: Vec<TargetCheck>,
    /// Further Markdown sections of the report (per-study detail), in order.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub sections: Vec<String>,
    /// Further figures (per-study detail).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub figures: Vec<Figure>,
    /// Wall time, s.
    pub seconds: f64,
}

/// What a study's "network" is: in `study shift` the daemon's default, the network on the
/// sequential test's statistics; elsewhere the network on the residual window.
fn network_as_run(kind: &str) -> &'static str {
    if kind == "shift" {
        "on the sequential test's statistics, as the daemon runs it by default"
    } else {
        "on the residual window, `--detector network`: its fault decisions gated by the GLRT threshold"
    }
}

fn pct(v: f64) -> String {
    format!("{:.2}%", 100.0 * v)
}

fn ms(v: f64) -> String {
    if v.is_finite() {
        format!("{:.0} ms", 1e3 * v)
    } else {
        "-".into()
    }
}

/// False events per 8 hours.
pub fn per_8h(count: u64, hours: f64) -> f64 {
    count as f64 / hours * 8.0
}

/// Writes `report.md` and figures into `dir`.
// Long (188 lines): the four figure panels, then the report's Markdown sections in the order
// they appear (table, targets, healthy running, against the reference); each a few lines
pub fn write(dir: &Path, r: &StudyResult, command: &str) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let series = |pick: fn(&Stats) -> f64, scale: f64| -> Vec<(String, Vec<(f64, f64)>)> {
        vec![
            (
                "network".into(),
                r.rows
                    .iter()
                    .map(|row| (row.x, scale * pick(&row.network)))
                    .collect(),
            ),
            (
                "GLRT reference".into(),
                r.rows
                    .iter()
                    .map(|row| (row.x, scale * pick(&row.glrt)))
                    .collect(),
            ),
        ]
    };
    let panels = vec![
        Panel {
            title: "median detection latency after onset (ms)".into(),
            series: series(|s| s.median_latency_s, 1e3),
        },
        Panel {
            title: "90th percentile latency (ms)".into(),
            series: series(|s| s.p90_latency_s, 1e3),
        },
        Panel {
            title: "runs with the right joint raised within 1 s (%)".into(),
            series: series(|s| s.right, 100.0),
        },
        Panel {
            title: "runs with a wrong-joint raise (%)".into(),
            series: series(|s| s.wrong_raise_runs, 100.0),
        },
    ];
    for (i, p) in panels.into_iter().enumerate() {
        let max = p
            .series
            .iter()
            .flat_map(|(_, pts)| pts.iter().map(|p| p.1))
            .filter(|v| v.is_finite())
            .fold(1.0f64, f64::max)
            * 1.15;
        plot::line_panels(
            &dir.join(format!("{}_{}.svg", r.kind, i + 1)),
            &format!("study {}: {}", r.kind, r.x_name),
            1,
            &[p],
            (0.0, max),
            &r.x_name,
            "",
        )?;
    }
    for f in &r.figures {
        draw(dir, f)?;
    }
    let mut s = String::new();
    let _ = writeln!(s, "# Study: {}\n", r.kind);
    let _ = writeln!(
        s,
        "Command: `{command}`  \nWall time: {:.0} s; machine: {}.\n",
        r.seconds,
        crate::paper::machine_description()
    );
    let _ = writeln!(s, "{}\n", r.description);
    let _ = writeln!(
        s,
        "| {} | detector | runs | right joint within 1 s | median latency | p90 | max | wrong-raise runs | wrong joint first | median error at raise | refined within 0.02 deg | false events per 8 h (hours measured) |",
        r.x_name
    );
    let _ = writeln!(
        s,
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for row in &r.rows {
        for (name, st, fa) in [
            (
                "network",
                &row.network,
                row.healthy.map(|h| (h.network_false, h.hours)),
            ),
            (
                "GLRT",
                &row.glrt,
                row.healthy.map(|h| (h.glrt_false, h.hours)),
            ),
        ]
        .into_iter()
        .chain(row.sequential.as_ref().map(|st| {
            (
                "sequential",
                st,
                row.healthy
                    .and_then(|h| h.sequential_false.map(|c| (c, h.hours))),
            )
        })) {
            let fa = fa.map_or("-".into(), |(c, h)| {
                format!("{:.2} ({c} in {h:.1} h)", per_8h(c, h))
            });
            let _ = writeln!(
                s,
                "| {} | {name} | {} | {} | {} | {} | {} | {} | {} | {:.4} deg | {} | {fa} |",
                row.label,
                st.runs,
                pct(st.right),
                ms(st.median_latency_s),
                ms(st.p90_latency_s),
                ms(st.max_latency_s),
                pct(st.wrong_raise_runs),
                pct(st.wrong_first_runs),
                st.median_raise_error_deg,
                pct(st.refined_within_002)
            );
        }
    }
    if !r.targets.is_empty() {
        let _ = writeln!(
            s,
            "\n## Targets\n\n| target | network | GLRT reference | network meets it |\n|---|---|---|---|"
        );
        for t in &r.targets {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} |",
                t.target,
                t.network,
                t.glrt,
                if t.met { "yes" } else { "**no**" }
            );
        }
    }
    for row in r.rows.iter().filter(|row| row.healthy.is_some()) {
        let h = row.healthy.expect("filtered");
        let _ = writeln!(
            s,
            "\nHealthy running at {}: {:.1} h, {} samples. The network ({}) raised {} false events, the GLRT {}{}.",
            row.label,
            h.hours,
            h.samples,
            network_as_run(&r.kind),
            h.network_false,
            h.glrt_false,
            h.ungated_false.map_or(String::new(), |u| format!(
                "; the network alone, without the gate, would have raised {u} ({:.1} per 8 h)",
                per_8h(u, h.hours)
            ))
        );
    }
    let _ = writeln!(s, "\n## Network against the reference\n");
    for row in &r.rows {
        let (n, g) = (&row.network, &row.glrt);
        let lat = if g.median_latency_s > 0.0 {
            (n.median_latency_s / g.median_latency_s - 1.0) * 100.0
        } else {
            f64::NAN
        };
        let acc = (n.right - g.right) * 100.0;
        let within = lat <= 10.0 && acc >= -10.0 * g.right;
        let _ = writeln!(
            s,
            "- {}: median latency {} ({:+.0}% against the GLRT's {}), right-joint share {} ({:+.2} points){}.",
            row.label,
            ms(n.median_latency_s),
            lat,
            ms(g.median_latency_s),
            pct(n.right),
            acc,
            if within {
                "; within 10% of the reference"
            } else {
                "; **more than 10% behind the reference**"
            }
        );
    }
    for section in &r.sections {
        let _ = writeln!(s, "\n{section}");
    }
    let _ = writeln!(
        s,
        "\nFigures: `{}_1.svg` .. `{}_4.svg`. Raw figures: the `--json` output.",
        r.kind, r.kind
    );
    std::fs::write(dir.join("report.md"), s)?;
    Ok(())
}

fn draw(dir: &Path, f: &Figure) -> Result<(), plot::PlotError> {
    let panels: Vec<Panel> = f
        .panels
        .iter()
        .map(|(title, series)| Panel {
            title: title.clone(),
            series: series.clone(),
        })
        .collect();
    let values = panels
        .iter()
        .flat_map(|p| p.series.iter().flat_map(|(_, pts)| pts.iter().map(|p| p.1)))
        .filter(|v| v.is_finite());
    let (lo, hi) = values.fold((0.0f64, 1.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    plot::line_panels(
        &dir.join(&f.file),
        &f.title,
        2,
        &panels,
        (lo, hi * 1.1),
        &f.x_label,
        &f.y_label,
    )
}
