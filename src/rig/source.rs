//! The live inputs a cell PC reads without blocking (NatNet from Motive, RTDE from the UR
//! controller, the WT61CL on its serial port) behind one interface: each poll hands out what
//! has arrived with its arrival time, and a source says what it received and skipped and how
//! a reading reads as a line. `jointwatch sensor` is one loop over a source ([`check`]).

use std::io::Write;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::natnet::client::NatNetClient;
use crate::natnet::packet::BodyFrame;
use crate::rtde::{ControllerState, RtdeClient, SignalDecoder};
use crate::sensors::wt61cl::Wt61Frame;
use crate::sensors::wt61cl_port::Wt61Port;

/// Why a source could not be read on.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error(transparent)]
    Rtde(#[from] crate::rtde::RtdeError),
    #[error(transparent)]
    Wt61(#[from] crate::sensors::wt61cl_port::Wt61PortError),
}

/// A live input.
pub trait Source {
    /// One reading: a frame, a data package.
    type Reading;

    /// Hands each reading that has arrived to `f` with its arrival time (CLOCK_MONOTONIC ns),
    /// waiting at most briefly (the WT61CL's read timeout); the number handed out.
    fn poll_readings(
        &mut self,
        f: &mut dyn FnMut(&Self::Reading, u64),
    ) -> Result<usize, SourceError>;

    /// Readings received so far.
    fn received(&self) -> u64;

    /// What was received and skipped: as a JSON object, and as text.
    fn counts(&self) -> (Value, String);

    /// What [`Source::line`] needs of the source (the recipe of a controller's packages).
    type Context: Copy;

    /// The context of the source's readings.
    fn context(&self) -> Self::Context;

    /// A reading as one line of JSON or text.
    fn line(ctx: Self::Context, r: &Self::Reading, t_ns: u64, json: bool) -> String;

    /// What to tell a user when nothing came in `seconds`.
    fn silence(&self, seconds: f64) -> String;
}

impl Source for NatNetClient {
    type Reading = BodyFrame;
    type Context = ();

    fn context(&self) {}

    fn poll_readings(&mut self, f: &mut dyn FnMut(&BodyFrame, u64)) -> Result<usize, SourceError> {
        Ok(self.poll(|frame, t| f(frame, t)))
    }

    fn received(&self) -> u64 {
        self.counts().frames
    }

    fn counts(&self) -> (Value, String) {
        let n = self.counts();
        (
            json!({"server": self.server(), "body_id": self.body_id(), "version": self.version().to_string(), "counts": n}),
            format!(
                "{}: NatNet {}, body id {}: {n:?}",
                self.server(),
                self.version(),
                self.body_id()
            ),
        )
    }

    fn line(_: (), f: &BodyFrame, t_ns: u64, json: bool) -> String {
        if json {
            return json!({"frame": f.frame_number, "position": f.position, "orientation_xyzw": f.orientation_xyzw,
                   "tracking_valid": f.tracking_valid, "mean_error": f.mean_error, "timestamp_s": f.timestamp_s,
                   "mid_exposure_ticks": f.mid_exposure_ticks, "transmit_ticks": f.transmit_ticks, "t_ns": t_ns})
            .to_string();
        }
        let (p, q) = (f.position, f.orientation_xyzw);
        format!(
            "frame {:8} pos {:+9.5} {:+9.5} {:+9.5} quat {:+8.5} {:+8.5} {:+8.5} {:+8.5} {}",
            f.frame_number,
            p[0],
            p[1],
            p[2],
            q[0],
            q[1],
            q[2],
            q[3],
            if f.tracking_valid {
                "tracked"
            } else {
                "NOT TRACKED"
            }
        )
    }

    fn silence(&self, seconds: f64) -> String {
        format!(
            "no frame of rigid body {} from {} in {seconds} s",
            self.body(),
            self.server()
        )
    }
}

impl Source for RtdeClient {
    type Reading = ControllerState;
    type Context = SignalDecoder;

    fn context(&self) -> SignalDecoder {
        self.signal_decoder()
    }

    fn poll_readings(
        &mut self,
        f: &mut dyn FnMut(&ControllerState, u64),
    ) -> Result<usize, SourceError> {
        Ok(self.poll(|s, t| f(s, t))?)
    }

    fn received(&self) -> u64 {
        self.counts().data
    }

    fn counts(&self) -> (Value, String) {
        let n = self.counts();
        (
            json!({"controller": self.peer(), "version": self.controller_version(), "counts": n}),
            format!(
                "{}: controller {:?}: {n:?}",
                self.peer(),
                self.controller_version()
            ),
        )
    }

    fn line(decoder: SignalDecoder, s: &ControllerState, t_ns: u64, json: bool) -> String {
        let sig = decoder.signals(s);
        if json {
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
            return v.to_string();
        }
        let q = s.q_rad;
        let mut l = format!(
            "t {:12.3} q {:+8.4} {:+8.4} {:+8.4} {:+8.4} {:+8.4} {:+8.4} rad, mode {} safety {}",
            s.timestamp_s, q[0], q[1], q[2], q[3], q[4], q[5], s.robot_mode, s.safety_mode
        );
        if let Some(t) = sig.torques_nm {
            l += &format!(
                ", torques {:+.1} {:+.1} {:+.1} {:+.1} {:+.1} {:+.1} Nm",
                t[0], t[1], t[2], t[3], t[4], t[5]
            );
        }
        if let Some(t) = sig.temperatures_c {
            let (lo, hi) = t
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                });
            l += &format!(", {lo:.1}..{hi:.1} C");
        }
        if let Some(p) = sig.payload {
            l += &format!(", payload {:.2} kg", p.mass_kg);
        }
        l
    }

    fn silence(&self, seconds: f64) -> String {
        format!("no data package from {} in {seconds} s", self.peer())
    }
}

