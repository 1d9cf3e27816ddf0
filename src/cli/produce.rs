//! `jointwatch produce emulate|replay|live`: publishes pose samples of one robot over iceoryx2,
//! from the emulated rig (which can also serve the rig's own protocols), from a recorded feed,
//! or from a real cell's NatNet, RTDE and serial streams.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use jointwatch_feed::FeedReader;
use jointwatch_ipc::RobotName;
use jointwatch_kin::RobotModel;
use jointwatch_offline::emulated_dataset::ProgramSpec;
use jointwatch_rig::emulator::{Emulator, EmulatorConfig, FaultSpec, OrientationSource};
use jointwatch_rig::producer::{
    NoSink, Pacing, PosePublisher, ProducerSummary, SampleSink, run_emulation, run_replay,
};
use jointwatch_rig::rtde::ControllerFaults;
use jointwatch_rig::sensors::imu::ImuNoise;
use jointwatch_rig::sensors::optitrack::OpticalNoise;
use jointwatch_rig::serving::{ServeOptions, Serving};
use jointwatch_util::numbers::Numbers;

use super::IpcArgs;

#[derive(Debug, Subcommand)]
pub enum ProduceCommand {
    /// Emulate the rig (UR10, optical tracker, WT61CL, controller joints) and publish in real time.
    Emulate(Box<EmulateArgs>),
    /// Replay a recorded feed CSV.
    Replay(ReplayArgs),
    /// Read a real cell (or an emulated one serving its protocols): the tool's rigid body from
    /// OptiTrack Motive over NatNet, the joints from the UR controller over RTDE, optionally the
    /// WT61CL on its serial port; pair them on one clock and publish.
    Live(Box<super::live::LiveArgs>),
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
    /// A scheduled offset: joint=J,deg=D,at=SECONDS[,until=SECONDS][,ramp=SECONDS] (ramp: the
    /// offset grows from nothing to D over that long, a drift). Repeatable.
    #[arg(long = "fault", value_name = "joint=J,deg=D,at=S")]
    faults: Vec<FaultSpec>,
    /// Seed of every noise source and of the random program.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also send the emulated WT61CL's frames on a serial line: a pseudo-terminal linked at
    /// this path, for `jointwatch sensor wt61cl --device PATH` or any serial reader.
    #[arg(long, value_name = "PATH")]
    serve_wt61cl: Option<std::path::PathBuf>,
    /// Serve NatNet as an emulated Motive with its command port at ADDR (e.g.
    /// 127.0.0.1:1510): frames to every client that connects (unicast).
    #[arg(long, value_name = "ADDR")]
    serve_natnet: Option<std::net::SocketAddr>,
    /// With --serve-natnet, send the frames to this multicast group and data port instead (as
    /// a Motive set to multicast: clients still connect for its description).
    #[arg(long, value_name = "GROUP:PORT", num_args = 0..=1, default_missing_value = "239.255.42.99:1511")]
    natnet_multicast: Option<std::net::SocketAddrV4>,
    /// The NatNet bitstream version served (3.0, 3.1, 4.0, 4.1).
    #[arg(long, default_value = "4.1")]
    natnet_version: jointwatch_rig::natnet::Version,
    /// The rigid body the emulated Motive streams: NAME:ID.
    #[arg(long, default_value = "tool:1", value_name = "NAME:ID")]
    natnet_body: String,
    /// Serve RTDE as an emulated UR e-Series controller at ADDR (e.g. 127.0.0.1:30004).
    #[arg(long, value_name = "ADDR")]
    serve_rtde: Option<String>,
    /// With --serve-natnet: the rigid body out of view (streamed untracked) at=S,until=S.
    /// Repeatable.
    #[arg(long, value_name = "at=S,until=S")]
    occlude: Vec<jointwatch_rig::served::Window>,
    /// With --serve-natnet: Motive restarts S seconds in (its port bound again, its frame
    /// numbers from 1 again).
    #[arg(long, value_name = "S")]
    natnet_restart_at: Option<f64>,
    /// With --serve-rtde: a protective stop (safety mode 3) at=S,until=S. Repeatable.
    #[arg(long, value_name = "at=S,until=S")]
    protective_stop: Vec<jointwatch_rig::served::Window>,
    /// With --serve-rtde: the controller restarts S seconds in (drops its clients, refuses
    /// connections for a second, its clock starts again).
    #[arg(long, value_name = "S")]
    controller_restart_at: Option<f64>,
    /// With --serve-rtde: outputs the emulated controller does not know (it answers them
    /// NOT_FOUND, as an older controller does), e.g. actual_current_as_torque,payload_cog.
    #[arg(long, value_name = "OUTPUT,...", value_delimiter = ',')]
    controller_lacks: Vec<String>,
    /// With --serve-rtde: the controller sends no data package at=S,until=S, its clients'
    /// connections left open (a stalled stream). Repeatable.
    #[arg(long, value_name = "at=S,until=S")]
    controller_stall: Vec<jointwatch_rig::served::Window>,
    /// With --serve-natnet or --serve-rtde, publish on iceoryx2 as well (by default a serving
    /// emulator leaves the robot's pose service to the live producer that reads it).
    #[arg(long)]
    also_publish: bool,
    /// Kinematic model of the arm (and convention of the reported joints).
    #[arg(long, default_value = "ur10")]
    model: String,
    /// Orientation source.
    #[arg(long, value_parser = super::named::<OrientationSource>(), default_value = "optical")]
    orientation: OrientationSource,
    /// Optical position noise along,across the line of sight, mm.
    #[arg(long, value_name = "ALONG,ACROSS", default_value = "0.5,0.12")]
    optical_noise_mm: Numbers<2>,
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

impl EmulateArgs {
    fn serve_options(&self) -> ServeOptions {
        ServeOptions {
            wt61cl: self.serve_wt61cl.clone(),
            natnet: self.serve_natnet,
            natnet_multicast: self.natnet_multicast,
            natnet_version: self.natnet_version,
            natnet_body: self.natnet_body.clone(),
            occlusions: self.occlude.clone(),
            natnet_restart_at: self.natnet_restart_at,
            rtde: self.serve_rtde.clone(),
            protective_stops: self.protective_stop.clone(),
            controller: ControllerFaults {
                restart_at_s: self.controller_restart_at,
                lacks: self.controller_lacks.clone(),
                stalls: self
                    .controller_stall
                    .iter()
                    .map(|w| (w.at_s, w.until_s))
                    .collect(),
            },
        }
    }
}

pub fn run(c: ProduceCommand) -> Result<ExitCode> {
    match c {
        ProduceCommand::Emulate(a) => emulate(*a),
        ProduceCommand::Replay(a) => replay(a),
        ProduceCommand::Live(a) => super::live::run(*a),
    }
}

fn report(mut s: ProducerSummary, robot: &str, json: bool) -> Result<ExitCode> {
    s.robot = robot.into();
    if json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        eprintln!("{s}");
    }
    Ok(ExitCode::SUCCESS)
}

