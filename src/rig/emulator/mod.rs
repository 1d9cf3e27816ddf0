//! The emulated cell: a UR10 running a motion program with scheduled joint offsets, seen by an
//! emulated optical tracker (camera frame, eq. 14-15) and WT61CL (real frames through the
//! real codec), with the controller's reported joints; the cell may depart from the nominal
//! one in the ways a real cell does ([`cell`]). It is a clock-free generator: the producer
//! paces it in real time, dataset generation runs it as fast as it can.

pub mod cell;
mod frame;
pub mod mechanics;
pub mod program;
mod recording;

use nalgebra::Rotation3;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

pub use cell::{ArmSpec, CellError, CellSpec, RegistrationCreep};
pub use frame::{healthy_samples, row_from_frame, sample_from_frame};
pub use mechanics::{Mechanics, MechanicsSpec, Warmup};
pub use program::{Program, ProgramError};

use crate::sensors::imu::{ImuAligner, ImuNoise, RATE_HZ as IMU_RATE_HZ, Wt61Emulator};
use crate::sensors::optitrack::{OpticalNoise, OpticalTracker};
use crate::sensors::wt61cl::{Decoder, FRAME_LEN, Wt61Frame};
use jointwatch_feed::ControllerSignals;
use jointwatch_kin::{Joints, RobotModel};

/// A scheduled joint offset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FaultSpec {
    /// Joint 1..6.
    pub joint: u8,
    /// Offset in degrees.
    pub deg: f64,
    /// Start time, s.
    pub at_s: f64,
    /// End time, s (never when `None`).
    pub until_s: Option<f64>,
    /// Seconds the offset takes to grow from nothing at `at_s` to `deg` (a drift: a slipping
    /// encoder coupling, a loosening flange); 0 for a step.
    #[serde(default)]
    pub ramp_s: f64,
}

impl FaultSpec {
    /// A step of `deg` on `joint` from `at_s` on, never removed.
    pub fn step(joint: u8, deg: f64, at_s: f64) -> Self {
        FaultSpec {
            joint,
            deg,
            at_s,
            until_s: None,
            ramp_s: 0.0,
        }
    }
}

impl std::str::FromStr for FaultSpec {
    type Err = String;

    /// Parses `joint=J,deg=D,at=S[,until=S][,ramp=S]`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (mut joint, mut deg, mut at, mut until, mut ramp) = (None, None, None, None, None);
        for part in s.split(',') {
            let (k, v) = part
                .split_once('=')
                .ok_or_else(|| format!("'{part}' is not key=value (in '{s}')"))?;
            let num = |v: &str| {
                v.trim()
                    .parse::<f64>()
                    .map_err(|_| format!("{k}: '{v}' is not a number"))
            };
            match k.trim() {
                "joint" => joint = Some(num(v)?),
                "deg" => deg = Some(num(v)?),
                "at" => at = Some(num(v)?),
                "until" => until = Some(num(v)?),
                "ramp" => ramp = Some(num(v)?),
                other => {
                    return Err(format!(
                        "unknown key '{other}' (use joint, deg, at, until, ramp)"
                    ));
                }
            }
        }
        let joint = joint.ok_or("missing joint=1..6")?;
        if joint.fract() != 0.0 || !(1.0..=6.0).contains(&joint) {
            return Err(format!("joint must be 1..6, got {joint}"));
        }
        let deg = deg.ok_or("missing deg=D")?;
        if !deg.is_finite() || deg.abs() > 45.0 {
            return Err(format!(
                "deg must be a finite offset within +-45, got {deg}"
            ));
        }
        let at_s = at.unwrap_or(0.0);
        if !at_s.is_finite() || at_s < 0.0 || until.is_some_and(|u: f64| u.is_nan() || u <= at_s) {
            return Err("need 0 <= at < until".into());
        }
        let ramp_s = ramp.unwrap_or(0.0);
        if !(ramp_s.is_finite() && ramp_s >= 0.0) {
            return Err(format!("ramp must be seconds >= 0, got {ramp_s}"));
        }
        Ok(FaultSpec {
            joint: joint as u8,
            deg,
            at_s,
            until_s: until,
            ramp_s,
        })
    }
}

