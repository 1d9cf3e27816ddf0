//! `jointwatch paper table4|ik-compare|kpca`: the paper's studies, with reports.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use jointwatch::nn::TrainerKind;
use jointwatch::paper::{table4, table4_report};

#[derive(Debug, Subcommand)]
pub enum PaperCommand {
    /// Table IV: the nine cells, trained with LM and with the paper's plain gradient descent.
    Table4(Table4Args),
}

/// Where the report goes.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Directory for the Markdown report and SVG figures.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the figures as JSON to this file (`-` for stdout).
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct Table4Args {
    #[command(flatten)]
    report: ReportArgs,
    /// Trainers to run each cell with.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [TrainerKind::Lm, TrainerKind::Gd])]
    trainers: Vec<TrainerKind>,
    /// Seed of the weights and of the split.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Epoch limit of lm/scg (MATLAB's default 1000).
    #[arg(long, default_value_t = 1000)]
    lm_max_epochs: usize,
    /// Cap on epochs x training rows for lm/scg (keeps the 1250 Hz cells affordable).
    #[arg(long, default_value_t = 10_000_000)]
    lm_row_epoch_budget: usize,
    /// Epoch limit of gd.
    #[arg(long, default_value_t = 400)]
    gd_max_epochs: usize,
    /// Initialisations per cell while the validation MSE stays above 1e-4 (best kept).
    #[arg(long, default_value_t = 2)]
    restarts: usize,
    /// Only these frequencies (Hz), e.g. --freq 50,250.
    #[arg(long, value_delimiter = ',')]
    freq: Vec<f64>,
}

pub fn run(c: PaperCommand) -> Result<ExitCode> {
    match c {
        PaperCommand::Table4(a) => run_table4(a),
    }
}

fn command_line() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

fn write_json(path: &PathBuf, value: &impl serde::Serialize) -> Result<()> {
    let text = serde_json::to_string_pretty(value)? + "\n";
    if path.as_os_str() == "-" {
        print!("{text}");
    } else {
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

fn run_table4(a: Table4Args) -> Result<ExitCode> {
    let o = table4::Table4Options {
        trainers: a.trainers,
        seed: a.seed,
        threads: a.threads,
        lm_max_epochs: a.lm_max_epochs,
        lm_row_epoch_budget: a.lm_row_epoch_budget,
        gd_max_epochs: a.gd_max_epochs,
        only_freqs: a.freq,
        restarts: a.restarts.max(1),
        ..Default::default()
    };
    eprintln!(
        "Table IV: {} cells x {} trainers on {} threads",
        9,
        o.trainers.len(),
        o.threads
    );
    let run = table4::run(&o, &|c| {
        eprintln!(
            "  {:>6} Hz {:>4} deg {:>3}: psi {:6.2}% (paper {:6.2}%)  top-1 {:6.2}%  {} epochs, {:.1} s",
            c.freq_hz,
            c.fault_deg,
            c.trainer,
            c.psi,
            c.paper_psi,
            c.top1,
            c.epochs,
            c.train_seconds
        );
    });
    println!(
        "{:>6} {:>5} {:>4} {:>9} {:>8} {:>8} {:>9}",
        "f_hz", "deg", "tr", "paper_psi", "psi", "top1", "zero_psi"
    );
    for (c, _) in &run.cells {
        println!(
            "{:>6} {:>5} {:>4} {:>9.2} {:>8.2} {:>8.2} {:>9.2}",
            c.freq_hz, c.fault_deg, c.trainer, c.paper_psi, c.psi, c.top1, c.zero_baseline_psi
        );
    }
    eprintln!("done in {:.0} s", run.seconds);
    if let Some(dir) = &a.report.out {
        table4_report::write(dir, &run, &command_line())?;
        eprintln!("report: {}", dir.join("report.md").display());
    }
    if let Some(j) = &a.report.json {
        let cells: Vec<&table4::Table4Cell> = run.cells.iter().map(|(c, _)| c).collect();
        write_json(j, &cells)?;
    }
    Ok(ExitCode::SUCCESS)
}
