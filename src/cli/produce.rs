//! `jointwatch produce emulate|replay`: publishes pose samples of one robot over iceoryx2, from
//! the emulated rig or from a recorded feed.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use jointwatch::feed::{FeedColumns, FeedMeta, FeedReader, FeedWriter};
use jointwatch::kin::RobotModel;
use jointwatch::offline::emulated_dataset::ProgramSpec;
use jointwatch::rig::emulator::{Emulator, EmulatorConfig, FaultSpec, OrientationSource};
use jointwatch::rig::producer::{
    Delivery, Pacing, PosePublisher, ProducerSummary, run_emulation, run_replay,
};
use jointwatch::rig::sensors::imu::ImuNoise;
use jointwatch::rig::sensors::optitrack::OpticalNoise;
use jointwatch_ipc::RobotName;

use super::IpcArgs;

#[derive(Debug, Subcommand)]
pub enum ProduceCommand {
    /// Emulate the rig (UR10, optical tracker, WT61CL, controller joints) and publish in real time.
    Emulate(Box<EmulateArgs>),
    /// Replay a recorded feed CSV.
    Replay(ReplayArgs),
}

#[derive(Debug, Args)]
pub struct PaceArgs {
    /// Publish this many times faster than the samples' own times.
    #[arg(long, default_value_t = 1.0, conflicts_with = "max_rate")]
    speed: f64,
    /// Publish as fast as possible.
    #[arg(long)]
    max_rate: bool,
}

impl PaceArgs {
    fn pacing(&self) -> Result<Pacing> {
        if self.max_rate {
            return Ok(Pacing::MaxRate);
        }
        if !(self.speed.is_finite() && self.speed > 0.0) {
            bail!("--speed must be a positive number");
        }
        Ok(Pacing::Speed(self.speed))
    }
}

#[derive(Debug, Args)]
pub struct EmulateArgs {
    /// Robot name (names its services).
    #[arg(long)]
    robot: String,
    /// Motion program: paper (back and forth), random (point-to-point), or a waypoint CSV.
    #[arg(long, default_value = "paper")]
    program: String,
    /// Camera frame rate, Hz (the V120:Trio's native 120, or the paper's 250).
    #[arg(long, default_value_t = 250.0)]
    rate: f64,
    /// A scheduled offset: joint=J,deg=D,at=SECONDS[,until=SECONDS]. Repeatable.
    #[arg(long = "fault", value_name = "joint=J,deg=D,at=S")]
    faults: Vec<FaultSpec>,
    /// Seed of every noise source and of the random program.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also send the emulated WT61CL's frames on a serial line: a pseudo-terminal linked at
    /// this path, for `jointwatch sensor wt61cl --device PATH` or any serial reader.
    #[arg(long, value_name = "PATH")]
    serve_wt61cl: Option<std::path::PathBuf>,
    /// Kinematic model of the arm (and convention of the reported joints).
    #[arg(long, default_value = "ur10")]
    model: String,
    /// Orientation source.
    #[arg(long, value_parser = super::named::<OrientationSource>(), default_value = "optical")]
    orientation: OrientationSource,
    /// Optical position noise along,across the line of sight, mm.
    #[arg(long, value_name = "ALONG,ACROSS", default_value = "0.5,0.12")]
    optical_noise_mm: String,
    /// Optical orientation noise, deg.
    #[arg(long, default_value_t = 0.05)]
    optical_rot_deg: f64,
    #[command(flatten)]
    cell: super::cell::CellArgs,
    /// Stop after this many seconds of emulated time (default: run until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    #[command(flatten)]
    pace: PaceArgs,
    /// Also write every published sample, with ground truth, to this feed CSV.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Print the end-of-run summary as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    ipc: IpcArgs,
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recorded feed.
    file: PathBuf,
    /// Robot name (names its services).
    #[arg(long)]
    robot: String,
    #[command(flatten)]
    pace: PaceArgs,
    #[command(flatten)]
    rows: super::RowArgs,
    /// Print the end-of-run summary as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    ipc: IpcArgs,
}

pub fn run(c: ProduceCommand) -> Result<ExitCode> {
    match c {
        ProduceCommand::Emulate(a) => emulate(*a),
        ProduceCommand::Replay(a) => replay(a),
    }
}

