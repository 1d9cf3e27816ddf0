//! `jointwatch study drift`: slow ramps of a joint zero on a commissioned cell, and when each
//! is reported as a drift (`jointwatch_offline::study::drift`).

use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::Args;
use jointwatch_detect::engine::Detector;
use jointwatch_offline::study::drift::{DriftRun, RAMPS, drift_runs};
use jointwatch_offline::study::mismatch::conditions;

#[derive(Debug, Args)]
pub struct DriftArgs {
    /// Model (a residual-window model).
    #[arg(long, default_value = jointwatch_detect::registry::DEFAULT_MODEL)]
    model: String,
    /// Ramps per joint and size (signs alternating).
    #[arg(long, default_value_t = 2)]
    runs: usize,
    /// The cell, by its `study mismatch` name (nominal, misregistered, anisotropic, dh-small,
    /// delay, joints-lag, drops-jitter, dh-large, combined).
    #[arg(long, default_value = "nominal")]
    cell: String,
    /// Which detector decides faults beside the drift warning.
    #[arg(long, value_parser = crate::cli::named::<Detector>(), default_value = "network-sequential")]
    detector: Detector,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Seed of the runs (programs, noise) and the commissioning.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write every run as JSON to this file (`-` for stdout).
    #[arg(long)]
    json: Option<std::path::PathBuf>,
}

/// The share of `runs` for which `f` holds, in percent.
fn pct(runs: &[&DriftRun], f: impl Fn(&DriftRun) -> bool) -> f64 {
    100.0 * runs.iter().filter(|r| f(r)).count() as f64 / runs.len().max(1) as f64
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub fn run(a: &DriftArgs) -> Result<ExitCode> {
    let started = std::time::Instant::now();
    let model = super::inputs::residual_model(&a.model)?;
    let Some(condition) = conditions().into_iter().find(|c| c.name == a.cell) else {
        bail!(
            "--cell {}: no such cell (use one of {})",
            a.cell,
            conditions()
                .iter()
                .map(|c| c.name)
                .collect::<Vec<_>>()
                .join(", ")
        );
    };
    let mut setup = super::inputs::plain_setup(model, a.threads);
    setup.optical = condition.optical;
    setup.cell = condition.cell.clone();
    eprintln!(
        "{}: {}; commissioning on 120 s, then {} ramps",
        condition.name,
        condition.description,
        RAMPS.len() * 6 * a.runs
    );
    let runs = drift_runs(&setup, 120.0, a.runs, a.seed, a.detector)?;
    println!(
        "{:<16} {:>5} {:>7} {:>12} {:>12} {:>8} {:>12} {:>12} {:>6} {:>6}",
        "ramp",
        "runs",
        "drift%",
        "drift_at_med",
        "drift_at_max",
        "raised%",
        "raise_at_med",
        "raise_at_max",
        "wrong",
        "early"
    );
    let mut target = None;
    for &(deg, ramp_s) in &RAMPS {
        let these: Vec<&DriftRun> = runs
            .iter()
            .filter(|r| r.deg.abs() == deg && r.ramp_s == ramp_s)
            .collect();
        let at: Vec<f64> = these
            .iter()
            .filter_map(|r| r.drift_true_deg.map(f64::abs))
            .collect();
        let max_at = at.iter().copied().fold(f64::NAN, f64::max);
        let raised_at: Vec<f64> = these
            .iter()
            .filter_map(|r| r.raised_true_deg.map(f64::abs))
            .collect();
        let max_raised = raised_at.iter().copied().fold(f64::NAN, f64::max);
        let wrong: u32 = these.iter().map(|r| r.wrong_drifts + r.wrong_raises).sum();
        let early: u32 = these.iter().map(|r| r.early_events + r.early_drifts).sum();
        println!(
            "{:<16} {:>5} {:>7.1} {:>8.4} deg {:>8.4} deg {:>8.1} {:>8.4} deg {:>8.4} deg {:>6} {:>6}",
            format!("{deg} deg/{:.0} min", ramp_s / 60.0),
            these.len(),
            pct(&these, |r| r.drift_s.is_some()),
            median(at),
            max_at,
            pct(&these, |r| r.raised_s.is_some()),
            median(raised_at),
            max_raised,
            wrong,
            early
        );
        if deg == 0.05 && ramp_s == 600.0 {
            let before = |t: Option<f64>| t.is_some_and(|t| t.abs() < 0.03);
            let as_drift = pct(&these, |r| before(r.drift_true_deg));
            let either = pct(&these, |r| {
                before(r.drift_true_deg) || before(r.raised_true_deg)
            });
            target = Some((as_drift, either, wrong));
        }
    }
    if let Some((as_drift, either, wrong)) = target {
        let verdict = |ok: bool| if ok { "met" } else { "NOT MET" };
        println!(
            "target: 0.05 deg over 10 min reported as drift on the right joint before 0.03 deg: {as_drift:.1}% of runs -> {}",
            verdict(as_drift >= 100.0 && wrong == 0)
        );
        println!(
            "        as a drift or a fault on the right joint before 0.03 deg: {either:.1}% of runs, {wrong} events on another joint -> {}",
            verdict(either >= 100.0 && wrong == 0)
        );
    }
    eprintln!("done in {:.0} s", started.elapsed().as_secs_f64());
    if let Some(j) = &a.json {
        super::inputs::write_json(j, &runs)?;
    }
    Ok(ExitCode::SUCCESS)
}
