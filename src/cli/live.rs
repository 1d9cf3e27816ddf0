//! `jointwatch produce live`: connects to the cell's Motive (NatNet), UR controller (RTDE) and
//! optionally the WT61CL, then runs the live producer until a signal or `--duration`.

use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use jointwatch_feed::{FeedColumns, FeedMeta, RowSink, SignalColumns};
use jointwatch_ipc::RobotName;
use jointwatch_rig::emulator::OrientationSource;
use jointwatch_rig::live::{Controller, LiveOptions, LiveSummary, run_live};
use jointwatch_rig::natnet::Version;
use jointwatch_rig::natnet::axes::{MotiveAxes, UpAxis};
use jointwatch_rig::natnet::client::{BodySelector, NatNetClient, NatNetOptions};
use jointwatch_rig::producer::PosePublisher;
use jointwatch_rig::rtde::{RtdeClient, SignalRequest};
use jointwatch_rig::sensors::optitrack::{OpticalNoise, OpticalTracker};
use jointwatch_rig::sensors::wt61cl_port::Wt61Port;

use super::IpcArgs;

#[derive(Debug, Args)]
pub struct LiveArgs {
    /// Robot name (names its services).
    #[arg(long)]
    robot: String,
    /// Motive's command port: HOST[:PORT] (port 1510 when not given).
    #[arg(long, value_name = "HOST[:PORT]")]
    natnet: String,
    /// The tool's rigid body in Motive: its streaming id, or its name.
    #[arg(long, value_name = "ID|NAME")]
    rigid_body: BodySelector,
    /// Receive the frames from this multicast group and data port instead of unicast.
    #[arg(long, value_name = "GROUP:PORT", num_args = 0..=1, default_missing_value = "239.255.42.99:1511")]
    multicast: Option<SocketAddrV4>,
    /// The local interface (its IPv4 address) to receive on and join the group on.
    #[arg(long, default_value = "0.0.0.0")]
    interface: Ipv4Addr,
    /// Decode as this NatNet version instead of the one Motive reports.
    #[arg(long)]
    natnet_version: Option<Version>,
    /// Motive's streaming up axis.
    #[arg(long, value_parser = super::named::<UpAxis>(), default_value = "y")]
    up_axis: UpAxis,
    /// Millimetres per Motive unit (1000: Motive streams metres).
    #[arg(long, default_value_t = 1000.0)]
    mm_per_unit: f64,
    /// The UR controller: HOST[:PORT] (port 30004 when not given).
    #[arg(long, value_name = "HOST[:PORT]")]
    rtde: String,
    /// RTDE output frequency, Hz (500 on e-Series, 125 on CB3).
    #[arg(long, default_value_t = 500.0)]
    rtde_hz: f64,
    /// An RTDE stream that sends no data package for this long, its connection open, has
    /// stalled: warned, closed and made again, ms (default: twenty package periods, at least
    /// 100).
    #[arg(long, value_name = "MS", value_parser = clap::value_parser!(u64).range(1..=60_000))]
    rtde_stall_ms: Option<u64>,
    /// Each joint's torque constant, Nm/A: where the controller lacks
    /// actual_current_as_torque, its actual_current times these are the torques (UR
    /// publishes none; without them such a controller's torques are left out).
    #[arg(long, value_name = "K1,..,K6")]
    torque_constants: Option<String>,
    /// The WT61CL's serial device.
    #[arg(long, value_name = "DEV")]
    imu: Option<String>,
    /// Where the published orientation comes from: the optical rigid body, or the WT61CL (its
    /// yaw aligned once to the optical orientation; needs --imu).
    #[arg(long, value_parser = super::named::<OrientationSource>(), default_value = "optical")]
    orientation: OrientationSource,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// Also write every measurable sample to this feed CSV (for commissioning).
    #[arg(long)]
    record: Option<PathBuf>,
    /// How long each connection step may take, s.
    #[arg(long, default_value_t = 5.0)]
    connect_timeout: f64,
    /// Print the end-of-run summary as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    ipc: IpcArgs,
}

