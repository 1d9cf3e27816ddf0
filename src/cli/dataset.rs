//! `jointwatch dataset`: writes the paper's fault database as a feed CSV.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;
use jointwatch::dataset::{DatasetSpec, MeasurementErrors};
use jointwatch::traj::Interp;

#[derive(Debug, Args)]
pub struct DatasetArgs {
    /// Sampling frequency f in Hz (the paper: 50, 250, 1250).
    #[arg(long)]
    freq: f64,
    /// Size of the injected joint offset in degrees (the paper: 0.1, 0.5, 1).
    #[arg(long)]
    fault_deg: f64,
    /// Motion time T in seconds.
    #[arg(long, default_value_t = 4.0)]
    duration: f64,
    /// Time scaling of the joint-space move.
    #[arg(long, value_enum, default_value_t = Interp::Quintic)]
    interp: Interp,
    /// Kinematic model (joint convention of the trajectory and the q columns).
    #[arg(long, default_value = "ur10-paper")]
    model: String,
    /// Zero-mean Gaussian noise on each position axis, mm (1 sigma).
    #[arg(long, default_value_t = 0.0)]
    pos_noise_mm: f64,
    /// Zero-mean Gaussian noise on each orientation axis, deg (1 sigma).
    #[arg(long, default_value_t = 0.0)]
    rot_noise_deg: f64,
    /// Constant error on the third attitude angle (the paper's gamma, yaw_deg column), deg.
    #[arg(long, default_value_t = 0.0)]
    gamma_error_deg: f64,
    /// Random error N(MEAN, SD) on all six pose numbers (mm, deg), e.g. 0.5,0.1.
    #[arg(long, value_name = "MEAN,SD")]
    random_error: Option<String>,
    /// Seed of the noise generator; recorded in the file.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output file (`-` for stdout).
    #[arg(short, long)]
    output: PathBuf,
}

fn parse_pair(s: &str) -> Result<(f64, f64)> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        bail!("--random-error takes MEAN,SD (two numbers), got '{s}'");
    }
    let num = |p: &str| {
        p.parse::<f64>()
            .with_context(|| format!("--random-error: '{p}' is not a number"))
    };
    Ok((num(parts[0])?, num(parts[1])?))
}

pub fn run(a: DatasetArgs) -> Result<ExitCode> {
    let spec = DatasetSpec {
        freq_hz: a.freq,
        fault_deg: a.fault_deg,
        duration_s: a.duration,
        interp: a.interp,
        model: a.model,
        errors: MeasurementErrors {
            pos_noise_mm: a.pos_noise_mm,
            rot_noise_deg: a.rot_noise_deg,
            gamma_error_deg: a.gamma_error_deg,
            random_error: a.random_error.as_deref().map(parse_pair).transpose()?,
        },
        seed: a.seed,
    };
    let bytes = spec.to_feed_bytes()?;
    if a.output.as_os_str() == "-" {
        use std::io::Write;
        std::io::stdout().lock().write_all(&bytes)?;
    } else {
        std::fs::write(&a.output, &bytes)
            .with_context(|| format!("cannot write {}", a.output.display()))?;
        eprintln!(
            "wrote {} ({} rows: 7 classes x {} samples at {} Hz, fault {} deg, seed {})",
            a.output.display(),
            7 * spec.samples_per_class(),
            spec.samples_per_class(),
            spec.freq_hz,
            spec.fault_deg,
            spec.seed
        );
    }
    Ok(ExitCode::SUCCESS)
}