/// Where the published orientation comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum OrientationSource {
    /// The optical rigid body (reliable; the default).
    #[default]
    Optical,
    /// The WT61CL, its yaw aligned once to the optical orientation at start-up (then it drifts).
    Imu,
}

impl jointwatch_util::named::Named for OrientationSource {
    const ALL: &'static [Self] = &[OrientationSource::Optical, OrientationSource::Imu];

    fn name(self) -> &'static str {
        match self {
            OrientationSource::Optical => "optical",
            OrientationSource::Imu => "imu",
        }
    }
}

/// Everything that determines an emulation run.
#[derive(Debug, Clone)]
pub struct EmulatorConfig {
    /// Kinematic model of the arm (and the convention of the reported joints).
    pub model: RobotModel,
    /// Camera frame rate, Hz (120 native, 250 as in the paper).
    pub rate_hz: f64,
    /// Optical tracker noise.
    pub optical: OpticalNoise,
    /// Attitude sensor noise and drift.
    pub imu: ImuNoise,
    /// Orientation source.
    pub orientation: OrientationSource,
    /// Scheduled faults.
    pub faults: Vec<FaultSpec>,
    /// Seed of every noise source.
    pub seed: u64,
    /// How the cell departs from the nominal one (default: it does not).
    pub cell: CellSpec,
}

impl EmulatorConfig {
    /// The rig as it usually is: default sensor noise, optical orientation, no faults, an exact
    /// camera registration.
    pub fn realistic(model: RobotModel, rate_hz: f64, seed: u64) -> Self {
        EmulatorConfig {
            model,
            rate_hz,
            optical: OpticalNoise::default(),
            imu: ImuNoise::default(),
            orientation: OrientationSource::Optical,
            faults: vec![],
            seed,
            cell: CellSpec::default(),
        }
    }
}

/// One camera frame's worth of output, in the robot base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmulatedFrame {
    /// The frame's time stamp since the start, s: its arrival (the joints' instant, jitter
    /// included), or with `stamp_apart` the pose's own instant.
    pub t_s: f64,
    /// With `stamp_apart`: the joints' own time stamp, s.
    pub joints_t_s: Option<f64>,
    /// Measured flange position, mm.
    pub position_mm: [f64; 3],
    /// Measured flange orientation.
    pub rotation: Rotation3<f64>,
    /// Joint angles the controller reports (the commanded ones).
    pub q_reported: Joints,
    /// Ground truth: faulty joint (0 healthy).
    pub label: u8,
    /// Ground truth: offset, deg.
    pub fault_deg: f64,
    /// What the controller reports besides the joints, at their instant (nothing for an arm
    /// without [`MechanicsSpec`]).
    pub signals: ControllerSignals,
}

/// The generator.
pub struct Emulator {
    cfg: EmulatorConfig,
    program: Program,
    /// The arm the pose shows (the nominal model unless the cell says otherwise), as it is
    /// at the moment (compliant, loaded, warm where the cell says so).
    mech: Mechanics,
    /// The commanded joints at the last tick, for the joints' speed.
    last_cmd: Option<(f64, Joints)>,
    /// The same program evaluated at the pose's instant, when that is not the joints'.
    pose_program: Option<Program>,
    cell_rng: ChaCha8Rng,
    last_stamp_s: f64,
    tracker: OpticalTracker,
    imu: Wt61Emulator,
    decoder: Decoder,
    aligner: ImuAligner,
    last_imu_angles: Option<[f64; 3]>,
    next_imu_k: u64,
    /// The WT61CL's frames of the last step, as it sends them.
    imu_bytes: [[u8; FRAME_LEN]; IMU_FRAMES_PER_STEP],
    imu_frames: usize,
    /// The marker body as the tracker measured it in the last step, camera frame (mm).
    last_body: glam::DAffine3,
    rng: ChaCha8Rng,
    k: u64,
}

/// The most WT61CL frames one camera frame can bring (three kinds per IMU sample, the IMU at
/// up to four samples per camera frame); more are left out of [`Emulator::imu_bytes`] only.
const IMU_FRAMES_PER_STEP: usize = 12;

impl Emulator {
    /// The WT61CL's frames that the last [`Self::next_frame`] produced, the 11 bytes each as
    /// the sensor sends them (what `--serve-wt61cl` writes to its serial line).
    pub(crate) fn imu_bytes(&self) -> &[[u8; FRAME_LEN]] {
        &self.imu_bytes[..self.imu_frames]
    }