pub fn run(a: LiveArgs) -> Result<ExitCode> {
    let robot = RobotName::new(&a.robot)?;
    a.check()?;
    let timeout = Duration::from_secs_f64(a.connect_timeout.clamp(0.1, 600.0));
    let mut natnet = NatNetClient::connect(&NatNetOptions {
        server: a.natnet.clone(),
        multicast: a.multicast.map(|g| (*g.ip(), g.port())),
        interface: a.interface,
        body: a.rigid_body.clone(),
        version: a.natnet_version,
        timeout,
    })?;
    eprintln!("{}", natnet.describe(a.multicast.is_some()));
    let (mut controller, signals) = a.controller(timeout)?;
    let mut imu = match &a.imu {
        Some(dev) => Some(Wt61Port::open(dev)?),
        None => None,
    };
    let opts = LiveOptions {
        axes: MotiveAxes {
            up: a.up_axis,
            mm_per_unit: a.mm_per_unit,
        },
        tracker: OpticalTracker::paper_rig(OpticalNoise::default()),
        duration: a.duration.map(Duration::from_secs_f64),
        orientation: a.orientation,
    };
    let mut out = PosePublisher::new(&a.ipc.domain()?, &robot)?;
    let mut run = |record: Option<&mut dyn RowSink>| {
        run_live(
            &mut natnet,
            &mut controller,
            imu.as_mut(),
            &opts,
            &mut out,
            record,
        )
    };
    let mut s = match &a.record {
        Some(path) => {
            let mut meta = FeedMeta::default();
            meta.push("model", "ur10");
            meta.push("generator", "jointwatch produce live");
            meta.push("natnet", &a.natnet);
            meta.push("rtde", &a.rtde);
            let cols = FeedColumns {
                joints: true,
                joint_times: false,
                labels: false,
                signals,
            };
            let what = || format!("--record {}", path.display());
            let mut w = jointwatch_feed::create_recording(path, &meta, cols, robot.as_str())
                .with_context(what)?;
            let s = run(Some(w.as_mut())).with_context(what)?;
            w.finish().with_context(what)?;
            s
        }
        None => run(None)?,
    };
    s.robot = robot.to_string();
    report(&s, a.json)
}

impl LiveArgs {
    /// The values clap cannot check by itself.
    fn check(&self) -> Result<()> {
        if !(self.rtde_hz > 0.0 && self.rtde_hz <= 500.0) {
            bail!("--rtde-hz must be in (0, 500]");
        }
        if !(self.mm_per_unit.is_finite() && self.mm_per_unit > 0.0) {
            bail!("--mm-per-unit must be positive");
        }
        if self.orientation == OrientationSource::Imu && self.imu.is_none() {
            bail!("--orientation imu needs the WT61CL: --imu DEV");
        }
        Ok(())
    }

    /// The controller connected (it says what it lacks), and the signal columns it gives.
    fn controller(&self, timeout: Duration) -> Result<(Controller, SignalColumns)> {
        let request = SignalRequest {
            torque_constants_nm_per_a: match &self.torque_constants {
                Some(s) => Some(super::sensor::torque_constants(s)?),
                None => None,
            },
        };
        let stall_after = self.rtde_stall_ms.map(Duration::from_millis);
        let mut client = RtdeClient::connect_with(&self.rtde, self.rtde_hz, timeout, request)?;
        if let Some(d) = stall_after {
            client.set_stall_after(d);
        }
        eprintln!("{}", client.describe());
        super::sensor::report_missing_signals(&client);
        let signals = client.signal_columns();
        let controller = Controller {
            addr: self.rtde.clone(),
            frequency_hz: self.rtde_hz,
            client: Some(client),
            request,
            stall_after,
        };
        Ok((controller, signals))
    }
}

fn report(s: &LiveSummary, json: bool) -> Result<ExitCode> {
    if json {
        println!("{}", serde_json::to_string(s)?);
    } else {
        eprintln!("{s}");
    }
    Ok(ExitCode::SUCCESS)
}
