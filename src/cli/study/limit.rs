//! `jointwatch study limit`: each detector's delay beside the oracle's, per cell and offset,
//! with two joints at once and ramps (`jointwatch_offline::study::limit`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::Args;
use jointwatch_offline::study::limit::table::{cell_lines, chosen, header};
use jointwatch_offline::study::limit::{LimitSettings, report, study};
use jointwatch_offline::study::suite::{plain_setup, residual_model};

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
    let model = residual_model(&a.model)?;
    let setup = plain_setup(model.clone(), a.threads);
    let s = LimitSettings {
        runs: a.runs,
        pair_runs: a.pair_runs,
        triple_runs: a.triple_runs,
        ramp_runs: a.ramp_runs,
        healthy_hours: a.healthy_hours,
        commission_s: 120.0,
        seed: a.seed,
    };
    println!("{}", header());
    let study = study::run_cells(&setup, &cells, &s, |f| print!("{}", cell_lines(f)))?;
    let seconds = started.elapsed().as_secs_f64();
    eprintln!("done in {seconds:.0} s");
    if let Some(dir) = &a.out {
        let command = std::env::args().collect::<Vec<_>>().join(" ");
        report::write(dir, &study.figures, &s, &model.name, seconds, &command)?;
        eprintln!("report: {}", dir.join("report.md").display());
    }
    if let Some(j) = &a.json {
        super::write_json(j, &study)?;
    }
    Ok(ExitCode::SUCCESS)
}
