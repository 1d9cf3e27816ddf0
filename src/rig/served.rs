//! What an emulation sends besides, or instead of, its iceoryx2 samples: the emulated rig's
//! own protocols. Each camera frame goes to the emulated Motive as a NatNet frame of data (the
//! marker body in Motive's axes and units, stamped on Motive's clock: mid-exposure at the
//! frame's instant, received `NATNET_RECEIVED_S` and sent `NATNET_TRANSMIT_S` after it),
//! and the WT61CL's frames of that step to its serial line. The emulated controller's RTDE
//! server runs in its own threads on the same epoch ([`controller_source`] is its joints).

use glam::DVec3;
use jointwatch_ipc::time::monotonic_ns;

use crate::emulator::{EmulatedFrame, Emulator, Mechanics, MechanicsSpec};
use crate::natnet::axes::MotiveAxes;
use crate::natnet::encode::FrameOut;
use crate::natnet::server::{BODY_MARKERS_MM, NatNetServer, ticks_at};
use crate::rtde::ControllerState;
use crate::rtde::packet::{
    ROBOT_MODE_RUNNING, RUNTIME_PLAYING, SAFETY_MODE_NORMAL, SAFETY_MODE_PROTECTIVE_STOP,
};
use crate::rtde::server::StateSource;
use crate::sensors::wt61cl_serve::Wt61Line;

/// The emulated controller's torque constants, Nm/A (its `actual_current` is its torques over
/// these). Made up for the emulation: UR publishes none.
pub const EMULATED_TORQUE_CONSTANTS: [f64; 6] = [13.0, 13.0, 13.0, 9.0, 9.0, 9.0];

/// Camera data reaches Motive this long after mid-exposure, s.
pub(crate) const NATNET_RECEIVED_S: f64 = 0.0019;
/// Motive sends a frame this long after mid-exposure, s (its software latency).
pub(crate) const NATNET_TRANSMIT_S: f64 = 0.0028;
/// The marker body's mean marker error, Motive units (m).
const MEAN_ERROR_M: f32 = 0.000_15;

/// A stretch of emulated time: `at=S,until=S`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Start, s.
    pub at_s: f64,
    /// End, s.
    pub until_s: f64,
}

impl Window {
    /// Whether `t_s` falls in it.
    pub fn holds(&self, t_s: f64) -> bool {
        t_s >= self.at_s && t_s < self.until_s
    }
}

impl std::str::FromStr for Window {
    type Err = String;
    /// Parses `at=S,until=S`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (mut at, mut until) = (None, None);
        for part in s.split(',') {
            let (k, v) = part
                .split_once('=')
                .ok_or_else(|| format!("'{part}' is not key=value (in '{s}')"))?;
            let v: f64 = v
                .trim()
                .parse()
                .map_err(|_| format!("{k}: '{v}' is not a number"))?;
            match k.trim() {
                "at" => at = Some(v),
                "until" => until = Some(v),
                other => return Err(format!("unknown key '{other}' (use at, until)")),
            }
        }
        let (at_s, until_s) = (at.ok_or("missing at=S")?, until.ok_or("missing until=S")?);
        if !(at_s.is_finite() && until_s.is_finite() && 0.0 <= at_s && at_s < until_s) {
            return Err("need 0 <= at < until".into());
        }
        Ok(Window { at_s, until_s })
    }
}

/// The protocols an emulation serves.
pub struct Served {
    /// CLOCK_MONOTONIC at emulated time 0, ns.
    pub epoch_ns: u64,
    /// The WT61CL's serial line.
    pub imu: Option<Wt61Line>,
    /// The emulated Motive, and its axes.
    pub natnet: Option<(NatNetServer, MotiveAxes)>,
    /// When the rigid body is out of the cameras' view (Motive streams it untracked).
    pub occlusions: Vec<Window>,
    /// When the emulated Motive restarts, s: it closes its socket, binds the same port again
    /// and numbers its frames from 1 again (its clients must find it again).
    pub natnet_restart_at: Option<f64>,
    frame_number: i32,
}

impl Served {
    /// Nothing served yet; the epoch is now.
    pub fn new() -> Self {
        Served {
            epoch_ns: monotonic_ns(),
            imu: None,
            natnet: None,
            occlusions: Vec::new(),
            natnet_restart_at: None,
            frame_number: 0,
        }
    }

    /// Motive restarts: the server is made again on its port, its frame numbers from 1.
    fn restart_natnet(&mut self) {
        let Some((server, axes)) = self.natnet.take() else {
            return;
        };
        let mut cfg = server.config().clone();
        if let Ok(a) = server.local_addr() {
            cfg.command = a;
        }
        drop(server);
        match NatNetServer::bind(cfg) {
            Ok(s) => {
                tracing::info!("the emulated Motive restarted");
                self.natnet = Some((s, axes));
                self.frame_number = 0;
            }
            Err(e) => {
                tracing::warn!("the emulated Motive cannot bind again after its restart: {e}")
            }
        }
    }

