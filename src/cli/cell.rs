//! The flags that make the emulated rig any real cell: the arm's own kinematics, camera and
//! tool misregistration (and its creep), a stream delay, lost frames and time-stamp jitter,
//! and the arm's mechanics (compliant joints, a payload program, a warm-up, the controller's
//! signals). Shared by `produce emulate` and `dataset --program`.

use anyhow::{Result, bail};
use clap::Args;
use jointwatch_kin::{FrameSpec, LinkMasses, Payload};
use jointwatch_rig::emulator::{ArmSpec, CellSpec, MechanicsSpec, RegistrationCreep, Warmup};
use jointwatch_util::numbers::Numbers;

#[derive(Debug, Clone, Args)]
#[command(next_help_heading = "The emulated cell")]
pub struct CellArgs {
    /// The arm's DH table is off the nominal one: every a and d by up to MM, every twist and
    /// zero offset by up to DEG (uniform, seeded by --arm-seed).
    #[arg(long, value_name = "MM,DEG", conflicts_with = "true_arm")]
    dh_error: Option<Numbers<2>>,
    /// Seed of the --dh-error draws.
    #[arg(long, default_value_t = 1)]
    arm_seed: u64,
    /// The arm the emulator really moves, as a model file (e.g. from `kin import-ur-calibration`).
    #[arg(long, value_name = "MODEL")]
    true_arm: Option<String>,
    /// Camera-to-base misregistration in the base frame: translation mm, rotation vector deg.
    #[arg(
        long,
        value_name = "X,Y,Z,RX,RY,RZ",
        allow_hyphen_values = true,
        conflicts_with = "camera_yaw_error_deg"
    )]
    camera_error: Option<FrameSpec>,
    /// The camera is turned by this much about the base's vertical axis against eq. 14 (deg).
    /// Looks exactly like a joint-1 offset until the cell is commissioned with it.
    #[arg(long)]
    camera_yaw_error_deg: Option<f64>,
    /// The marker body sits this far from where the producer believes it (body frame):
    /// translation mm, rotation vector deg.
    #[arg(long, value_name = "X,Y,Z,RX,RY,RZ", allow_hyphen_values = true)]
    tool_error: Option<FrameSpec>,
    /// The pose shows the arm this long before the joints' instant, ms (negative: the joints
    /// lag the pose).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    stream_delay_ms: f64,
    /// Share of camera frames lost before they reach the producer (0..0.9).
    #[arg(long, default_value_t = 0.0)]
    drop_rate: f64,
    /// Time-stamp jitter, 1 sigma, ms.
    #[arg(long, default_value_t = 0.0)]
    jitter_ms: f64,
    /// Stamp the pose at its own instant and the joints at theirs (recorded in a
    /// `joints_t_s` column), instead of one arrival time for both.
    #[arg(long)]
    stamp_apart: bool,
    /// The camera's registration creeps from --camera-error by this much over the run (base
    /// frame: translation mm, rotation vector deg), along --creep-time-constant-s.
    #[arg(long, value_name = "X,Y,Z,RX,RY,RZ", allow_hyphen_values = true)]
    camera_creep: Option<FrameSpec>,
    /// The marker body's registration creeps from --tool-error by this much (body frame).
    #[arg(long, value_name = "X,Y,Z,RX,RY,RZ", allow_hyphen_values = true)]
    tool_creep: Option<FrameSpec>,
    /// Time constant of the creep, s.
    #[arg(long, default_value_t = 7200.0)]
    creep_time_constant_s: f64,
    #[command(flatten)]
    mechanics: MechanicsArgs,
}

