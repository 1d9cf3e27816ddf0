//! `jointwatch commission`: learns a cell's healthy baseline from a healthy recording.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::Args;
use jointwatch::baseline::Baseline;
use jointwatch::kin::RobotModel;

use super::load_feed;

#[derive(Debug, Args)]
pub struct CommissionArgs {
    /// A recording of the cell in a healthy state (feed CSV with q1_deg..q6_deg), ideally a
    /// program that moves every joint.
    file: PathBuf,
    /// Kinematic model of the arm (default: the feed's `# model:` line, else ur10).
    #[arg(long)]
    model: Option<String>,
    /// Stop at the first bad row instead of skipping it.
    #[arg(long)]
    strict: bool,
    /// Where to write the baseline JSON.
    #[arg(short, long)]
    output: PathBuf,
}

pub fn run(a: CommissionArgs) -> Result<ExitCode> {
    let loaded = load_feed(&a.file, a.strict)?;
    if !loaded.feed.has_joints {
        bail!(
            "{} has no q1_deg..q6_deg columns: commissioning compares the pose with the model at the reported joints",
            a.file.display()
        );
    }
    let name = a
        .model
        .clone()
        .or_else(|| loaded.feed.meta.model().map(str::to_string))
        .unwrap_or_else(|| "ur10".into());
    let model = RobotModel::resolve(&name)?;
    let b = Baseline::commission(
        &loaded.feed.rows,
        &model,
        &a.file.display().to_string(),
        &loaded.sha256,
    )?;
    b.save(&a.output)?;
    let v = |x: &[f64; 3]| format!("({:+.4}, {:+.4}, {:+.4})", x[0], x[1], x[2]);
    eprintln!(
        "commissioned {} from {} healthy samples of {} (model {})",
        a.output.display(),
        b.samples,
        a.file.display(),
        name
    );
    eprintln!(
        "  base correction: translation {} mm, rotation vector {} deg",
        v(&b.base_correction.xyz_mm),
        v(&b.base_correction.rotvec_deg)
    );
    eprintln!(
        "  tool correction: translation {} mm, rotation vector {} deg",
        v(&b.tool_correction.xyz_mm),
        v(&b.tool_correction.rotvec_deg)
    );
    let rms = |r: &[f64; 6]| {
        format!(
            "{:.3} {:.3} {:.3} mm, {:.4} {:.4} {:.4} deg",
            r[0], r[1], r[2], r[3], r[4], r[5]
        )
    };
    eprintln!("  residual RMS before: {}", rms(&b.rms_before));
    eprintln!("  residual RMS after:  {}", rms(&b.rms_after));
    let sd: [f64; 6] = std::array::from_fn(|i| b.noise.covariance[i][i].sqrt());
    eprintln!("  noise (1 sigma):     {}", rms(&sd));
    Ok(ExitCode::SUCCESS)
}
