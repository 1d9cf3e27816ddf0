//! `jointwatch dataset`: writes a labelled fault database as a feed CSV: the paper's noise-free
//! simulation (Table III) by default, or, with `--program`, a recording of the emulated rig.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;

use jointwatch_kin::traj::Interp;
use jointwatch_offline::dataset::{DatasetSpec, MeasurementErrors};
use jointwatch_offline::emulated_dataset::{EmulatedDatasetSpec, ProgramSpec};
use jointwatch_rig::emulator::OrientationSource;
use jointwatch_rig::sensors::imu::ImuNoise;
use jointwatch_rig::sensors::optitrack::OpticalNoise;
use jointwatch_util::numbers::Numbers;

#[derive(Debug, Args)]
pub struct DatasetArgs {
    /// Sampling frequency f in Hz (the paper: 50, 250, 1250; the emulated camera: 120 or 250).
    #[arg(long)]
    freq: f64,
    /// Size of the injected joint offset in degrees (the paper: 0.1, 0.5, 1). With --program a
    /// list is allowed (0.1,0.5,1): one run per size and class, signs alternating.
    #[arg(long, value_delimiter = ',', required = true)]
    fault_deg: Vec<f64>,
    /// With --program: the offset appears at a random time in MIN,MAX s of each faulty run
    /// (default: from the start).
    #[arg(long, value_name = "MIN,MAX")]
    onset: Option<Numbers<2>>,
    /// Length of each class in seconds (default: 4, the paper's T; 8 with --program).
    #[arg(long)]
    duration: Option<f64>,
    /// Record the emulated rig running this program instead of the paper's simulation:
    /// `paper` (back and forth), `random` (point-to-point, own program per class) or a
    /// waypoint CSV (q1_deg..q6_deg,duration_s).
    #[arg(long, value_name = "paper|random|FILE")]
    program: Option<String>,
    /// Time scaling of the paper's move (paper simulation only).
    #[arg(long, value_parser = super::named::<Interp>(), default_value = "quintic")]
    interp: Interp,
    /// Kinematic model (joint convention of the q columns). Default: ur10-paper for the paper's
    /// simulation, ur10 with --program.
    #[arg(long)]
    model: Option<String>,
    /// Zero-mean Gaussian noise on each position axis, mm (paper simulation).
    #[arg(long, default_value_t = 0.0)]
    pos_noise_mm: f64,
    /// Zero-mean Gaussian noise on each orientation axis, deg (paper simulation).
    #[arg(long, default_value_t = 0.0)]
    rot_noise_deg: f64,
    /// Constant error on the third attitude angle (the paper's gamma, yaw_deg column), deg.
    #[arg(long, default_value_t = 0.0)]
    gamma_error_deg: f64,
    /// Random error N(MEAN, SD) on all six pose numbers (mm, deg), e.g. 0.5,0.1.
    #[arg(long, value_name = "MEAN,SD")]
    random_error: Option<Numbers<2>>,
    /// Optical position noise along,across the line of sight, mm (emulated rig; default 0.5,0.12).
    #[arg(long, value_name = "ALONG,ACROSS")]
    optical_noise_mm: Option<Numbers<2>>,
    /// Optical orientation noise, deg (emulated rig; default 0.05).
    #[arg(long)]
    optical_rot_deg: Option<f64>,
    /// Orientation source of the emulated rig.
    #[arg(long, value_parser = super::named::<OrientationSource>(), default_value = "optical")]
    orientation: OrientationSource,
    #[command(flatten)]
    cell: super::cell::CellArgs,
    /// Seed of the noise generator; recorded in the file.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output file (`-` for stdout).
    #[arg(short, long)]
    output: PathBuf,
}

