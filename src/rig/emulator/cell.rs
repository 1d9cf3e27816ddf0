//! How an emulated cell departs from the nominal one its producer believes in: the arm's own
//! kinematics (a seeded DH error or a calibrated model file as the "true" arm), the camera's
//! and the marker body's misregistration (and its slow creep), a delay between the pose and
//! the joint streams, frames the camera loses and jitter on the time stamps, and the arm's
//! mechanics (a compliant, loaded, warming arm: [`super::mechanics`]). The default is the
//! nominal cell.

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use jointwatch_kin::{FrameSpec, ModelError, RobotModel};

/// The arm the emulator really moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ArmSpec {
    /// Exactly the nominal model.
    #[default]
    Nominal,
    /// The nominal table with every a and d off by up to `mm` and every twist and zero by up to
    /// `deg` (uniform, seeded): an arm without its factory calibration.
    DhError {
        /// Largest length error, mm.
        mm: f64,
        /// Largest angle error, deg.
        deg: f64,
        /// Seed of the errors.
        seed: u64,
    },
    /// A model file (for example one read from a controller's `calibration.conf`).
    Model(String),
    /// A model given in full (a study's arm with a controller's factory calibration).
    Table(Box<RobotModel>),
}

/// Why a cell cannot be emulated.
#[derive(Debug, thiserror::Error)]
pub enum CellError {
    /// The true arm's model file is unusable.
    #[error("true arm: {0}")]
    Model(#[from] ModelError),
    /// The true arm takes its joints in another convention than the nominal model.
    #[error(
        "true arm '{arm}' takes joints in the {arm_convention} convention, the nominal model '{nominal}' in the {nominal_convention}"
    )]
    Convention {
        /// The true arm's name.
        arm: String,
        /// Its convention.
        arm_convention: &'static str,
        /// The nominal model's name.
        nominal: String,
        /// Its convention.
        nominal_convention: &'static str,
    },
    /// A setting is out of range.
    #[error("cell: {0}")]
    Invalid(String),
}

/// Everything in which the emulated cell differs from the nominal one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct CellSpec {
    /// The arm's own kinematics.
    pub arm: ArmSpec,
    /// Camera-to-base misregistration: the measured base-frame pose comes out as this transform
    /// (in the base frame) times the true one.
    pub camera_error: FrameSpec,
    /// The marker body's real pose on the flange against the believed one (body frame).
    pub tool_error: FrameSpec,
    /// The pose shows the arm this long before the joints' instant, ms (a camera pipeline's
    /// latency; negative when the joints lag the pose).
    pub stream_delay_ms: f64,
    /// Share of camera frames that never reach the producer, 0..1.
    pub drop_rate: f64,
    /// Jitter of the time stamps (1 sigma), ms.
    pub jitter_ms: f64,
    /// Stamp the pose at its own instant and the joints at theirs (a producer that pairs the
    /// two streams by their own clocks), instead of one arrival time for both.
    pub stamp_apart: bool,
    /// The arm's compliance, payload and warm-up, and what its controller reports of them.
    pub mechanics: super::mechanics::MechanicsSpec,
    /// The registrations' slow creep from the errors above over the shift (a camera mount
    /// that settles, a marker plate that works loose).
    pub creep: RegistrationCreep,
}

/// How far the camera's and the marker body's registrations creep from where they were at
/// the start: each error goes to itself plus its creep along `1 - exp(-t / time_constant_s)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RegistrationCreep {
    /// The camera's creep, in the base frame as `camera_error`.
    pub camera: FrameSpec,
    /// The marker body's creep, in the body frame as `tool_error`.
    pub tool: FrameSpec,
    pub time_constant_s: f64,
}

impl Default for RegistrationCreep {
    fn default() -> Self {
        RegistrationCreep {
            camera: FrameSpec::default(),
            tool: FrameSpec::default(),
            time_constant_s: 7200.0,
        }
    }
}

impl RegistrationCreep {
    /// Whether anything creeps.
    pub fn is_none(&self) -> bool {
        self.camera == FrameSpec::default() && self.tool == FrameSpec::default()
    }

    /// The share of the creep done at `t_s`.
    pub(crate) fn done_at(&self, t_s: f64) -> f64 {
        1.0 - (-t_s.max(0.0) / self.time_constant_s).exp()
    }

    /// `start` moved by the share `done` of `creep` (component by component: both are small).
    pub fn moved(start: &FrameSpec, creep: &FrameSpec, done: f64) -> FrameSpec {
        FrameSpec {
            xyz_mm: std::array::from_fn(|i| start.xyz_mm[i] + done * creep.xyz_mm[i]),
            rotvec_deg: std::array::from_fn(|i| start.rotvec_deg[i] + done * creep.rotvec_deg[i]),
        }
    }
}

/// Largest stream delay the emulator takes, ms.
pub const MAX_DELAY_MS: f64 = 200.0;

impl CellSpec {
    /// Whether it is the nominal cell.
    pub fn is_nominal(&self) -> bool {
        *self == CellSpec::default()
    }

