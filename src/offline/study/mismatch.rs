//! `study mismatch`: cells that depart from the nominal model as real ones do (an arm off its
//! DH table, a misregistered camera and tool, anisotropic noise, a pose stream that lags or
//! leads the joints, lost frames and jittered stamps, and all of them at once). Each cell is
//! commissioned on its own healthy recording first; then the same fault runs and healthy
//! running as `study magnitude`, the network (not retrained) beside the GLRT.

use serde::Serialize;

use super::{HealthyResult, Setup, commission, fault_runs, healthy, stats};
use jointwatch_kin::FrameSpec;
use jointwatch_rig::emulator::{ArmSpec, CellSpec};
use jointwatch_rig::sensors::optitrack::OpticalNoise;

/// One cell of a study.
#[derive(Debug, Clone, Serialize)]
pub struct Condition {
    /// Short name (`dh-large`).
    pub name: &'static str,
    /// What it is.
    pub description: &'static str,
    /// The optical noise.
    pub optical: OpticalNoise,
    /// How the cell departs from the nominal one.
    pub cell: CellSpec,
}

/// The misregistration of the studies' misregistered cells: 2 mm and 0.3 deg of camera error,
/// a 1 mm tool offset.
pub fn misregistration() -> (FrameSpec, FrameSpec) {
    (
        FrameSpec {
            xyz_mm: [1.2, -1.6, 0.0],
            rotvec_deg: [0.1, -0.15, 0.23],
        },
        FrameSpec {
            xyz_mm: [0.6, 0.8, 0.0],
            rotvec_deg: [0.0; 3],
        },
    )
}

/// The studies' isotropic optical noise: 0.2 mm, 0.05 deg.
pub(crate) const ISOTROPIC: OpticalNoise = OpticalNoise {
    along_mm: 0.2,
    across_mm: 0.2,
    rot_deg: 0.05,
};

/// The studies' anisotropic optical noise: 0.6 mm along the line of sight, 0.12 mm across.
pub(crate) const ANISOTROPIC: OpticalNoise = OpticalNoise {
    along_mm: 0.6,
    across_mm: 0.12,
    rot_deg: 0.05,
};

/// The study's cells, nominal first.
// Long (92 lines): a table of the nine study cells written as data
pub fn conditions() -> Vec<Condition> {
    let (iso, aniso) = (ISOTROPIC, ANISOTROPIC);
    let (camera, tool) = misregistration();
    let cell = |f: &dyn Fn(&mut CellSpec)| {
        let mut c = CellSpec::default();
        f(&mut c);
        c
    };
    vec![
        Condition {
            name: "nominal",
            description: "matches the nominal model; 0.2 mm / 0.05 deg noise",
            optical: iso,
            cell: CellSpec::default(),
        },
        Condition {
            name: "misregistered",
            description: "camera misregistered by 0.3 deg and 2 mm, tool offset 1 mm",
            optical: iso,
            cell: cell(&|c| {
                c.camera_error = camera;
                c.tool_error = tool;
            }),
        },
        Condition {
            name: "anisotropic",
            description: "anisotropic optical noise: 0.6 mm along the line of sight, 0.12 across",
            optical: aniso,
            cell: CellSpec::default(),
        },
        Condition {
            name: "dh-small",
            description: "the arm's DH table off nominal by up to 0.3 mm and 0.03 deg per parameter",
            optical: iso,
            cell: cell(&|c| {
                c.arm = ArmSpec::DhError {
                    mm: 0.3,
                    deg: 0.03,
                    seed: 31,
                }
            }),
        },
        Condition {
            name: "delay",
            description: "pose stream 6 ms behind the joint stream",
            optical: iso,
            cell: cell(&|c| c.stream_delay_ms = 6.0),
        },
        Condition {
            name: "joints-lag",
            description: "joint stream 4 ms behind the pose stream (the decision waits for the joints)",
            optical: iso,
            cell: cell(&|c| c.stream_delay_ms = -4.0),
        },
        Condition {
            name: "drops-jitter",
            description: "5% of samples dropped, 0.3 ms time-stamp jitter",
            optical: iso,
            cell: cell(&|c| {
                c.drop_rate = 0.05;
                c.jitter_ms = 0.3;
            }),
        },
        Condition {
            name: "dh-large",
            description: "the arm's DH table off nominal by up to 2 mm and 0.1 deg per parameter",
            optical: iso,
            cell: cell(&|c| {
                c.arm = ArmSpec::DhError {
                    mm: 2.0,
                    deg: 0.1,
                    seed: 32,
                }
            }),
        },
        Condition {
            name: "combined",
            description: "0.3 mm / 0.03 deg of DH error, the misregistration, anisotropic noise and a 4 ms delay together",
            optical: aniso,
            cell: cell(&|c| {
                c.arm = ArmSpec::DhError {
                    mm: 0.3,
                    deg: 0.03,
                    seed: 33,
                };
                c.camera_error = camera;
                c.tool_error = tool;
                c.stream_delay_ms = 4.0;
            }),
        },
    ]
}

