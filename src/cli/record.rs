//! `jointwatch record`: a cell's pose samples, fault events and status into an MCAP recording;
//! and `jointwatch convert`: a feed between CSV and MCAP.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use jointwatch_feed::mcap::{McapFeedWriter, is_mcap, read_feed};
use jointwatch_feed::{FeedColumns, FeedReader, feed_bytes};
use jointwatch_ipc::RobotName;
use jointwatch_record::{RecordConfig, run as run_record};

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// A robot to record (repeat for more).
    #[arg(long = "robot", required = true)]
    robots: Vec<String>,
    /// The recording (MCAP).
    #[arg(short = 'o', long)]
    output: PathBuf,
    /// Stop after this many seconds (default: at Ctrl-C / SIGTERM).
    #[arg(long)]
    duration: Option<f64>,
    /// Write each robot's views (poses, joints, residual) at most this often, Hz; 0 with
    /// every sample. The feed channel keeps every sample.
    #[arg(long, default_value_t = 50.0)]
    view_rate: f64,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    ipc: super::IpcArgs,
}

pub fn record(a: RecordArgs) -> Result<ExitCode> {
    if !is_mcap(&a.output) {
        bail!(
            "-o {}: a recording is an MCAP file: give it the .mcap extension",
            a.output.display()
        );
    }
    let robots = a
        .robots
        .iter()
        .map(|r| RobotName::new(r).with_context(|| format!("--robot '{r}'")))
        .collect::<Result<Vec<_>>>()?;
    if let Some(d) = a.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration must be a positive number of seconds");
    }
    let cfg = RecordConfig {
        robots,
        output: a.output.clone(),
        duration: a.duration.map(Duration::from_secs_f64),
        domain: a.ipc.domain()?,
        view_every_ns: view_interval(a.view_rate)?,
    };
    let s = run_record(&cfg, || {})?;
    if a.json {
        println!("{}", serde_json::to_string(&s)?);
    }
    for r in &s.robots {
        eprintln!(
            "{}: {} samples, {} events, {} status recorded; {} lost (sequence gaps), {} not measurable (not recorded)",
            r.robot, r.samples, r.events, r.statuses, r.lost, r.not_measurable
        );
    }
    eprintln!(
        "recorded {:.1} s into {} ({} bytes)",
        s.seconds, s.output, s.bytes
    );
    Ok(ExitCode::SUCCESS)
}

/// The view interval of a `--view-rate` in Hz (0: every row).
fn view_interval(rate: f64) -> Result<u64> {
    if !(rate.is_finite() && (0.0..=100_000.0).contains(&rate)) {
        bail!("--view-rate must be 0..100000 Hz");
    }
    Ok(if rate == 0.0 { 0 } else { (1e9 / rate) as u64 })
}

#[derive(Debug, Args)]
pub struct ConvertArgs {
    /// The feed to read: CSV, or an MCAP recording.
    input: PathBuf,
    /// The feed to write: `.mcap` for MCAP, anything else for CSV.
    output: PathBuf,
    /// The robot's name in the MCAP written (its channels are /ROBOT/...).
    #[arg(long, default_value = "robot1")]
    robot: String,
    /// Of an MCAP recording with several robots, the robot whose feed to read.
    #[arg(long)]
    feed_robot: Option<String>,
    /// Write the views (poses, joints, residual) at most this often, Hz; 0 with every row.
    #[arg(long, default_value_t = 50.0)]
    view_rate: f64,
}

pub fn convert(a: ConvertArgs) -> Result<ExitCode> {
    let name = a.input.display().to_string();
    let out = a.output.display().to_string();
    if is_mcap(&a.input) {
        // MCAP to CSV: the rows exactly as stored; a damaged file gives the rows before the
        // damage, and exit 2 naming its offset.
        let bytes = std::fs::read(&a.input).with_context(|| format!("cannot read {name}"))?;
        let feed = read_feed(&bytes, &name, a.feed_robot.as_deref())?;
        let cols = FeedColumns {
            joints: feed.rows.iter().any(|r| r.q.is_some()),
            joint_times: feed.rows.iter().any(|r| r.joints_t_s.is_some()),
            labels: feed.rows.iter().any(|r| r.label.is_some()),
            signals: jointwatch_feed::SignalColumns::of(feed.rows.iter().map(|r| &r.signals)),
        };
        if is_mcap(&a.output) {
            bail!("{out}: MCAP to MCAP is a copy; give a .csv output");
        }
        jointwatch_util::output::write(&a.output, &feed_bytes(&feed.meta, cols, &feed.rows))
            .with_context(|| format!("cannot write {out}"))?;
        eprintln!(
            "{name}: {} rows of robot {} -> {out}",
            feed.rows.len(),
            feed.robot
        );
        if let Some(d) = feed.damage {
            eprintln!(
                "jointwatch: error: {name}: the MCAP file stops making sense {d}; the {} rows before it are in {out}",
                feed.rows.len()
            );
            return Ok(ExitCode::from(2));
        }
        return Ok(ExitCode::SUCCESS);
    }
    if !is_mcap(&a.output) {
        bail!("{out}: CSV to CSV is a copy; give a .mcap output");
    }
    RobotName::new(&a.robot).with_context(|| format!("--robot '{}'", a.robot))?;
    // CSV to MCAP: strict, so that what is written is the whole feed.
    let mut feed = FeedReader::open(&a.input)?;
    let mut w = McapFeedWriter::create(&a.output, feed.meta())?;
    w.set_view_interval(view_interval(a.view_rate)?);
    let id = w.add_robot(&a.robot)?;
    let mut n = 0u64;
    while let Some(r) = feed.next_row() {
        let row = r?;
        w.write_row(id, &row, (row.t_s.max(0.0) * 1e9) as u64)?;
        n += 1;
    }
    w.finish()?;
    eprintln!("{name}: {n} rows -> {out} (robot {})", a.robot);
    Ok(ExitCode::SUCCESS)
}