fn report(mut s: ProducerSummary, robot: &str, json: bool) -> Result<ExitCode> {
    s.robot = robot.into();
    if json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        eprintln!(
            "produced {} samples for {} in {:.2} s ({:.0} Hz), sensor time span {:.2} s, {} bad rows, ended by {}; final count {}",
            s.samples,
            s.robot,
            s.seconds,
            s.rate_hz,
            s.sensor_span_s,
            s.bad_rows,
            s.ended_by.name(),
            match s.delivery {
                Delivery::Confirmed => "confirmed by the daemon",
                Delivery::NoDaemon => "not sent (no daemon subscribed)",
                Delivery::Unconfirmed =>
                    "not confirmed by the daemon in time: samples still queued may be uncounted",
            }
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn emulate(a: EmulateArgs) -> Result<ExitCode> {
    let robot = RobotName::new(&a.robot)?;
    let model = RobotModel::resolve(&a.model)?;
    super::check_rate(a.rate)?;
    let (along, across) = super::parse_pair(&a.optical_noise_mm, "--optical-noise-mm")?;
    let optical = OpticalNoise {
        along_mm: along,
        across_mm: across,
        rot_deg: a.optical_rot_deg,
    };
    if [along, across, a.optical_rot_deg]
        .iter()
        .any(|v| !(v.is_finite() && *v >= 0.0))
    {
        bail!("optical noise must be finite and >= 0");
    }
    let program = ProgramSpec::parse(&a.program).build(&model, a.seed)?;
    let cfg = EmulatorConfig {
        model,
        rate_hz: a.rate,
        optical,
        imu: ImuNoise::default(),
        orientation: a.orientation,
        faults: a.faults.clone(),
        seed: a.seed,
        cell: a.cell.spec()?,
    };
    let cell = cfg.cell.clone();
    let mut emulator = Emulator::new(cfg, program)?;
    let mut out = PosePublisher::new(&a.ipc.domain()?, &robot)?;
    let mut imu_line = match &a.serve_wt61cl {
        Some(path) => {
            let line = jointwatch::rig::sensors::wt61cl_serve::Wt61Line::open(path)?;
            tracing::info!(path = %path.display(), "WT61CL frames on a serial line");
            Some(line)
        }
        None => None,
    };
    tracing::info!(robot = %robot, program = emulator.program_name(), rate_hz = a.rate, faults = a.faults.len(), "emulating");
    let summary = if let Some(path) = &a.record {
        let mut meta = FeedMeta::default();
        meta.push("model", &a.model);
        meta.push("generator", "jointwatch produce emulate");
        meta.push("program", &a.program);
        meta.push("rate_hz", a.rate);
        if !cell.is_nominal() {
            meta.push("cell", cell.describe());
        }
        meta.push("seed", a.seed);
        for f in &a.faults {
            meta.push(
                "fault",
                format!(
                    "joint={},deg={},at={},until={}",
                    f.joint,
                    f.deg,
                    f.at_s,
                    f.until_s.map_or("never".into(), |u| u.to_string())
                ),
            );
        }
        let file = std::fs::File::create(path)
            .with_context(|| format!("cannot create {}", path.display()))?;
        let cols = FeedColumns {
            joint_times: cell.stamp_apart,
            ..FeedColumns::LABELLED
        };
        let mut w = FeedWriter::new(std::io::BufWriter::new(file), &meta, cols)?;
        let s = run_emulation(
            &mut emulator,
            &mut out,
            a.pace.pacing()?,
            a.duration,
            Some(&mut w),
            imu_line.as_mut(),
        )
        .with_context(|| format!("--record {}", path.display()))?;
        w.finish()
            .with_context(|| format!("--record {}: recording", path.display()))?;
        s
    } else {
        run_emulation::<std::io::Sink>(
            &mut emulator,
            &mut out,
            a.pace.pacing()?,
            a.duration,
            None,
            imu_line.as_mut(),
        )?
    };
    if let Some(line) = &imu_line {
        eprintln!(
            "WT61CL line {}: {} frames sent, {} dropped (the line was full: nobody reading)",
            line.path().display(),
            line.sent(),
            line.dropped()
        );
    }
    report(summary, robot.as_str(), a.json)
}

fn replay(a: ReplayArgs) -> Result<ExitCode> {
    let robot = RobotName::new(&a.robot)?;
    let pacing = a.pace.pacing()?;
    // The whole file is checked first, so that nothing is published from one that cannot be
    // used (a bad row in strict mode, no good row, too many bad ones).
    let mut check = FeedReader::open(&a.file)?;
    check.to_ur()?;
    while let Some(r) = check.next_row() {
        match r {
            Ok(_) => {}
            Err(jointwatch::util::table::TableError::Row(e)) if !a.rows.strict => drop(e),
            Err(e) => return Err(e.into()),
        }
    }
    check.check_usable(a.rows.max_bad_share)?;
    let mut feed = FeedReader::open(&a.file)?;
    let mut out = PosePublisher::new(&a.ipc.domain()?, &robot)?;
    let summary = run_replay(&mut feed, &mut out, pacing)?;
    report(summary, robot.as_str(), a.json)
}