pub fn run(a: DatasetArgs) -> Result<ExitCode> {
    let (bytes, rows, what) = match &a.program {
        None => paper_simulation(&a)?,
        Some(p) => emulated(&a, p)?,
    };
    if a.output.as_os_str() == "-" {
        use std::io::Write;
        std::io::stdout().lock().write_all(&bytes)?;
    } else {
        jointwatch_util::output::write(&a.output, &bytes)
            .with_context(|| format!("cannot write {}", a.output.display()))?;
        eprintln!(
            "wrote {} (about {rows} rows, 7 classes, from {what}, {} Hz, fault {} deg, seed {})",
            a.output.display(),
            a.freq,
            a.fault_deg
                .iter()
                .map(f64::to_string)
                .collect::<Vec<_>>()
                .join(","),
            a.seed
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The paper's simulation (Table III): its bytes, rows and what made them.
fn paper_simulation(a: &DatasetArgs) -> Result<(Vec<u8>, usize, String)> {
    if a.fault_deg.len() != 1 || a.onset.is_some() {
        bail!(
            "the paper's simulation takes one --fault-deg and no --onset; lists and onsets are for --program"
        );
    }
    if !a.cell.spec()?.is_nominal() {
        bail!(
            "the cell flags (--dh-error, --camera-error, --stream-delay-ms, ...) describe the emulated rig: use them with --program"
        );
    }
    if a.optical_noise_mm.is_some() || a.optical_rot_deg.is_some() {
        bail!(
            "--optical-noise-mm and --optical-rot-deg describe the emulated rig: use them with --program"
        );
    }
    let spec = DatasetSpec {
        freq_hz: a.freq,
        fault_deg: a.fault_deg[0],
        duration_s: a.duration.unwrap_or(4.0),
        interp: a.interp,
        model: a.model.clone().unwrap_or_else(|| "ur10-paper".into()),
        errors: MeasurementErrors {
            pos_noise_mm: a.pos_noise_mm,
            rot_noise_deg: a.rot_noise_deg,
            gamma_error_deg: a.gamma_error_deg,
            random_error: a.random_error.map(|Numbers([m, sd])| (m, sd)),
        },
        seed: a.seed,
    };
    let n = 7 * spec.samples_per_class();
    Ok((
        spec.to_feed_bytes()?,
        n,
        "the paper's simulation".to_string(),
    ))
}

/// The emulated rig running program `p`: its bytes, rows and what made them.
fn emulated(a: &DatasetArgs, p: &str) -> Result<(Vec<u8>, usize, String)> {
    if a.pos_noise_mm != 0.0
        || a.rot_noise_deg != 0.0
        || a.gamma_error_deg != 0.0
        || a.random_error.is_some()
    {
        bail!(
            "--pos-noise-mm, --rot-noise-deg, --gamma-error-deg and --random-error belong to the paper's simulation; the emulated rig has --optical-noise-mm and --optical-rot-deg"
        );
    }
    let mut optical = OpticalNoise::default();
    if let Some(Numbers([along, across])) = a.optical_noise_mm {
        (optical.along_mm, optical.across_mm) = (along, across);
    }
    if let Some(r) = a.optical_rot_deg {
        optical.rot_deg = r;
    }
    if [optical.along_mm, optical.across_mm, optical.rot_deg]
        .iter()
        .any(|v| !(v.is_finite() && *v >= 0.0))
    {
        bail!("optical noise must be finite and >= 0");
    }
    let spec = EmulatedDatasetSpec {
        program: ProgramSpec::parse(p),
        model: a.model.clone().unwrap_or_else(|| "ur10".into()),
        rate_hz: a.freq,
        duration_s: a.duration.unwrap_or(8.0),
        fault_deg: a.fault_deg.clone(),
        onset_s: a.onset.map(|Numbers([lo, hi])| (lo, hi)),
        optical,
        imu: ImuNoise::default(),
        orientation: a.orientation,
        cell: a.cell.spec()?,
        seed: a.seed,
    };
    let bytes = spec.to_feed_bytes()?;
    let n = bytes.iter().filter(|&&b| b == b'\n').count();
    Ok((bytes, n, format!("the emulated rig running program '{p}'")))
}
