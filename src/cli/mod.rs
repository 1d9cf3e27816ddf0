//! Command-line interface: argument definitions and dispatch to one module per subcommand.

mod bench;
mod bench_live;
mod bridge;
mod bridge_zenoh;
mod cell;
mod commission;
mod config;
mod daemon;
mod dataset;
mod demo;
mod diagnose;
mod eval;
mod history;
mod ipc;
mod kin;
mod live;
mod paper;
mod produce;
mod record;
mod sensor;
mod study;
mod train;
mod watch;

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
    /// The whole pipeline on embedded defaults: emulator, daemon and watcher, a fault injected
    /// and cleared; ends by itself in about 20 s.
    Demo(demo::DemoArgs),
    /// Kinematics on CSV: forward (fk) and inverse (ik) kinematics, model files.
    #[command(subcommand)]
    Kin(kin::KinCommand),
    /// Generate the paper's joint fault database (Table III) as a feed CSV.
    Dataset(Box<dataset::DatasetArgs>),
    /// Train a fault-diagnosis network on a labelled feed.
    Train(train::TrainArgs),
    /// Score a model on a labelled feed: psi, top-1, confusion, false alarms.
    Eval(eval::EvalArgs),
    /// Reproduce the paper's tables and comparisons.
    #[command(subcommand)]
    Paper(paper::PaperCommand),
    /// Publish pose samples of one robot: from the emulated rig or a recorded feed.
    #[command(subcommand)]
    Produce(produce::ProduceCommand),
    /// Run the inference daemon: pose samples in, fault events and status heartbeats out.
    Daemon(daemon::DaemonArgs),
    /// Print a robot's fault events and status as they arrive.
    Watch(watch::WatchArgs),
    /// Run the daemon's pipeline over a recorded feed: the events it would raise, and latency
    /// and accuracy when the feed has labels.
    Diagnose(diagnose::DiagnoseArgs),
    /// Check a daemon configuration file, or print the default one.
    #[command(subcommand)]
    Config(config::ConfigCommand),
    /// Learn a cell's healthy baseline (residual registration, noise) from a healthy recording.
    Commission(commission::CommissionArgs),
    /// Online detection studies on unseen trajectories: the network beside the reference GLRT.
    #[command(subcommand)]
    Study(study::StudyCommand),
    /// Benchmarks across processes: end-to-end latency against raw iceoryx2, daemon
    /// throughput and CPU share.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Shared-memory housekeeping for an installed cell.
    #[command(subcommand)]
    Ipc(ipc::IpcCommand),
    /// Read a sensor directly, to check it before a producer uses it.
    #[command(subcommand)]
    Sensor(sensor::SensorCommand),
    /// Record a cell's pose samples, fault events and status as MCAP (Foxglove opens it;
    /// replay, diagnose and commission read it back).
    Record(record::RecordArgs),
    /// Keep every robot's joint health (each joint's offset estimate a minute) and events in
    /// SQLite, over weeks.
    History(history::HistoryArgs),
    /// Convert a feed between CSV and MCAP (by the output's extension).
    Convert(record::ConvertArgs),
    /// Bridges beyond the cell PC: fault events and status to the plant's MQTT broker; the
    /// iceoryx2 services to other cell PCs over Zenoh.
    #[command(subcommand)]
    Bridge(bridge::BridgeCommand),
}

/// The parser of a library enumeration's names: `--help` lists them, anything else is refused
/// with the list.
pub(crate) fn named<T: jointwatch_util::named::Named + Send + Sync>()
-> impl clap::builder::TypedValueParser<Value = T> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(T::ALL.iter().map(|v| v.name()))
        .map(|s| T::from_name(&s).expect("clap accepted only listed names"))
}

/// Parses the command line, runs the subcommand, and turns an error into a message and a
/// non-zero exit code.
pub fn run() -> ExitCode {
    let cli = Cli::parse();
    init_logging();
    let result = match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Kin(c) => kin::run(c),
        Command::Dataset(a) => dataset::run(*a),
        Command::Train(a) => train::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Paper(c) => paper::run(c),
        Command::Produce(c) => produce::run(c),
        Command::Daemon(a) => daemon::run(a),
        Command::Watch(a) => watch::run(a),
        Command::Diagnose(a) => diagnose::run(a),
        Command::Study(c) => study::run(c),
        Command::Commission(a) => commission::run(a),
        Command::Config(c) => config::run(c),
        Command::Bench(c) => bench::run(c),
        Command::Ipc(c) => ipc::run(c),
        Command::Sensor(c) => sensor::run(c),
        Command::Bridge(c) => bridge::run(c),
        Command::Record(a) => record::record(a),
        Command::History(a) => history::run(a),
        Command::Convert(a) => record::convert(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("jointwatch: error: {}", message(&e));
            ExitCode::from(2)
        }
    }
}

