//! `jointwatch paper table4|ik-compare|kpca`: the paper's studies, with reports.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Args, Subcommand};
use jointwatch_nn::TrainerKind;
use jointwatch_offline::paper::{
    ik_compare, ik_compare_report, kpca_report, kpca_study, table4, table4_report, tables,
};

#[derive(Debug, Subcommand)]
pub enum PaperCommand {
    /// Table IV: the nine cells, trained with LM and with the paper's plain gradient descent.
    Table4(Table4Args),
    /// Section 4.2: the inverse-kinematics method against the network, with measurement errors.
    IkCompare(StudyArgs),
    /// Fig. 7: kernel PCA fitted on healthy poses, per-joint contributions, beside the network.
    Kpca(StudyArgs),
    /// Section 5: the paper's network (trained on simulation) on measurements of the emulated
    /// rig, with the residual model beside it.
    Experiment(StudyArgs),
}

/// Arguments of the studies that train the paper's 250 Hz network once.
#[derive(Debug, Args)]
pub struct StudyArgs {
    #[command(flatten)]
    report: ReportArgs,
    /// Seed of the measurement noise, the weights and the split.
    #[arg(long, default_value_t = 1)]
    seed: u64,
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
    #[arg(long, value_parser = super::named::<TrainerKind>(), value_delimiter = ',', default_values = ["lm", "gd"])]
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
        PaperCommand::IkCompare(a) => run_ik_compare(a),
        PaperCommand::Kpca(a) => run_kpca(a),
        PaperCommand::Experiment(a) => run_experiment(a),
    }
}

fn command_line() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

/// Writes the Markdown report (if `--out`) and the JSON (if `--json`) of a finished study.
fn emit<T: serde::Serialize + ?Sized>(
    report: &ReportArgs,
    seconds: f64,
    json: &T,
    write_md: impl FnOnce(&std::path::Path, &str) -> Result<()>,
) -> Result<ExitCode> {
    eprintln!("done in {seconds:.0} s");
    if let Some(dir) = &report.out {
        write_md(dir, &command_line())?;
        eprintln!("report: {}", dir.join("report.md").display());
    }
    if let Some(j) = &report.json {
        super::study::write_json(j, &json)?;
    }
    Ok(ExitCode::SUCCESS)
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
    let run = table4::run(&o, &|c| eprintln!("{}", tables::table4_progress(c)));
    print!("{}", tables::table4(&run));
    let cells: Vec<&table4::Table4Cell> = run.cells.iter().map(|(c, _)| c).collect();
    emit(&a.report, run.seconds, &cells, |dir, cmd| {
        table4_report::write(dir, &run, cmd)
    })
}

fn run_ik_compare(a: StudyArgs) -> Result<ExitCode> {
    let o = table4::Table4Options {
        seed: a.seed,
        ..Default::default()
    };
    eprintln!(
        "section 4.2: training the 250 Hz / 0.5 deg network, then IK and network on three measurement-error cases"
    );
    let r = ik_compare::run(&o);
    print!("{}", tables::ik_compare(&r));
    emit(&a.report, r.seconds, &r, |dir, cmd| {
        ik_compare_report::write(dir, &r, cmd)
    })
}

fn run_kpca(a: StudyArgs) -> Result<ExitCode> {
    let o = table4::Table4Options {
        seed: a.seed,
        ..Default::default()
    };
    eprintln!(
        "Fig. 7: training the 250 Hz / 1 deg network, fitting KPCA on its healthy training rows"
    );
    let r = kpca_study::run(&o);
    print!("{}", tables::kpca(&r));
    emit(&a.report, r.seconds, &r, |dir, cmd| {
        kpca_report::write(dir, &r, cmd)
    })
}

fn run_experiment(a: StudyArgs) -> Result<ExitCode> {
    let o = table4::Table4Options {
        seed: a.seed,
        ..Default::default()
    };
    eprintln!(
        "section 5: training the paper's network on the 250 Hz / 0.5 deg simulation, testing on the emulated rig"
    );
    let residual = jointwatch_detect::model_file::ModelFile::from_json(
        jointwatch_detect::registry::BUILTIN_RESIDUAL_MODEL,
        "builtin:residual",
    )?;
    let r = jointwatch_offline::paper::experiment::run(&o, &residual, "builtin:residual");
    print!("{}", tables::experiment(&r));
    emit(&a.report, r.seconds, &r, |dir, cmd| {
        jointwatch_offline::paper::experiment::write(dir, &r, cmd)
    })
}