impl Source for Wt61Port {
    type Reading = Wt61Frame;
    type Context = ();

    fn context(&self) {}

    fn poll_readings(&mut self, f: &mut dyn FnMut(&Wt61Frame, u64)) -> Result<usize, SourceError> {
        let mut n = 0;
        self.poll(|frame, t| {
            n += 1;
            f(&frame, t)
        })?;
        Ok(n)
    }

    fn received(&self) -> u64 {
        self.counts().frames
    }

    fn counts(&self) -> (Value, String) {
        let c = self.counts();
        (
            json!({"device": self.device(), "bytes": c.bytes, "frames": c.frames,
                   "bad_frames": c.bad_frames, "skipped_bytes": c.skipped_bytes}),
            format!(
                "{}: {} bytes, {} frames, {} bad frames, {} bytes skipped",
                self.device(),
                c.bytes,
                c.frames,
                c.bad_frames,
                c.skipped_bytes
            ),
        )
    }

    fn line(_: (), f: &Wt61Frame, t_ns: u64, json: bool) -> String {
        let (kind, v, unit, temp) = match *f {
            Wt61Frame::Accel { g, temp_c } => ("accel", g, "g", temp_c),
            Wt61Frame::Gyro { dps, temp_c } => ("gyro", dps, "deg/s", temp_c),
            Wt61Frame::Angle { deg, temp_c } => ("angle", deg, "deg", temp_c),
        };
        if json {
            return json!({"type": kind, "values": v, "unit": unit, "temp_c": temp, "t_ns": t_ns})
                .to_string();
        }
        format!(
            "{kind:5} {:+10.4} {:+10.4} {:+10.4} {unit} ({temp:.2} C)",
            v[0], v[1], v[2]
        )
    }

    fn silence(&self, seconds: f64) -> String {
        format!(
            "no WT61CL frame from {} in {seconds} s: check the wiring and that the sensor sends at 115200 baud",
            self.device()
        )
    }
}

/// How long a check reads, and how many readings it shows.
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    pub seconds: f64,
    /// Stop after this many readings.
    pub count: Option<u64>,
}

/// Reads `source` for `budget`, a line per reading to `out`, then its counts (JSON as a
/// `{"type": "counts", ...}` line to `out`, text to stderr). Whether anything came.
pub fn check<S: Source>(
    source: &mut S,
    budget: Budget,
    json: bool,
    out: &mut impl Write,
) -> Result<bool, SourceError> {
    let until = Instant::now() + Duration::from_secs_f64(budget.seconds.max(0.0));
    let mut left = budget.count;
    while Instant::now() < until && left != Some(0) {
        let ctx = source.context();
        let n = source.poll_readings(&mut |r, t| {
            if let Some(n) = &mut left {
                if *n == 0 {
                    return;
                }
                *n -= 1;
            }
            let _ = writeln!(out, "{}", S::line(ctx, r, t, json));
        })?;
        if n == 0 {
            // NatNet's and RTDE's sockets do not block: a short sleep keeps the loop off the CPU.
            std::thread::sleep(Duration::from_micros(500));
        }
    }
    let (counts, text) = source.counts();
    if json {
        let mut v = counts;
        v["type"] = json!("counts");
        let _ = writeln!(out, "{v}");
    } else {
        eprintln!("{text}");
    }
    Ok(source.received() > 0)
}
