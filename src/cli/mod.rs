//! Command-line interface: argument definitions and dispatch to one module per subcommand.

mod dataset;
mod eval;
mod kin;
mod paper;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// jointwatch: which joint of the arm has gone out of true.
#[derive(Debug, Parser)]
#[command(name = "jointwatch", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Kinematics on CSV: forward (fk) and inverse (ik) kinematics, model files.
    #[command(subcommand)]
    Kin(kin::KinCommand),
    /// Generate the paper's joint fault database (Table III) as a feed CSV.
    Dataset(dataset::DatasetArgs),
    /// Train a fault-diagnosis network on a labelled feed.
    Train(train::TrainArgs),
    /// Score a model on a labelled feed: psi, top-1, confusion, false alarms.
    Eval(eval::EvalArgs),
    /// Reproduce the paper's tables and comparisons.
    #[command(subcommand)]
    Paper(paper::PaperCommand),
}

/// Parses the command line, runs the subcommand, and turns an error into a message and a
/// non-zero exit code.
pub fn run() -> ExitCode {
    let cli = Cli::parse();
    init_logging();
    let result = match cli.command {
        Command::Kin(c) => kin::run(c),
        Command::Dataset(a) => dataset::run(a),
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Paper(c) => paper::run(c),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("jointwatch: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// Logs go to stderr through tracing; `JOINTWATCH_LOG` (or `RUST_LOG`) sets the filter.
fn init_logging() {
    let filter = std::env::var("JOINTWATCH_LOG")
        .or_else(|_| std::env::var("RUST_LOG"))
        .unwrap_or_else(|_| "info".into());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::new(filter))
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

/// Prints training progress to stderr at most a few times a second.
pub(crate) struct Progress {
    last: std::time::Instant,
    quiet: bool,
    label: String,
}

impl Progress {
    pub(crate) fn new(label: &str, quiet: bool) -> Self {
        Progress {
            last: std::time::Instant::now() - std::time::Duration::from_secs(1),
            quiet,
            label: label.into(),
        }
    }

    pub(crate) fn epoch(&mut self, e: &jointwatch::nn::train::EpochInfo) {
        if self.quiet || self.last.elapsed() < std::time::Duration::from_millis(250) {
            return;
        }
        self.last = std::time::Instant::now();
        eprintln!(
            "{} epoch {:>5}  train mse {:.3e}  val mse {:.3e}",
            self.label, e.epoch, e.train_mse, e.val_mse
        );
    }
}

/// A labelled feed read from a file, with the SHA-256 of its bytes.
pub(crate) struct LoadedFeed {
    pub feed: jointwatch::feed::Feed,
    pub sha256: String,
}

/// Reads a whole feed; bad rows are skipped and reported unless `strict`.
pub(crate) fn load_feed(path: &std::path::Path, strict: bool) -> anyhow::Result<LoadedFeed> {
    use anyhow::Context;
    use jointwatch::feed::{BadRows, Feed, FeedReader};
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let sha256 = jointwatch::model_file::sha256_hex(&bytes);
    let reader = FeedReader::new(bytes.as_slice(), &path.display().to_string())?;
    let feed = Feed::from_reader(
        reader,
        if strict {
            BadRows::Strict
        } else {
            BadRows::Skip
        },
    )?;
    if feed.bad_rows > 0 {
        tracing::warn!(
            "{}: skipped {} bad rows; first: {}",
            path.display(),
            feed.bad_rows,
            feed.bad_row_examples.join("; ")
        );
    }
    Ok(LoadedFeed { feed, sha256 })
}
