//! `jointwatch sensor`: reads a sensor directly, to check its wiring and settings before a
//! producer uses it: the WT61CL on its serial port, frame by frame.

use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::{Args, Subcommand};
use jointwatch::rig::sensors::wt61cl::Wt61Frame;
use jointwatch::rig::sensors::wt61cl_port::Wt61Port;
use serde_json::json;

#[derive(Debug, Subcommand)]
pub enum SensorCommand {
    /// The WT61CL attitude sensor on a serial port (115200 8N1): its decoded frames as they
    /// arrive, then what was read, decoded and skipped.
    Wt61cl(Wt61Args),
}

#[derive(Debug, Args)]
pub struct Wt61Args {
    /// The serial device, e.g. /dev/ttyUSB0.
    #[arg(long)]
    device: String,
    /// Stop after this many frames.
    #[arg(long)]
    count: Option<u64>,
    /// Stop after this many seconds.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// One JSON object per frame, and one for the counts.
    #[arg(long)]
    json: bool,
}

pub fn run(c: SensorCommand) -> Result<ExitCode> {
    let SensorCommand::Wt61cl(a) = c;
    let mut port = Wt61Port::open(&a.device)?;
    let until = Instant::now() + Duration::from_secs_f64(a.seconds.max(0.0));
    let mut out = std::io::stdout().lock();
    let mut shown = 0u64;
    while Instant::now() < until && a.count.is_none_or(|n| shown < n) {
        port.poll(|f, t_ns| {
            if a.count.is_some_and(|n| shown >= n) {
                return;
            }
            shown += 1;
            let _ = writeln!(out, "{}", frame_line(&f, t_ns, a.json));
        })?;
    }
    let c = port.counts();
    if a.json {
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
            a.seconds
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