    /// A fresh run of `program` under `cfg`; fails when the cell's settings do not fit.
    pub fn new(cfg: EmulatorConfig, program: Program) -> Result<Self, CellError> {
        cfg.cell.check()?;
        let arm = cfg.cell.true_arm(&cfg.model)?;
        let rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        Ok(Emulator {
            mech: Mechanics::new(cfg.cell.mechanics.clone(), &arm, cfg.seed),
            last_cmd: None,
            pose_program: (cfg.cell.stream_delay_ms != 0.0).then(|| program.restarted()),
            cell_rng: cell::cell_rng(cfg.seed),
            last_stamp_s: f64::NEG_INFINITY,
            tracker: OpticalTracker::paper_rig(cfg.optical)
                .with_misregistration(&cfg.cell.camera_error)
                .with_body_error(&cfg.cell.tool_error),
            imu: Wt61Emulator::new(cfg.imu, 37.0),
            decoder: Decoder::default(),
            aligner: ImuAligner::default(),
            imu_bytes: [[0; FRAME_LEN]; IMU_FRAMES_PER_STEP],
            imu_frames: 0,
            last_body: glam::DAffine3::IDENTITY,
            last_imu_angles: None,
            next_imu_k: 0,
            rng,
            k: 0,
            program,
            cfg,
        })
    }

    /// The marker rigid body's pose as the tracker measured it in the last step, in the
    /// camera (cell) frame, mm: what an emulated Motive streams.
    pub(crate) fn body_in_camera(&self) -> &glam::DAffine3 {
        &self.last_body
    }

    /// The motion program from its start (an emulated controller evaluates it at its own
    /// instants).
    pub(crate) fn program_restarted(&self) -> Program {
        self.program.restarted()
    }

    /// The arm the emulator really moves (cold: its kinematics before any warm-up).
    pub fn true_arm(&self) -> &RobotModel {
        self.mech.cold_arm()
    }

    /// The arm's mechanics as they are at the last frame (links grown, payload program).
    pub fn mechanics(&self) -> &Mechanics {
        &self.mech
    }

    /// The configuration.
    pub fn config(&self) -> &EmulatorConfig {
        &self.cfg
    }

    /// The program's name.
    pub fn program_name(&self) -> &str {
        self.program.name()
    }

    /// The active offset at `t_s`: (joint, deg); the last listed active fault wins the label.
    fn fault_at(&self, t_s: f64) -> (u8, f64, Joints) {
        let mut offsets = [0.0; 6];
        let (mut label, mut deg) = (0, 0.0);
        for f in &self.cfg.faults {
            if t_s >= f.at_s && f.until_s.is_none_or(|u| t_s < u) {
                let grown = if f.ramp_s > 0.0 {
                    ((t_s - f.at_s) / f.ramp_s).min(1.0)
                } else {
                    1.0
                };
                offsets[f.joint as usize - 1] += f.deg * grown;
                label = f.joint;
                deg = f.deg * grown;
            }
        }
        (label, deg, offsets)
    }

    /// The next camera frame that reaches the producer (a cell that drops frames skips
    /// some).
    pub fn next_frame(&mut self) -> EmulatedFrame {
        loop {
            let f = self.next_tick();
            // The camera starts at t = 0: a pose stamped before it (its instant before the
            // start, or jitter) is not there.
            if f.t_s < 0.0 {
                continue;
            }
            let drop = self.cfg.cell.drop_rate;
            if drop == 0.0 || self.cell_rng.random::<f64>() >= drop {
                return f;
            }
        }
    }

    /// A time stamp with the cell's jitter, kept increasing.
    fn stamp(&mut self, t_s: f64) -> f64 {
        let j = self.cfg.cell.jitter_ms;
        let mut t = t_s;
        if j > 0.0 {
            t += 1e-3
                * j
                * rand_distr::Distribution::<f64>::sample(
                    &rand_distr::StandardNormal,
                    &mut self.cell_rng,
                );
        }
        let t = t.max(self.last_stamp_s + 1e-6);
        self.last_stamp_s = t;
        t
    }