    /// Sends what the emulator's last step `f` produced.
    pub fn send(&mut self, emulator: &Emulator, f: &EmulatedFrame) {
        if let Some(line) = self.imu.as_mut() {
            for frame in emulator.imu_bytes() {
                line.send(frame);
            }
        }
        if self.natnet_restart_at.is_some_and(|at| f.t_s >= at) {
            self.natnet_restart_at = None;
            self.restart_natnet();
        }
        if let Some((server, axes)) = self.natnet.as_mut() {
            server.poll_commands(monotonic_ns());
            let body = emulator.body_in_camera();
            let tracked = !self.occlusions.iter().any(|w| w.holds(f.t_s));
            let (mut position, mut orientation_xyzw) = axes.to_motive(body);
            let mut markers = BODY_MARKERS_MM
                .map(|m| axes.point_to_motive(body.transform_point3(DVec3::from(m))));
            if !tracked {
                // What Motive streams for a body it lost: present, flagged, no pose.
                (position, orientation_xyzw, markers) =
                    ([0.0; 3], [0.0, 0.0, 0.0, 1.0], [[0.0; 3]; 3]);
            }
            self.frame_number += 1;
            server.send(&FrameOut {
                frame_number: self.frame_number,
                body_id: server.body_id(),
                tracking_valid: tracked,
                position,
                orientation_xyzw,
                markers,
                mean_error: MEAN_ERROR_M,
                timestamp_s: f.t_s,
                ticks: [
                    ticks_at(f.t_s),
                    ticks_at(f.t_s + NATNET_RECEIVED_S),
                    ticks_at(f.t_s + NATNET_TRANSMIT_S),
                ],
            });
        }
    }
}

impl Default for Served {
    fn default() -> Self {
        Served::new()
    }
}

/// The emulated controller's joints: a fresh copy of the emulator's program per client,
/// evaluated at each package's instant, in the UR controller's convention (rad), with the
/// velocity from the last two instants; the arm running, except in a protective stop (safety
/// mode 3) during `stops`. Its torques, temperatures and payload are those of the emulated
/// arm's mechanics (zero for an arm without), its currents the torques over
/// [`EMULATED_TORQUE_CONSTANTS`].
pub fn controller_source(
    emulator: &Emulator,
    stops: Vec<Window>,
) -> Result<impl Fn() -> StateSource + Send + 'static, jointwatch_kin::ModelError> {
    let to_ur = emulator.config().model.to_ur()?;
    let template = std::sync::Mutex::new(emulator.program_restarted());
    // A controller reports its signals whatever the arm: a rigid one's are its gravity torques.
    let (spec, arm, seed) = (
        MechanicsSpec {
            report_signals: true,
            ..emulator.mechanics().spec().clone()
        },
        emulator.true_arm().clone(),
        emulator.config().seed,
    );
    Ok(move || -> StateSource {
        let mut program = template
            .lock()
            .map(|p| p.restarted())
            .expect("program template");
        let mut last: Option<(f64, [f64; 6])> = None;
        let stops = stops.clone();
        // The controller's noise on a stream apart from the emulator's.
        let mut mech = Mechanics::new(spec.clone(), &arm, seed ^ 0x5e_55_10_00);
        Box::new(move |t: f64| {
            let q_model = program.at(t);
            let q = to_ur.apply(&q_model).map(f64::to_radians);
            let qd = match last {
                Some((t0, q0)) if t > t0 => std::array::from_fn(|j| (q[j] - q0[j]) / (t - t0)),
                _ => [0.0; 6],
            };
            last = Some((t, q));
            let stopped = stops.iter().any(|w| w.holds(t));
            mech.set_time(t);
            // Every client is sent the same values at the same instant.
            mech.reseed_noise(t.to_bits());
            let payload = mech.payload(program.moves_done());
            let sig = mech.report(&q_model, &qd.map(f64::to_degrees), &payload);
            let torques_nm = sig.torques_nm.unwrap_or_default();
            ControllerState {
                torques_nm,
                currents_a: std::array::from_fn(|j| torques_nm[j] / EMULATED_TORQUE_CONSTANTS[j]),
                temperatures_c: sig.temperatures_c.unwrap_or_default(),
                payload_kg: payload.mass_kg,
                payload_cog_m: payload.cog_mm.map(|v| v * 1e-3),
                timestamp_s: 0.0,
                q_rad: q,
                qd_rad_s: qd,
                robot_mode: ROBOT_MODE_RUNNING,
                safety_mode: if stopped {
                    SAFETY_MODE_PROTECTIVE_STOP
                } else {
                    SAFETY_MODE_NORMAL
                },
                runtime_state: RUNTIME_PLAYING,
            }
        })
    })
}
