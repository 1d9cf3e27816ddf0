//! The flags that make the emulated rig any real cell: the arm's own kinematics, camera and
//! tool misregistration, a stream delay, lost frames and time-stamp jitter. Shared by
//! `produce emulate` and `dataset --program`.

use anyhow::{Result, bail};
use clap::Args;
use jointwatch::kin::FrameSpec;
use jointwatch::rig::emulator::{ArmSpec, CellSpec};

#[derive(Debug, Clone, Args)]
#[command(next_help_heading = "The emulated cell")]
pub struct CellArgs {
    /// The arm's DH table is off the nominal one: every a and d by up to MM, every twist and
    /// zero offset by up to DEG (uniform, seeded by --arm-seed).
    #[arg(long, value_name = "MM,DEG", conflicts_with = "true_arm")]
    dh_error: Option<String>,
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
        conflicts_with = "camera_yaw_error_deg"
    )]
    camera_error: Option<String>,
    /// The camera is turned by this much about the base's vertical axis against eq. 14 (deg).
    /// Looks exactly like a joint-1 offset until the cell is commissioned with it.
    #[arg(long)]
    camera_yaw_error_deg: Option<f64>,
    /// The marker body sits this far from where the producer believes it (body frame):
    /// translation mm, rotation vector deg.
    #[arg(long, value_name = "X,Y,Z,RX,RY,RZ")]
    tool_error: Option<String>,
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
}

impl CellArgs {
    /// The cell these flags describe (checked).
    pub fn spec(&self) -> Result<CellSpec> {
        let arm = match (&self.dh_error, &self.true_arm) {
            (Some(s), _) => {
                let (mm, deg) = super::parse_pair(s, "--dh-error")?;
                ArmSpec::DhError {
                    mm,
                    deg,
                    seed: self.arm_seed,
                }
            }
            (None, Some(p)) => ArmSpec::Model(p.clone()),
            (None, None) => ArmSpec::Nominal,
        };
        let camera_error = match (&self.camera_error, self.camera_yaw_error_deg) {
            (Some(s), _) => frame(s, "--camera-error")?,
            (None, Some(yaw)) => FrameSpec {
                xyz_mm: [0.0; 3],
                rotvec_deg: [0.0, 0.0, yaw],
            },
            (None, None) => FrameSpec::default(),
        };
        let tool_error = match &self.tool_error {
            Some(s) => frame(s, "--tool-error")?,
            None => FrameSpec::default(),
        };
        let spec = CellSpec {
            arm,
            camera_error,
            tool_error,
            stream_delay_ms: self.stream_delay_ms,
            drop_rate: self.drop_rate,
            jitter_ms: self.jitter_ms,
            stamp_apart: self.stamp_apart,
        };
        spec.check()?;
        Ok(spec)
    }
}

/// Parses `X,Y,Z,RX,RY,RZ` (mm, deg).
fn frame(s: &str, flag: &str) -> Result<FrameSpec> {
    let v = super::parse_list(s, flag)?;
    if v.len() != 6 {
        bail!(
            "{flag} takes six numbers X,Y,Z,RX,RY,RZ (mm, deg), got {}",
            v.len()
        );
    }
    Ok(FrameSpec {
        xyz_mm: [v[0], v[1], v[2]],
        rotvec_deg: [v[3], v[4], v[5]],
    })
}
