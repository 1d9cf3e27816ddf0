//! The online-detection studies that sweep one setting (`jointwatch study magnitude`, `noise`,
//! `window`), the cells that depart from the nominal model (`mismatch`) and a production shift
//! (`shift`): each builds its rows and checks its targets into a [`StudyResult`](crate::study::report::StudyResult).

mod cells;
mod sweeps;

use std::sync::Arc;

use anyhow::{Result, bail};
use jointwatch_detect::baseline::CommissionOptions;
use jointwatch_detect::calib::Scope;
use jointwatch_detect::engine::{DecisionConfig, InferenceModel};
use jointwatch_detect::registry::load_model;
use jointwatch_rig::sensors::optitrack::OpticalNoise;

use super::report::{StudyRow, TargetCheck, per_8h};
use super::{HealthyResult, Setup, fault_runs, healthy, stats};

pub use cells::{mismatch, shift};
pub use sweeps::{magnitude, noise, window};

/// Seconds of healthy running each study cell is commissioned from.
pub(crate) const COMMISSION_S: f64 = 120.0;

/// What a sweep or the mismatch study is asked for; `None` takes the study's own default.
#[derive(Clone)]
pub struct SuiteSettings {
    /// The residual-window model, and the name it was asked for by (the report says it).
    pub model: Arc<InferenceModel>,
    pub model_spec: String,
    /// Runs per joint and setting.
    pub runs: Option<usize>,
    /// Hours of healthy running per setting.
    pub healthy_hours: Option<f64>,
    pub threads: usize,
    pub seed: u64,
    /// Commission as before the arm's calibration: registration and noise only.
    pub registration_only: bool,
}

/// What `jointwatch study shift` is asked for.
#[derive(Clone)]
pub struct ShiftOptions {
    pub model: Arc<InferenceModel>,
    pub model_spec: String,
    pub hours: f64,
    pub episodes: usize,
    /// Only these cells (all when empty).
    pub cells: Vec<String>,
    pub threads: usize,
    pub seed: u64,
}

/// The residual-window model `spec` names (a studies' comparison needs its joints).
pub fn residual_model(spec: &str) -> Result<Arc<InferenceModel>> {
    let m = load_model(spec)?;
    if !m.features().needs_joints() {
        bail!(
            "studies compare the network with the GLRT on residuals: {spec} is not a residual-window model"
        );
    }
    Ok(Arc::new(m))
}

/// The nominal cell at the default noise, nothing commissioned yet.
pub fn plain_setup(model: Arc<InferenceModel>, threads: usize) -> Setup {
    Setup {
        model,
        decision: DecisionConfig::default(),
        optical: OpticalNoise::default(),
        rate_hz: 250.0,
        baseline: None,
        threads,
        cell: Default::default(),
        commission: CommissionOptions::default(),
    }
}

/// The nominal cell with its optical noise scaled by `scale`.
pub(crate) fn setup(model: Arc<InferenceModel>, scale: f64, a: &SuiteSettings) -> Setup {
    let d = OpticalNoise::default();
    Setup {
        model,
        decision: DecisionConfig::default(),
        optical: OpticalNoise {
            along_mm: d.along_mm * scale,
            across_mm: d.across_mm * scale,
            rot_deg: d.rot_deg * scale,
        },
        rate_hz: 250.0,
        baseline: None,
        threads: a.threads,
        cell: Default::default(),
        commission: if a.registration_only {
            CommissionOptions {
                scope: Scope::Registration,
                delay: false,
                compliance: false,
            }
        } else {
            CommissionOptions::default()
        },
    }
}

/// One row of a sweep: its fault runs and, for `hours` > 0, its healthy running.
pub(crate) fn row(
    label: String,
    x: f64,
    setup: &Setup,
    sizes: &[f64],
    runs: usize,
    hours: f64,
    seed: u64,
) -> StudyRow {
    eprintln!(
        "  {label}: {} fault runs, {hours} h healthy",
        sizes.len() * 6 * runs
    );
    let r = fault_runs(setup, sizes, runs, seed);
    let h = (hours > 0.0).then(|| healthy(setup, hours, seed));
    StudyRow {
        label,
        x,
        network: stats(&r, true, 1.0),
        glrt: stats(&r, false, 1.0),
        sequential: super::sequential_stats(&r, 1.0),
        healthy: h,
        runs: r,
    }
}

/// The healthy-running target: at most one false event per 8 h, over at least 2 h.
pub(crate) fn healthy_target(healthy: &HealthyResult) -> TargetCheck {
    TargetCheck {
        target: format!(
            "healthy: at most 1 false event per 8 h (measured over {:.1} h)",
            healthy.hours
        ),
        network: format!(
            "{:.2} per 8 h ({} events)",
            per_8h(healthy.network_false, healthy.hours),
            healthy.network_false
        ),
        glrt: format!(
            "{:.2} per 8 h ({} events)",
            per_8h(healthy.glrt_false, healthy.hours),
            healthy.glrt_false
        ),
        met: per_8h(healthy.network_false, healthy.hours) <= 1.0 && healthy.hours >= 2.0,
    }
}