/// What commissioning found on one cell.
#[derive(Debug, Clone, Serialize)]
pub struct Commissioned {
    /// Wall time of the fit, s (the recording's emulation not included).
    pub seconds: f64,
    /// The delay the cell has, ms.
    pub true_delay_ms: f64,
    /// The delay found, and its standard error.
    pub delay_ms: f64,
    /// Standard error of the delay.
    pub delay_se_ms: Option<f64>,
    /// Residual RMS against the nominal model (mm, deg).
    pub rms_before: [f64; 6],
    /// After commissioning.
    pub rms_after: [f64; 6],
    /// Directions identified and the most any recording identifies.
    pub rank: (usize, usize),
}

/// One cell's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct CellResult {
    pub condition: Condition,
    /// Its commissioning.
    pub commissioned: Commissioned,
    /// Figures over all runs (0.1 and 0.5 deg pooled).
    pub network: super::Stats,
    /// The reference.
    pub glrt: super::Stats,
    /// Only the 0.1 deg runs.
    pub network_small: super::Stats,
    /// Only the 0.1 deg runs, reference.
    pub glrt_small: super::Stats,
    /// The sequential test over all runs.
    pub sequential: Option<super::Stats>,
    /// Healthy running.
    pub healthy: Option<HealthyResult>,
}

/// How many runs and hours.
#[derive(Debug, Clone, Copy)]
pub struct MismatchSettings {
    /// Runs per joint and size.
    pub runs: usize,
    /// Hours of healthy running per cell.
    pub hours: f64,
    /// Seconds of healthy recording each cell is commissioned from.
    pub commission_s: f64,
    pub seed: u64,
}

/// Offsets of the fault runs, deg.
pub const SIZES: [f64; 2] = [0.1, 0.5];

/// Runs one cell.
pub fn run_cell(
    base: &Setup,
    condition: Condition,
    s: MismatchSettings,
    index: u64,
) -> Result<CellResult, jointwatch_detect::baseline::BaselineError> {
    let mut setup = base.clone();
    setup.optical = condition.optical;
    setup.cell = condition.cell.clone();
    let started = std::time::Instant::now();
    let b = commission(&setup, s.commission_s, s.seed + index)?;
    let seconds = started.elapsed().as_secs_f64();
    let commissioned = Commissioned {
        seconds,
        true_delay_ms: condition.cell.stream_delay_ms,
        delay_ms: b.stream_delay_ms,
        delay_se_ms: b.stream_delay_se_ms,
        rms_before: b.rms_before,
        rms_after: b.rms_after,
        rank: (b.calibration.rank, b.calibration.structural_rank),
    };
    setup.baseline = Some(b);
    let runs = fault_runs(&setup, &SIZES, s.runs, s.seed + 100 * index);
    let small: Vec<super::FaultRun> = runs.iter().filter(|r| r.deg.abs() < 0.2).copied().collect();
    let h = (s.hours > 0.0).then(|| healthy(&setup, s.hours, s.seed + 100 * index));
    Ok(CellResult {
        network: stats(&runs, true, 1.0),
        glrt: stats(&runs, false, 1.0),
        network_small: stats(&small, true, 1.0),
        glrt_small: stats(&small, false, 1.0),
        sequential: super::sequential_stats(&runs, 1.0),
        healthy: h,
        commissioned,
        condition,
    })
}