    /// The next camera frame, lost or not.
    fn next_tick(&mut self) -> EmulatedFrame {
        let t_s = self.k as f64 / self.cfg.rate_hz;
        self.k += 1;
        let q_cmd = self.program.at(t_s);
        self.imu_frames = 0;
        // The instant the pose shows: the joints' instant less the cell's stream delay.
        let t_pose = t_s - 1e-3 * self.cfg.cell.stream_delay_ms;
        let q_pose = match &mut self.pose_program {
            Some(p) => p.at(t_pose.max(0.0)),
            None => q_cmd,
        };
        let (label, fault_deg, offsets) = self.fault_at(t_pose);
        let q_offset: Joints = std::array::from_fn(|i| q_pose[i] + offsets[i]);
        // The arm as it is at the pose's instant: warmed, carrying what that move carries,
        // each joint yielding under its load.
        self.mech.set_time(t_pose);
        let pose_moves = self
            .pose_program
            .as_ref()
            .map_or(self.program.moves_done(), Program::moves_done);
        let q_true = self
            .mech
            .deflected(&q_offset, &self.mech.payload(pose_moves));
        let flange = self.mech.arm().fk(&q_true);
        let signals = self.controller_signals(t_s, &q_cmd);
        // The WT61CL runs at its own rate; its frames up to now pass through the codec. Between
        // camera frames the arm moves little, so the current true orientation stands for it.
        while (self.next_imu_k as f64) / IMU_RATE_HZ <= t_s {
            let t_imu = self.next_imu_k as f64 / IMU_RATE_HZ;
            self.next_imu_k += 1;
            for frame in self.imu.frames(t_imu, &flange.rotation, &mut self.rng) {
                if self.imu_frames < IMU_FRAMES_PER_STEP {
                    self.imu_bytes[self.imu_frames] = frame;
                    self.imu_frames += 1;
                }
                let last = &mut self.last_imu_angles;
                self.decoder.feed(&frame, |f| {
                    if let Wt61Frame::Angle { deg, .. } = f {
                        *last = Some(deg);
                    }
                });
            }
        }
        if !self.cfg.cell.creep.is_none() {
            self.creep_registrations(t_pose);
        }
        let body = self.tracker.measure(&flange, &mut self.rng);
        self.last_body = body;
        let optical = self.tracker.flange_in_base(&body);
        let rotation = match (self.cfg.orientation, self.last_imu_angles) {
            (OrientationSource::Imu, Some(a)) => self.aligner.orientation(&a, &optical.rotation),
            _ => optical.rotation,
        };
        let p = optical.translation.vector;
        let (stamp, joints_t_s) = if self.cfg.cell.stamp_apart {
            let pose = self.stamp(t_pose);
            (pose, Some(t_s))
        } else {
            (self.stamp(t_s), None)
        };
        EmulatedFrame {
            t_s: stamp,
            joints_t_s,
            position_mm: [p.x, p.y, p.z],
            rotation,
            q_reported: q_cmd,
            label,
            fault_deg,
            signals,
        }
    }

    /// The tracker's true registrations as they have crept by `t_s` (the believed ones stay).
    fn creep_registrations(&mut self, t_s: f64) {
        let cell = &self.cfg.cell;
        let done = cell.creep.done_at(t_s);
        let camera = cell::RegistrationCreep::moved(&cell.camera_error, &cell.creep.camera, done);
        let tool = cell::RegistrationCreep::moved(&cell.tool_error, &cell.creep.tool, done);
        // Each sets its true frame from the believed one, so nothing accumulates.
        self.tracker = self
            .tracker
            .clone()
            .with_misregistration(&camera)
            .with_body_error(&tool);
    }

