//! `jointwatch sensor`: reads a sensor or the controller directly, to check wiring and
//! settings before a producer uses them: the WT61CL on its serial port, a rigid body from
//! Motive over NatNet, the joints from a UR controller over RTDE, one line per frame.

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Result;
use clap::{Args, Subcommand};
use jointwatch_rig::natnet::client::{NatNetClient, NatNetOptions};
use jointwatch_rig::rtde::{RtdeClient, SignalRequest};
use jointwatch_rig::sensors::wt61cl_port::Wt61Port;
use jointwatch_rig::source::{self, Budget, Source};

#[derive(Debug, Subcommand)]
pub enum SensorCommand {
    /// The WT61CL attitude sensor on a serial port (115200 8N1): its decoded frames as they
    /// arrive, then what was read, decoded and skipped.
    Wt61cl(Wt61Args),
    /// A rigid body from OptiTrack Motive over NatNet: each frame's number, pose (Motive's
    /// frame and units), tracking flag and camera stamps, then the counts.
    Natnet(NatNetArgs),
    /// A UR controller over RTDE: each data package's timestamp, joints and modes, then the
    /// counts.
    Rtde(RtdeArgs),
}

/// How long to read, and how to print.
#[derive(Debug, Args)]
pub struct ReadArgs {
    /// Stop after this many frames (or packages).
    #[arg(long)]
    count: Option<u64>,
    /// Stop after this many seconds.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// One JSON object per frame (or package), and one for the counts.
    #[arg(long)]
    json: bool,
}

impl ReadArgs {
    /// Reads `source` for this long, and says so when nothing came (exit 2).
    fn check<S: Source>(&self, source: &mut S) -> Result<ExitCode> {
        let budget = Budget {
            seconds: self.seconds,
            count: self.count,
        };
        if source::check(source, budget, self.json, &mut std::io::stdout().lock())? {
            return Ok(ExitCode::SUCCESS);
        }
        eprintln!("jointwatch: {}", source.silence(self.seconds));
        Ok(ExitCode::from(2))
    }
}

#[derive(Debug, Args)]
pub struct NatNetArgs {
    /// Motive's command port: HOST[:PORT] (1510 when not given).
    #[arg(long, value_name = "HOST[:PORT]")]
    server: String,
    /// The rigid body: its streaming id or its name.
    #[arg(long, value_name = "ID|NAME")]
    rigid_body: jointwatch_rig::natnet::client::BodySelector,
    /// Receive from this multicast group and data port instead of unicast.
    #[arg(long, value_name = "GROUP:PORT", num_args = 0..=1, default_missing_value = "239.255.42.99:1511")]
    multicast: Option<std::net::SocketAddrV4>,
    /// The local interface's IPv4 address.
    #[arg(long, default_value = "0.0.0.0")]
    interface: std::net::Ipv4Addr,
    #[command(flatten)]
    read: ReadArgs,
}

#[derive(Debug, Args)]
pub struct RtdeArgs {
    /// The controller: HOST[:PORT] (30004 when not given).
    #[arg(long, value_name = "HOST[:PORT]")]
    controller: String,
    /// Output frequency, Hz.
    #[arg(long, default_value_t = 500.0)]
    frequency: f64,
    /// Each joint's torque constant, Nm/A: where the controller lacks
    /// actual_current_as_torque, its actual_current times these are the torques.
    #[arg(long, value_name = "K1,..,K6")]
    torque_constants: Option<String>,
    /// No data package for this long, the connection open, is a stall: reported, exit 2, ms
    /// (default: twenty package periods, at least 100).
    #[arg(long, value_name = "MS", value_parser = clap::value_parser!(u64).range(1..=60_000))]
    stall_ms: Option<u64>,
    #[command(flatten)]
    read: ReadArgs,
}

/// Parses `--torque-constants K1,..,K6` (Nm/A, each > 0).
pub fn torque_constants(s: &str) -> Result<[f64; 6]> {
    let k = super::parse_list(s, "--torque-constants")?;
    if k.len() != 6 || k.iter().any(|&v| !(v > 0.0 && v < 1e3)) {
        anyhow::bail!(
            "--torque-constants takes six numbers K1,..,K6 in Nm/A, each above 0, got '{s}'"
        );
    }
    Ok(std::array::from_fn(|i| k[i]))
}

/// Says once, at the set-up, which of the controller's signals it lacks and what that means.
pub fn report_missing_signals(c: &RtdeClient) {
    for note in c.missing_signal_notes() {
        eprintln!("{note}");
    }
}

#[derive(Debug, Args)]
pub struct Wt61Args {
    /// The serial device, e.g. /dev/ttyUSB0.
    #[arg(long)]
    device: String,
    #[command(flatten)]
    read: ReadArgs,
}

pub fn run(c: SensorCommand) -> Result<ExitCode> {
    match c {
        SensorCommand::Wt61cl(a) => wt61cl(a),
        SensorCommand::Natnet(a) => natnet(a),
        SensorCommand::Rtde(a) => rtde(a),
    }
}

fn natnet(a: NatNetArgs) -> Result<ExitCode> {
    let mut c = NatNetClient::connect(&NatNetOptions {
        server: a.server.clone(),
        multicast: a.multicast.map(|g| (*g.ip(), g.port())),
        interface: a.interface,
        body: a.rigid_body.clone(),
        version: None,
        timeout: Duration::from_secs(5),
    })?;
    a.read.check(&mut c)
}

fn rtde(a: RtdeArgs) -> Result<ExitCode> {
    let request = SignalRequest {
        torque_constants_nm_per_a: a
            .torque_constants
            .as_deref()
            .map(torque_constants)
            .transpose()?,
    };
    let mut c =
        RtdeClient::connect_with(&a.controller, a.frequency, Duration::from_secs(5), request)?;
    if let Some(ms) = a.stall_ms {
        c.set_stall_after(Duration::from_millis(ms));
    }
    report_missing_signals(&c);
    let code = a.read.check(&mut c);
    c.pause();
    code
}

fn wt61cl(a: Wt61Args) -> Result<ExitCode> {
    a.read.check(&mut Wt61Port::open(&a.device)?)
}