/// The arm as a real cobot is: it bends under its load and grows as it warms, and its
/// controller reports torques, temperatures and payload.
#[derive(Debug, Clone, Args)]
#[command(next_help_heading = "The emulated arm's mechanics")]
pub struct MechanicsArgs {
    /// Each joint's stiffness, Nm/rad (0: rigid): it yields by its gravity torque over this
    /// (e.g. 0,3e5,3e5,7e4,7e4,7e4).
    #[arg(long, value_name = "K1,..,K6")]
    joint_stiffness: Option<Numbers<6>>,
    /// The links' masses and centres of mass as a TOML file (`mass_kg = [6 numbers]`,
    /// `com_mm = [[x, y, z], ...]`, link i in the frame after joint i); default the UR10's
    /// published figures.
    #[arg(long, value_name = "FILE")]
    link_masses: Option<std::path::PathBuf>,
    /// Payloads the arm carries in turn, one per move of the program: KG[@X,Y,Z] (centre of
    /// gravity in the flange frame, mm) separated by '/', e.g. 0/5@0,0,60 for a
    /// pick-and-place that alternates empty and 5 kg.
    #[arg(long, value_name = "KG[@X,Y,Z]/...", value_delimiter = '/')]
    payload_cycle: Vec<Payload>,
    /// The links warm by K kelvin from a cold start, along 1 - exp(-t / TAU) (TAU in s,
    /// default 1200: 95% within the first hour).
    #[arg(long, value_name = "K[,TAU_S]")]
    warmup: Option<String>,
    /// Growth of every link length per kelvin (aluminium: 23e-6).
    #[arg(long, default_value_t = jointwatch_rig::emulator::mechanics::ALUMINIUM_GROWTH_PER_K)]
    link_growth_per_k: f64,
    /// The emulated controller reports joint torques, temperatures and payload even on a
    /// rigid, cold, unloaded arm (any of the settings above implies it).
    #[arg(long)]
    controller_signals: bool,
    /// Noise of the reported torques (1 sigma), Nm.
    #[arg(long, default_value_t = 0.5)]
    torque_noise_nm: f64,
}

impl MechanicsArgs {
    /// The mechanics these flags describe (checked with the cell).
    pub fn spec(&self) -> Result<MechanicsSpec> {
        let mut m = MechanicsSpec {
            report_signals: self.controller_signals,
            torque_noise_nm: self.torque_noise_nm,
            ..MechanicsSpec::default()
        };
        if let Some(Numbers(k)) = self.joint_stiffness {
            m.stiffness_nm_per_rad = k;
        }
        if let Some(path) = &self.link_masses {
            let text = std::fs::read_to_string(path)
                .map_err(|e| anyhow::anyhow!("--link-masses {}: {e}", path.display()))?;
            m.links = toml::from_str::<LinkMasses>(&text)
                .map_err(|e| anyhow::anyhow!("--link-masses {}: {e}", path.display()))?;
        }
        if !self.payload_cycle.is_empty() {
            m.payload_cycle = self.payload_cycle.clone();
        }
        if let Some(s) = &self.warmup {
            let v = super::parse_list(s, "--warmup")?;
            let (rise_k, tau) = match v[..] {
                [k] => (k, Warmup::default().time_constant_s),
                [k, tau] => (k, tau),
                _ => bail!("--warmup takes K or K,TAU_S, got '{s}'"),
            };
            m.warmup = Warmup {
                rise_k,
                time_constant_s: tau,
                growth_per_k: self.link_growth_per_k,
                ..Warmup::default()
            };
        } else {
            m.warmup.growth_per_k = self.link_growth_per_k;
        }
        Ok(m)
    }
}

impl CellArgs {
    /// The cell these flags describe (checked).
    pub fn spec(&self) -> Result<CellSpec> {
        let arm = match (self.dh_error, &self.true_arm) {
            (Some(Numbers([mm, deg])), _) => ArmSpec::DhError {
                mm,
                deg,
                seed: self.arm_seed,
            },
            (None, Some(p)) => ArmSpec::Model(p.clone()),
            (None, None) => ArmSpec::Nominal,
        };
        let camera_error = match (self.camera_error, self.camera_yaw_error_deg) {
            (Some(f), _) => f,
            (None, Some(yaw)) => FrameSpec {
                xyz_mm: [0.0; 3],
                rotvec_deg: [0.0, 0.0, yaw],
            },
            (None, None) => FrameSpec::default(),
        };
        let tool_error = self.tool_error.unwrap_or_default();
        let spec = CellSpec {
            arm,
            camera_error,
            tool_error,
            stream_delay_ms: self.stream_delay_ms,
            drop_rate: self.drop_rate,
            jitter_ms: self.jitter_ms,
            stamp_apart: self.stamp_apart,
            mechanics: self.mechanics.spec()?,
            creep: RegistrationCreep {
                camera: self.camera_creep.unwrap_or_default(),
                tool: self.tool_creep.unwrap_or_default(),
                time_constant_s: self.creep_time_constant_s,
            },
        };
        spec.check()?;
        Ok(spec)
    }
}