fn emulate(a: EmulateArgs) -> Result<ExitCode> {
    let robot = RobotName::new(&a.robot)?;
    let model = RobotModel::resolve(&a.model)?;
    super::check_rate(a.rate)?;
    let Numbers([along, across]) = a.optical_noise_mm;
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
    let mut emulator = Emulator::new(cfg, program)?;
    let serve = a.serve_options();
    if serve.serves_network() && a.pace.pacing()? != Pacing::Speed(1.0) {
        bail!(
            "--serve-natnet and --serve-rtde run in real time: --speed and --max-rate do not apply"
        );
    }
    let mut serving = serve.open(&emulator)?;
    for line in &serving.announced {
        eprintln!("{line}");
    }
    let publish = !serve.serves_network() || a.also_publish;
    if publish {
        let mut out = PosePublisher::new(&a.ipc.domain()?, &robot)?;
        emulate_into(&a, &mut emulator, &mut out, &mut serving, robot.as_str())
    } else {
        let mut out = NoSink::new(&a.ipc.domain()?, &robot)?;
        emulate_into(&a, &mut emulator, &mut out, &mut serving, robot.as_str())
    }
}

fn emulate_into(
    a: &EmulateArgs,
    emulator: &mut Emulator,
    out: &mut impl SampleSink,
    serving: &mut Serving,
    robot: &str,
) -> Result<ExitCode> {
    tracing::info!(
        robot,
        program = emulator.program_name(),
        rate_hz = a.rate,
        faults = a.faults.len(),
        "emulating"
    );
    let summary = if let Some(path) = &a.record {
        let meta = emulator.recording_meta(&a.model, &a.program);
        let cols = emulator.recording_columns();
        let mut w = jointwatch_feed::create_recording(path, &meta, cols, robot)
            .with_context(|| format!("--record {}", path.display()))?;
        let s = run_emulation(
            emulator,
            out,
            a.pace.pacing()?,
            a.duration,
            Some(w.as_mut()),
            &mut serving.served,
        )
        .with_context(|| format!("--record {}", path.display()))?;
        w.finish()
            .with_context(|| format!("--record {}: recording", path.display()))?;
        s
    } else {
        run_emulation(
            emulator,
            out,
            a.pace.pacing()?,
            a.duration,
            None,
            &mut serving.served,
        )?
    };
    for line in serving.report() {
        eprintln!("{line}");
    }
    report(summary, robot, a.json)
}

fn replay(a: ReplayArgs) -> Result<ExitCode> {
    let robot = RobotName::new(&a.robot)?;
    let pacing = a.pace.pacing()?;
    // The whole file is checked first, so that nothing is published from one that cannot be
    // used (a bad row in strict mode, no good row, too many bad ones).
    let mut check = FeedReader::open_robot(&a.file, a.rows.feed_robot.as_deref())?;
    check.to_ur()?;
    while let Some(r) = check.next_row() {
        match r {
            Ok(_) => {}
            Err(jointwatch_util::table::TableError::Row(e)) if !a.rows.strict => drop(e),
            Err(e) => return Err(e.into()),
        }
    }
    check.check_usable(a.rows.max_bad_share)?;
    if let Some(first) = check.first_bad_row() {
        tracing::warn!(
            "{}: skipping {} bad rows; first: {first}",
            a.file.display(),
            check.bad_rows()
        );
    }
    let mut feed = FeedReader::open_robot(&a.file, a.rows.feed_robot.as_deref())?;
    let mut out = PosePublisher::new(&a.ipc.domain()?, &robot)?;
    let summary = run_replay(&mut feed, &mut out, pacing)?;
    report(summary, robot.as_str(), a.json)
}
