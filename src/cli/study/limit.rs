//! `jointwatch study limit`: each detector's delay beside the oracle's, per cell and offset,
//! with two joints at once and ramps (`jointwatch_offline::study::limit`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::Args;
use jointwatch_offline::study::limit::report::{self, CellFigures, NAMES};
use jointwatch_offline::study::limit::{LimitSettings, run_cell};
use jointwatch_offline::study::mismatch::{Condition, conditions};

#[derive(Debug, Args)]
pub struct LimitArgs {
    /// Only these cells, comma-separated (default: all): the cells of `study mismatch`
    /// (nominal, misregistered, anisotropic, dh-small, delay, joints-lag, drops-jitter,
    /// dh-large, combined) and of `study shift` but its rigid one (compliance, payload,
    /// warm-up, stiffer, softer, stiffer-factory, softer-combined, softer-creep).
    #[arg(long, value_delimiter = ',')]
    cells: Vec<String>,
    /// Step runs per joint and offset size (signs alternating): 4 gives 24 runs a size.
    #[arg(long, default_value_t = 4)]
    runs: usize,
    /// Two-joint runs per cell (the 15 pairs in turn).
    #[arg(long, default_value_t = 24)]
    pair_runs: usize,
    /// Three-joint runs per cell (the 20 triples in turn).
    #[arg(long, default_value_t = 20)]
    triple_runs: usize,
    /// Ramps per joint and size per cell (0.02 deg over 1 min, 0.05 over 10, 0.1 over 30).
    #[arg(long, default_value_t = 1)]
    ramp_runs: usize,
    /// Hours of healthy running per cell (false events per 8 h; 0: not measured).
    #[arg(long, default_value_t = 0.0)]
    healthy_hours: f64,
    /// Model (a residual-window model).
    #[arg(long, default_value = jointwatch_detect::registry::DEFAULT_MODEL)]
    model: String,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Seed of the runs and the commissioning.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Directory for the Markdown report and SVG figures.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write every run and the figures as JSON to this file (`-` for stdout).
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Every cell the study knows, the nominal one first.
fn all_cells() -> Vec<Condition> {
    let shift = jointwatch_offline::study::shift::cells::cells()
        .into_iter()
        .filter(|c| c.name != "rigid");
    conditions().into_iter().chain(shift).collect()
}

fn chosen(names: &[String]) -> Result<Vec<Condition>> {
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

fn print_cell(f: &CellFigures) {
    for z in &f.sizes {
        for (k, name) in NAMES.iter().enumerate() {
            let st = &z.within_2s[k];
            println!(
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
    println!(
        "{:<16} smallest offset within 2 s in 99% of runs: oracle {}, {}",
        f.cell,
        d(f.smallest_deg[0]),
        each(&|k| d(f.smallest_deg[k + 1]))
    );
    for (what, sets) in [("two", &f.pairs), ("three", &f.triples)] {
        let Some(p) = sets else { continue };
        println!(
            "{:<16} {what} joints at once ({} runs): all named within 1 s, no other: {}; every offset within 0.02 deg: {}",
            f.cell,
            p.runs,
            each(&|k| format!("{:.1}%", 100.0 * p.all_within_1s[k])),
            each(&|k| format!("{:.1}%", 100.0 * p.offsets_within_002[k]))
        );
    }
    if let Some(r) = &f.ramps {
        println!(
            "{:<16} 0.05 deg over 10 min ({} ramps): drift before 0.03 deg {:.0}%, fault before 0.03 deg {:.0}%, {} events on another joint (all ramps)",
            f.cell,
            r.runs,
            100.0 * r.drift_before_003,
            100.0 * r.fault_before_003,
            r.wrong_events
        );
    }
    if let Some(fa) = f.false_per_8h {
        println!(
            "{:<16} false events per 8 h: {}",
            f.cell,
            each(&|k| format!("{:.2}", fa[k]))
        );
    }
}

pub fn run(a: &LimitArgs) -> Result<ExitCode> {
    let started = std::time::Instant::now();
    if a.runs == 0 {
        bail!("--runs must be at least 1");
    }
    if !(a.healthy_hours >= 0.0 && a.healthy_hours.is_finite()) {
        bail!(
            "--healthy-hours {}: must be a number of hours >= 0",
            a.healthy_hours
        );
    }
    let cells = chosen(&a.cells)?;
    let model = super::inputs::residual_model(&a.model)?;
    let setup = super::inputs::plain_setup(model.clone(), a.threads);
    let s = LimitSettings {
        runs: a.runs,
        pair_runs: a.pair_runs,
        triple_runs: a.triple_runs,
        ramp_runs: a.ramp_runs,
        healthy_hours: a.healthy_hours,
        commission_s: 120.0,
        seed: a.seed,
    };
    println!(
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
    );
    let mut results = Vec::new();
    let mut figures = Vec::new();
    for (i, cell) in cells.iter().enumerate() {
        let t0 = std::time::Instant::now();
        let progress = |what: &str| {
            eprintln!(
                "[{}/{}] {}: {what} ({:.0} s)",
                i + 1,
                cells.len(),
                cell.name,
                t0.elapsed().as_secs_f64()
            )
        };
        eprintln!(
            "[{}/{}] {}: {}",
            i + 1,
            cells.len(),
            cell.name,
            cell.description
        );
        let r = run_cell(&setup, cell, &s, &progress)
            .map_err(|e| anyhow::anyhow!("cell {}: commissioning failed: {e}", cell.name))?;
        if r.oracle_missed > 0 {
            eprintln!(
                "{}: the oracle saw {} fewer projections than the engine made (poses released together)",
                cell.name, r.oracle_missed
            );
        }
        let f = report::figures(&r);
        print_cell(&f);
        figures.push(f);
        results.push(r);
    }
    let seconds = started.elapsed().as_secs_f64();
    eprintln!("done in {seconds:.0} s");
    if let Some(dir) = &a.out {
        let command = std::env::args().collect::<Vec<_>>().join(" ");
        report::write(dir, &figures, &s, &model.name, seconds, &command)?;
        eprintln!("report: {}", dir.join("report.md").display());
    }
    if let Some(j) = &a.json {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            settings: &'a LimitSettings,
            /// The detectors, in the order of every per-detector array.
            detectors: [&'static str; NAMES.len()],
            figures: &'a [CellFigures],
            cells: &'a [jointwatch_offline::study::limit::CellLimit],
        }
        let out = Out {
            settings: &s,
            detectors: NAMES,
            figures: &figures,
            cells: &results,
        };
        super::inputs::write_json(j, &out)?;
    }
    Ok(ExitCode::SUCCESS)
}
