//! What every study command takes in and gives out: the residual model it compares with the
//! GLRT, the nominal cell, and its figures as JSON.

use std::sync::Arc;

use anyhow::{Context, Result, bail};
use jointwatch_detect::baseline::CommissionOptions;
use jointwatch_detect::engine::{DecisionConfig, InferenceModel};
use jointwatch_detect::registry::load_model;
use jointwatch_offline::study::Setup;
use jointwatch_rig::sensors::optitrack::OpticalNoise;

/// Writes a study's figures as JSON to `path` (`-` for stdout).
pub fn write_json(path: &std::path::Path, figures: &impl serde::Serialize) -> Result<()> {
    let text = serde_json::to_string_pretty(figures)? + "\n";
    if path.as_os_str() == "-" {
        print!("{text}");
    } else {
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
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
