//! `jointwatch sensor`: reads a sensor or the controller directly, to check wiring and
//! settings before a producer uses them: the WT61CL on its serial port, a rigid body from
//! Motive over NatNet, the joints from a UR controller over RTDE, one line per frame.

use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::{Args, Subcommand};
use jointwatch_rig::sensors::wt61cl::Wt61Frame;
use jointwatch_rig::sensors::wt61cl_port::Wt61Port;
use serde_json::json;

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
    fn budget(&self) -> Budget {
        Budget {
            until: Instant::now() + Duration::from_secs_f64(self.seconds.max(0.0)),
            left: self.count,
        }
    }
}

/// What is left of a read: time, and frames to show.
struct Budget {
    until: Instant,
    left: Option<u64>,
}

impl Budget {
    /// Whether to read on.
    fn more(&self) -> bool {
        Instant::now() < self.until && self.left != Some(0)
    }

    /// Whether one more frame may be shown (and counts it).
    fn take(&mut self) -> bool {
        match &mut self.left {
            Some(0) => false,
            Some(n) => {
                *n -= 1;
                true
            }
            None => true,
        }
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
pub fn report_missing_signals(c: &jointwatch_rig::rtde::RtdeClient) {
    for m in c.missing_signals() {
        let what = match m.output {
            "actual_current_as_torque" => {
                "the joint torques are left out (give --torque-constants to take them from actual_current)"
            }
            "actual_current" => "no torques from the currents either",
            "joint_temperatures" => "the joint temperatures are left out",
            "payload" => "the payload is left out",
            _ => "the payload's centre of gravity is taken as the flange's origin",
        };
        eprintln!(
            "RTDE: controller {} answers {} for {}: {what}",
            c.peer(),
            m.answered,
            m.output
        );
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
    use jointwatch_rig::natnet::client::{NatNetClient, NatNetOptions};
    let mut c = NatNetClient::connect(&NatNetOptions {
        server: a.server.clone(),
        multicast: a.multicast.map(|g| (*g.ip(), g.port())),
        interface: a.interface,
        body: a.rigid_body.clone(),
        version: None,
        timeout: Duration::from_secs(5),
    })?;
    let mut out = std::io::stdout().lock();
    let mut budget = a.read.budget();
    while budget.more() {
        c.poll(|f, t_ns| {
            if !budget.take() {
                return;
            }
            let line = if a.read.json {
                json!({"frame": f.frame_number, "position": f.position, "orientation_xyzw": f.orientation_xyzw,
                       "tracking_valid": f.tracking_valid, "mean_error": f.mean_error, "timestamp_s": f.timestamp_s,
                       "mid_exposure_ticks": f.mid_exposure_ticks, "transmit_ticks": f.transmit_ticks, "t_ns": t_ns})
                .to_string()
            } else {
                format!(
                    "frame {:8} pos {:+9.5} {:+9.5} {:+9.5} quat {:+8.5} {:+8.5} {:+8.5} {:+8.5} {}",
                    f.frame_number, f.position[0], f.position[1], f.position[2], f.orientation_xyzw[0],
                    f.orientation_xyzw[1], f.orientation_xyzw[2], f.orientation_xyzw[3],
                    if f.tracking_valid { "tracked" } else { "NOT TRACKED" }
                )
            };
            let _ = writeln!(out, "{line}");
        });
        std::thread::sleep(Duration::from_micros(500));
    }
    let n = c.counts();
    if a.read.json {
        let _ = writeln!(
            out,
            "{}",
            json!({"type": "counts", "server": a.server, "body_id": c.body_id(), "version": c.version().to_string(), "counts": n})
        );
    } else {
        eprintln!(
            "{}: NatNet {}, body id {}: {:?}",
            a.server,
            c.version(),
            c.body_id(),
            n
        );
    }
    if n.frames == 0 {
        eprintln!(
            "jointwatch: no frame of rigid body {} from {} in {} s",
            a.rigid_body, a.server, a.read.seconds
        );
        return Ok(ExitCode::from(2));
    }
    Ok(ExitCode::SUCCESS)
}

fn rtde(a: RtdeArgs) -> Result<ExitCode> {
    use jointwatch_rig::rtde::{RtdeClient, SignalRequest};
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
    let decoder = c.signal_decoder();
    let mut out = std::io::stdout().lock();
    let mut budget = a.read.budget();
    while budget.more() {
        c.poll(|s, t_ns| {
            if !budget.take() {
                return;
            }
            let sig = decoder.signals(s);
            let line = if a.read.json {
                let mut v = json!({"timestamp": s.timestamp_s, "actual_q": s.q_rad, "actual_qd": s.qd_rad_s, "robot_mode": s.robot_mode,
                       "safety_mode": s.safety_mode, "runtime_state": s.runtime_state, "t_ns": t_ns});
                if let Some(t) = sig.torques_nm {
                    v["torques_nm"] = json!(t);
                }
                if let Some(t) = sig.temperatures_c {
                    v["joint_temperatures"] = json!(t);
                }
                if let Some(p) = sig.payload {
                    v["payload"] = json!(p.mass_kg);
                    v["payload_cog"] = json!(s.payload_cog_m);
                }
                v.to_string()
            } else {
                let mut l = format!(
                    "t {:12.3} q {:+8.4} {:+8.4} {:+8.4} {:+8.4} {:+8.4} {:+8.4} rad, mode {} safety {}",
                    s.timestamp_s, s.q_rad[0], s.q_rad[1], s.q_rad[2], s.q_rad[3], s.q_rad[4], s.q_rad[5],
                    s.robot_mode, s.safety_mode
                );
                if let Some(t) = sig.torques_nm {
                    l += &format!(", torques {:+.1} {:+.1} {:+.1} {:+.1} {:+.1} {:+.1} Nm", t[0], t[1], t[2], t[3], t[4], t[5]);
                }
                if let Some(t) = sig.temperatures_c {
                    l += &format!(", {:.1}..{:.1} C", t.iter().cloned().fold(f64::INFINITY, f64::min), t.iter().cloned().fold(f64::NEG_INFINITY, f64::max));
                }
                if let Some(p) = sig.payload {
                    l += &format!(", payload {:.2} kg", p.mass_kg);
                }
                l
            };
            let _ = writeln!(out, "{line}");
        })?;
        std::thread::sleep(Duration::from_micros(500));
    }
    let n = c.counts();
    if a.read.json {
        let _ = writeln!(
            out,
            "{}",
            json!({"type": "counts", "controller": a.controller, "version": c.controller_version(), "counts": n})
        );
    } else {
        eprintln!(
            "{}: controller {:?}: {:?}",
            a.controller,
            c.controller_version(),
            n
        );
    }
    c.pause();
    if n.data == 0 {
        eprintln!(
            "jointwatch: no data package from {} in {} s",
            a.controller, a.read.seconds
        );
        return Ok(ExitCode::from(2));
    }
    Ok(ExitCode::SUCCESS)
}

fn wt61cl(a: Wt61Args) -> Result<ExitCode> {
    let mut port = Wt61Port::open(&a.device)?;
    let mut out = std::io::stdout().lock();
    let mut budget = a.read.budget();
    while budget.more() {
        port.poll(|f, t_ns| {
            if !budget.take() {
                return;
            }
            let _ = writeln!(out, "{}", frame_line(&f, t_ns, a.read.json));
        })?;
    }
    let c = port.counts();
    if a.read.json {
        let _ = writeln!(
            out,
            "{}",
            json!({"type": "counts", "device": port.device(), "bytes": c.bytes, "frames": c.frames,
                   "bad_frames": c.bad_frames, "skipped_bytes": c.skipped_bytes})
        );
    } else {
        eprintln!(
            "{}: {} bytes, {} frames, {} bad frames, {} bytes skipped",
            port.device(),
            c.bytes,
            c.frames,
            c.bad_frames,
            c.skipped_bytes
        );
    }
    if c.frames == 0 {
        eprintln!(
            "jointwatch: no WT61CL frame from {} in {} s: check the wiring and that the sensor sends at 115200 baud",
            port.device(),
            a.read.seconds
        );
        return Ok(ExitCode::from(2));
    }
    Ok(ExitCode::SUCCESS)
}

fn frame_line(f: &Wt61Frame, t_ns: u64, json_out: bool) -> String {
    let (kind, v, unit, temp) = match *f {
        Wt61Frame::Accel { g, temp_c } => ("accel", g, "g", temp_c),
        Wt61Frame::Gyro { dps, temp_c } => ("gyro", dps, "deg/s", temp_c),
        Wt61Frame::Angle { deg, temp_c } => ("angle", deg, "deg", temp_c),
    };
    if json_out {
        json!({"type": kind, "values": v, "unit": unit, "temp_c": temp, "t_ns": t_ns}).to_string()
    } else {
        format!(
            "{kind:5} {:+10.4} {:+10.4} {:+10.4} {unit} ({temp:.2} C)",
            v[0], v[1], v[2]
        )
    }
}
