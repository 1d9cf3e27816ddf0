//! `jointwatch study magnitude|noise|window`: detection on trajectories never used in training,
//! the network beside the reference GLRT, against offset size, noise level and window length.

mod drift;
mod limit;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use jointwatch_offline::study::suite::{self, ShiftOptions, SuiteSettings, residual_model};

#[derive(Debug, Subcommand)]
pub enum StudyCommand {
    /// Against the offset size (0.1, 0.2, 0.5, 1 deg) at the emulator's default noise, with the
    /// issue's targets checked and long healthy running.
    Magnitude(StudyArgs),
    /// Against the noise level (0.5, 1, 2, 4 x the default optical noise); the cell is
    /// commissioned at each level.
    Noise(StudyArgs),
    /// Against the window length (10, 25, 50, 100 samples); a network is trained for each.
    Window(StudyArgs),
    /// On cells that depart from the nominal model (DH error, misregistration, anisotropic
    /// noise, stream delay, drops and jitter, all together), each commissioned first, with the
    /// targets checked.
    Mismatch(StudyArgs),
    /// A production shift on a real arm (compliant joints, a pick-and-place payload, a
    /// warm-up from cold, each alone and together), commissioned cold, with fault episodes
    /// that come and go through the shift, the targets checked per cell.
    Shift(ShiftArgs),
    /// A joint zero that creeps (0.02 deg over a minute, 0.05 over 10, 0.1 over 30) on a
    /// commissioned cell: when each joint's health estimate reports the drift, at what true
    /// offset, and whether a fault is raised.
    Drift(drift::DriftArgs),
    /// How close each detector comes to what the samples allow: per run the oracle's delay
    /// (the CUSUM that knows the joint and the size) beside each detector's, offsets of
    /// 0.01-0.25 deg, two joints at once and slow ramps, on the nominal cell and the cells of
    /// `study mismatch` and `study shift`, each commissioned; the targets checked per cell.
    Limit(limit::LimitArgs),
}

#[derive(Debug, Args)]
pub struct ShiftArgs {
    /// Hours of each cell's shift.
    #[arg(long, default_value_t = 8.0)]
    hours: f64,
    /// Fault episodes in each shift (at least 45 s apart).
    #[arg(long, default_value_t = 48)]
    episodes: usize,
    /// Only these cells, comma-separated (default: all): rigid, compliance, payload, warm-up,
    /// stiffer, softer, stiffer-factory, softer-combined, softer-creep.
    #[arg(long, value_delimiter = ',')]
    cells: Vec<String>,
    /// Model (a residual-window model).
    #[arg(long, default_value = jointwatch_detect::registry::DEFAULT_MODEL)]
    model: String,
    /// Worker threads (one cell each).
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Seed of the program, the episodes and the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    report: ReportArgs,
}

/// Where a study's report goes.
#[derive(Debug, Args, Default)]
pub struct ReportArgs {
    /// Directory for the Markdown report and SVG figures.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the figures as JSON to this file (`-` for stdout).
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct StudyArgs {
    /// Model for the magnitude and noise studies (a residual-window model).
    #[arg(long, default_value = jointwatch_detect::registry::DEFAULT_MODEL)]
    model: String,
    /// Runs per joint and setting (default: 100 for magnitude, 50 for mismatch, 20 otherwise).
    #[arg(long)]
    runs: Option<usize>,
    /// Hours of healthy running per setting (default: 8 for magnitude and mismatch, 0.5
    /// otherwise).
    #[arg(long)]
    healthy_hours: Option<f64>,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Seed of the study's runs (programs, onsets, noise).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    report: ReportArgs,
    /// Commission each cell as before the arm's calibration: base and tool registration and
    /// the noise only, no kinematics, no stream delay (to see what the calibration buys).
    #[arg(long)]
    registration_only: bool,
}

/// Writes a study's figures as JSON to `path` (`-` for stdout).
pub(crate) fn write_json(path: &Path, figures: &impl serde::Serialize) -> Result<()> {
    let text = serde_json::to_string_pretty(figures)? + "\n";
    if path.as_os_str() == "-" {
        print!("{text}");
    } else {
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

impl StudyArgs {
    fn settings(&self) -> Result<SuiteSettings> {
        Ok(SuiteSettings {
            model: residual_model(&self.model)?,
            model_spec: self.model.clone(),
            runs: self.runs,
            healthy_hours: self.healthy_hours,
            threads: self.threads,
            seed: self.seed,
            registration_only: self.registration_only,
        })
    }
}

impl ShiftArgs {
    fn options(&self) -> Result<ShiftOptions> {
        Ok(ShiftOptions {
            model: residual_model(&self.model)?,
            model_spec: self.model.clone(),
            hours: self.hours,
            episodes: self.episodes,
            cells: self.cells.clone(),
            threads: self.threads,
            seed: self.seed,
        })
    }
}

pub fn run(c: StudyCommand) -> Result<ExitCode> {
    let started = Instant::now();
    let (mut result, report) = match c {
        StudyCommand::Drift(a) => return drift::run(&a),
        StudyCommand::Limit(a) => return limit::run(&a),
        StudyCommand::Magnitude(a) => (suite::magnitude(&a.settings()?)?, a.report),
        StudyCommand::Noise(a) => (suite::noise(&a.settings()?)?, a.report),
        StudyCommand::Window(a) => (suite::window(&a.settings()?)?, a.report),
        StudyCommand::Mismatch(a) => (suite::mismatch(&a.settings()?)?, a.report),
        StudyCommand::Shift(a) => (suite::shift(&a.options()?)?, a.report),
    };
    result.seconds = started.elapsed().as_secs_f64();
    print!("{}", jointwatch_offline::study::table::table(&result));
    eprintln!("done in {:.0} s", result.seconds);
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    if let Some(dir) = &report.out {
        jointwatch_offline::study::report::write(dir, &result, &command)?;
        eprintln!("report: {}", dir.join("report.md").display());
    }
    if let Some(j) = &report.json {
        write_json(j, &result)?;
    }
    Ok(ExitCode::SUCCESS)
}