    /// Checks the ranges.
    pub fn check(&self) -> Result<(), CellError> {
        let bad = |m: String| Err(CellError::Invalid(m));
        let frames = [
            ("camera_error", &self.camera_error),
            ("tool_error", &self.tool_error),
            ("creep.camera", &self.creep.camera),
            ("creep.tool", &self.creep.tool),
        ];
        for (name, f) in frames {
            if !f.xyz_mm.iter().chain(&f.rotvec_deg).all(|v| v.is_finite()) {
                return bad(format!("{name} must hold finite numbers"));
            }
        }
        if !(self.stream_delay_ms.is_finite() && self.stream_delay_ms.abs() <= MAX_DELAY_MS) {
            return bad(format!(
                "stream delay {} ms must be within +-{MAX_DELAY_MS}",
                self.stream_delay_ms
            ));
        }
        if !(0.0..0.9).contains(&self.drop_rate) {
            return bad(format!("drop rate {} must be in [0, 0.9)", self.drop_rate));
        }
        if !(self.jitter_ms.is_finite() && (0.0..=10.0).contains(&self.jitter_ms)) {
            return bad(format!("jitter {} ms must be in [0, 10]", self.jitter_ms));
        }
        self.mechanics.check().map_err(CellError::Invalid)?;
        let tc = self.creep.time_constant_s;
        if !(tc.is_finite() && tc > 0.0) {
            return bad(format!("creep time constant {tc} s must be > 0"));
        }
        if let ArmSpec::DhError { mm, deg, .. } = self.arm
            && !(mm.is_finite()
                && deg.is_finite()
                && (0.0..=50.0).contains(&mm)
                && (0.0..=5.0).contains(&deg))
        {
            return bad(format!(
                "DH error {mm} mm / {deg} deg must be within 50 mm and 5 deg"
            ));
        }
        Ok(())
    }

    /// The arm the emulator moves, from the nominal model.
    pub fn true_arm(&self, nominal: &RobotModel) -> Result<RobotModel, CellError> {
        let arm = match &self.arm {
            ArmSpec::Nominal => return Ok(nominal.clone()),
            ArmSpec::DhError { mm, deg, seed } => dh_error(nominal, *mm, *deg, *seed),
            ArmSpec::Model(path) => RobotModel::load(std::path::Path::new(path))?,
            ArmSpec::Table(model) => (**model).clone(),
        };
        let (a, n) = (arm.joint_convention()?, nominal.joint_convention()?);
        if a != n {
            return Err(CellError::Convention {
                arm: arm.name.clone(),
                arm_convention: a.name(),
                nominal: nominal.name.clone(),
                nominal_convention: n.name(),
            });
        }
        Ok(arm)
    }

    /// One line for feed comments and reports.
    pub fn describe(&self) -> String {
        if self.is_nominal() {
            return "nominal".into();
        }
        let mut parts = Vec::new();
        match &self.arm {
            ArmSpec::Nominal => {}
            ArmSpec::DhError { mm, deg, seed } => {
                parts.push(format!("DH error +-{mm} mm +-{deg} deg (seed {seed})"))
            }
            ArmSpec::Model(p) => parts.push(format!("true arm {p}")),
            ArmSpec::Table(m) => parts.push(format!("true arm {}", m.name)),
        }
        let frame = |f: &FrameSpec| {
            format!(
                "({}, {}, {}) mm ({}, {}, {}) deg",
                f.xyz_mm[0],
                f.xyz_mm[1],
                f.xyz_mm[2],
                f.rotvec_deg[0],
                f.rotvec_deg[1],
                f.rotvec_deg[2]
            )
        };
        if self.camera_error != FrameSpec::default() {
            parts.push(format!("camera error {}", frame(&self.camera_error)));
        }
        if self.tool_error != FrameSpec::default() {
            parts.push(format!("tool error {}", frame(&self.tool_error)));
        }
        if !self.creep.is_none() {
            parts.push(format!(
                "registration creep: camera {}, tool {} (time constant {} s)",
                frame(&self.creep.camera),
                frame(&self.creep.tool),
                self.creep.time_constant_s
            ));
        }
        if self.stream_delay_ms != 0.0 {
            parts.push(format!(
                "pose {} ms behind the joints",
                self.stream_delay_ms
            ));
        }
        if self.drop_rate > 0.0 {
            parts.push(format!("{}% of frames dropped", 100.0 * self.drop_rate));
        }
        if self.jitter_ms > 0.0 {
            parts.push(format!("{} ms stamp jitter", self.jitter_ms));
        }
        if self.stamp_apart {
            parts.push("pose and joints stamped apart".into());
        }
        if !self.mechanics.is_rigid() {
            parts.push(self.mechanics.describe());
        }
        parts.join(", ")
    }
}

/// `nominal` with every a, d off by up to `mm` and every twist and zero offset by up to `deg`.
pub fn dh_error(nominal: &RobotModel, mm: f64, deg: f64, seed: u64) -> RobotModel {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xd4_e770_0000);
    let mut m = nominal.clone();
    let mut u = |max: f64| {
        if max > 0.0 {
            rng.random_range(-max..max)
        } else {
            0.0
        }
    };
    for j in &mut m.joints {
        j.a_mm += u(mm);
        j.d_mm += u(mm);
        j.alpha_deg += u(deg);
        j.offset_deg += u(deg);
    }
    m.name = format!(
        "{} with a DH error (+-{mm} mm, +-{deg} deg, seed {seed})",
        nominal.name
    );
    m
}

/// The cell's own randomness (dropped frames, jitter), apart from the sensors' noise so that a
/// nominal cell draws exactly what it always drew.
pub(super) fn cell_rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ 0xce11_0000_0000)
}