    /// What the controller reports at the joints' instant `t_s`, commanding `q_cmd`.
    fn controller_signals(&mut self, t_s: f64, q_cmd: &Joints) -> ControllerSignals {
        let qd: Joints = match self.last_cmd {
            Some((t0, q0)) if t_s > t0 => std::array::from_fn(|i| (q_cmd[i] - q0[i]) / (t_s - t0)),
            _ => [0.0; 6],
        };
        self.last_cmd = Some((t_s, *q_cmd));
        let payload = self.mech.payload(self.program.moves_done());
        self.mech.report(q_cmd, &qd, &payload)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn quiet(faults: Vec<FaultSpec>) -> EmulatorConfig {
        EmulatorConfig {
            model: RobotModel::ur10(),
            rate_hz: 250.0,
            optical: OpticalNoise {
                along_mm: 0.0,
                across_mm: 0.0,
                rot_deg: 0.0,
            },
            imu: ImuNoise {
                static_deg: 0.0,
                dynamic_deg: 0.0,
                yaw_drift_deg_per_min: 0.0,
                yaw_walk_deg_per_sqrt_s: 0.0,
            },
            orientation: OrientationSource::Optical,
            faults,
            seed: 1,
            cell: CellSpec::default(),
        }
    }

    #[test]
    fn fault_specs_parse_and_refuse_nonsense() {
        let f: FaultSpec = "joint=3,deg=0.5,at=2.5,until=10".parse().unwrap();
        assert_eq!(
            f,
            FaultSpec {
                joint: 3,
                deg: 0.5,
                at_s: 2.5,
                until_s: Some(10.0),
                ramp_s: 0.0,
            }
        );
        assert!(
            "joint=7,deg=1"
                .parse::<FaultSpec>()
                .unwrap_err()
                .contains("1..6")
        );
        assert!("joint=2,deg=1,at=5,until=4".parse::<FaultSpec>().is_err());
        assert!(
            "joint=2,size=1"
                .parse::<FaultSpec>()
                .unwrap_err()
                .contains("unknown key")
        );
    }

    #[test]
    fn a_noise_free_run_sees_exactly_the_faulty_pose() {
        let m = RobotModel::ur10();
        let cfg = quiet(vec![FaultSpec {
            joint: 2,
            deg: 0.5,
            at_s: 1.0,
            until_s: Some(2.0),
            ramp_s: 0.0,
        }]);
        let mut e = Emulator::new(cfg, Program::paper(&m)).unwrap();
        for _ in 0..750 {
            let f = e.next_frame();
            let mut q = f.q_reported;
            let active = f.t_s >= 1.0 && f.t_s < 2.0;
            assert_eq!(f.label, if active { 2 } else { 0 }, "t {}", f.t_s);
            if active {
                q[1] += 0.5;
            }
            let want = m.fk(&q);
            let d = (nalgebra::Vector3::from(f.position_mm) - want.translation.vector).norm();
            assert!(d < 1e-6, "t {}: {d}", f.t_s);
        }
    }

    #[test]
    fn a_lagging_camera_stamped_apart_starts_at_zero_and_shows_the_past() {
        let m = RobotModel::ur10();
        let mut cfg = quiet(vec![]);
        cfg.cell = CellSpec {
            stream_delay_ms: 6.0,
            stamp_apart: true,
            jitter_ms: 0.3,
            ..CellSpec::default()
        };
        let mut e = Emulator::new(cfg, Program::random(&m, 3, 60.0)).unwrap();
        let mut twin = Program::random(&m, 3, 60.0);
        let mut last = f64::NEG_INFINITY;
        for _ in 0..500 {
            let f = e.next_frame();
            assert!(f.t_s >= 0.0 && f.t_s > last, "{} after {last}", f.t_s);
            last = f.t_s;
            // The joints are the program's at their stamp; the pose the program's 6 ms before.
            let tj = f.joints_t_s.unwrap();
            assert_eq!(f.q_reported, twin.at(tj));
            let shown = m.fk(&Program::random(&m, 3, 60.0).at(tj - 0.006));
            let d = (Vector3::from(f.position_mm) - shown.translation.vector).norm();
            assert!(d < 1e-6, "{d}");
        }
    }

    #[test]
    fn imu_orientation_follows_the_optical_one_until_it_drifts() {
        let m = RobotModel::ur10();
        let mut cfg = quiet(vec![]);
        cfg.orientation = OrientationSource::Imu;
        cfg.imu.yaw_drift_deg_per_min = 60.0;
        let mut e = Emulator::new(cfg, Program::paper(&m)).unwrap();
        let mut last = 0.0;
        for _ in 0..1000 {
            let f = e.next_frame();
            let truth = m.fk(&f.q_reported).rotation;
            let err = jointwatch_kin::rotation::rotation_log(&(f.rotation * truth.inverse()))
                .norm()
                .to_degrees();
            last = err;
        }
        // 4 s at 1 deg/s of drift, plus quantisation and the hold between IMU frames.
        assert!(last > 3.0 && last < 6.0, "{last}");
    }
}