/// The error and its causes, `: `-separated, each cause left out where the message before it
/// already ends with it (the library's errors name their cause in their own message).
fn message(e: &anyhow::Error) -> String {
    let mut out = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        if !out.ends_with(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
    }
    out
}

/// Logs go through tracing: to the systemd journal (with fields) when the process runs under
/// systemd with its output in the journal (`$JOURNAL_STREAM`), to stderr otherwise.
/// `JOINTWATCH_LOG` (or `RUST_LOG`) sets the filter.
fn init_logging() {
    use tracing_subscriber::prelude::*;
    let filter = std::env::var("JOINTWATCH_LOG")
        .or_else(|_| std::env::var("RUST_LOG"))
        .unwrap_or_else(|_| "info".into());
    let filter = tracing_subscriber::EnvFilter::new(filter);
    if std::env::var_os("JOURNAL_STREAM").is_some()
        && let Ok(journald) = tracing_journald::layer()
    {
        let _ = tracing_subscriber::registry()
            .with(filter)
            .with(journald.with_syslog_identifier("jointwatch".into()))
            .try_init();
        return;
    }
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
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

    pub(crate) fn epoch(&mut self, e: &jointwatch_nn::train::EpochInfo) {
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

/// What to do with a feed's bad rows.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct RowArgs {
    /// Stop at the first bad row instead of skipping it.
    #[arg(long)]
    pub strict: bool,
    /// Fail when more than this share of the rows is bad (0..1): a run on what is left would
    /// not stand for the recording.
    #[arg(long, default_value_t = jointwatch_feed::MAX_BAD_SHARE, value_parser = parse_share)]
    pub max_bad_share: f64,
    /// Of an MCAP recording (`.mcap`) with several robots, the robot whose feed to read.
    #[arg(long)]
    pub feed_robot: Option<String>,
}

/// A producer's publish rate: in (0, 10000] Hz.
pub(crate) fn check_rate(rate: f64) -> anyhow::Result<()> {
    if !(rate.is_finite() && rate > 0.0 && rate <= 10_000.0) {
        anyhow::bail!("--rate must be in (0, 10000] Hz");
    }
    Ok(())
}

/// A share in 0..1.
fn parse_share(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        Ok(v) => Err(format!("{v} is not a share between 0 and 1")),
        Err(e) => Err(e.to_string()),
    }
}

impl RowArgs {
    pub(crate) fn policy(&self) -> jointwatch_feed::RowPolicy {
        jointwatch_feed::RowPolicy {
            bad: if self.strict {
                jointwatch_feed::BadRows::Strict
            } else {
                jointwatch_feed::BadRows::Skip
            },
            max_bad_share: self.max_bad_share,
        }
    }
}

/// Reads a whole feed under these flags (`jointwatch_offline::loaded_feed`).
pub(crate) fn load_feed(
    path: &std::path::Path,
    rows: &RowArgs,
) -> anyhow::Result<jointwatch_offline::loaded_feed::LoadedFeed> {
    jointwatch_offline::loaded_feed::load_feed(path, rows.feed_robot.as_deref(), rows.policy())
}

/// Which iceoryx2 domain to join: these flags (or `JOINTWATCH_DOMAIN` /
/// `JOINTWATCH_ICEORYX_ROOT`), else the cell's installed settings (`/etc/jointwatch/ipc.env`,
/// or the file `JOINTWATCH_IPC_ENV` names), else domain `jointwatch` under `/tmp/iceoryx2`.
#[derive(Debug, Clone, clap::Args)]
pub(crate) struct IpcArgs {
    /// iceoryx2 domain: every process of a cell must use the same one (default: the cell's
    /// installed settings, else `jointwatch`).
    #[arg(long, env = "JOINTWATCH_DOMAIN")]
    pub domain: Option<String>,
    /// iceoryx2 root directory (default: the cell's installed settings, else /tmp/iceoryx2/).
    #[arg(long, env = "JOINTWATCH_ICEORYX_ROOT")]
    pub iceoryx_root: Option<String>,
}

impl IpcArgs {
    pub(crate) fn domain(&self) -> anyhow::Result<jointwatch_ipc::DomainConfig> {
        Ok(jointwatch_ipc::DomainConfig::resolve(
            self.domain.as_deref(),
            self.iceoryx_root.as_deref(),
        )?)
    }
}

/// Parses a comma-separated list of finite numbers, naming the flag in errors.
pub(crate) fn parse_list(s: &str, flag: &str) -> anyhow::Result<Vec<f64>> {
    s.split(',')
        .map(str::trim)
        .map(|p| match p.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => anyhow::bail!("{flag}: '{p}' is not a finite number"),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::message;

    #[test]
    fn a_cause_the_message_already_names_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = anyhow::Error::new(jointwatch_feed::FeedError::Open {
            path: "run.csv".into(),
            source: io,
        });
        assert_eq!(message(&e), "cannot open feed run.csv: no such file");
        let e = anyhow::anyhow!("inner").context("outer");
        assert_eq!(message(&e), "outer: inner");
    }
}
