//! `jointwatch study drift`: slow ramps of a joint zero on a commissioned cell, and when each
//! is reported as a drift (`jointwatch_offline::study::drift`).

use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::Args;
use jointwatch_detect::engine::Detector;
use jointwatch_offline::study::drift::{RAMPS, drift_runs, table};
use jointwatch_offline::study::mismatch::conditions;
use jointwatch_offline::study::suite::{plain_setup, residual_model};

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

pub fn run(a: &DriftArgs) -> Result<ExitCode> {
    let started = std::time::Instant::now();
    let model = residual_model(&a.model)?;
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
    let mut setup = plain_setup(model, a.threads);
    setup.optical = condition.optical;
    setup.cell = condition.cell.clone();
    eprintln!(
        "{}: {}; commissioning on 120 s, then {} ramps",
        condition.name,
        condition.description,
        RAMPS.len() * 6 * a.runs
    );
    let runs = drift_runs(&setup, 120.0, a.runs, a.seed, a.detector)?;
    print!("{}", table(&runs));
    eprintln!("done in {:.0} s", started.elapsed().as_secs_f64());
    if let Some(j) = &a.json {
        super::write_json(j, &runs)?;
    }
    Ok(ExitCode::SUCCESS)
}
