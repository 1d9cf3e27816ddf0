//! The sweeps: one setting varied over four values (offset size, noise level, window length),
//! the nominal cell commissioned at each.

use std::sync::Arc;

use anyhow::Result;
use jointwatch_detect::engine::{DecisionConfig, InferenceModel};
use jointwatch_nn::{TrainOptions, TrainerKind};
use jointwatch_rig::emulator::OrientationSource;
use jointwatch_rig::sensors::imu::ImuNoise;
use jointwatch_rig::sensors::optitrack::OpticalNoise;

use super::{COMMISSION_S, SuiteSettings, healthy_target, row, setup};
use crate::emulated_dataset::{EmulatedDatasetSpec, ProgramSpec};
use crate::study::commission;
use crate::study::report::{StudyResult, TargetCheck};
use crate::train::FitConfig;
use crate::train::residual::{ResidualSettings, fit_residual_model};

/// Against the offset size (0.1, 0.2, 0.5, 1 deg) at the default noise, the targets checked.
// Long (98 lines): the sweep's rows, then its target checks written as data, then the result
// with its description text; each target is a few lines
pub fn magnitude(a: &SuiteSettings) -> Result<StudyResult> {
    let runs = a.runs.unwrap_or(100);
    let hours = a.healthy_hours.unwrap_or(8.0);
    let mut s = setup(a.model.clone(), 1.0, a);
    s.baseline = Some(commission(&s, COMMISSION_S, a.seed)?);
    let mut rows = Vec::new();
    for (i, deg) in [0.1, 0.2, 0.5, 1.0].into_iter().enumerate() {
        // Healthy running does not depend on the offset size: measured once, with the first row.
        let h = if i == 0 { hours } else { 0.0 };
        rows.push(row(
            format!("{deg} deg"),
            deg,
            &s,
            &[deg],
            runs,
            h,
            a.seed + i as u64,
        ));
    }
    let mut targets = Vec::new();
    for r in rows.iter().filter(|r| r.x >= 0.5) {
        targets.push(TargetCheck {
            target: format!("{}: right joint raised in >= 99.5% of runs", r.label),
            network: format!("{:.2}%", 100.0 * r.network.right),
            glrt: format!("{:.2}%", 100.0 * r.glrt.right),
            met: r.network.right >= 0.995,
        });
        targets.push(TargetCheck {
            target: format!("{}: median latency after onset <= 100 ms", r.label),
            network: format!("{:.0} ms", 1e3 * r.network.median_latency_s),
            glrt: format!("{:.0} ms", 1e3 * r.glrt.median_latency_s),
            met: r.network.median_latency_s <= 0.1,
        });
    }
    if let Some(r) = rows.iter().find(|r| r.x == 0.1) {
        targets.push(TargetCheck {
            target: "0.1 deg: right joint raised within 1 s in >= 99% of runs".into(),
            network: format!("{:.2}%", 100.0 * r.network.right),
            glrt: format!("{:.2}%", 100.0 * r.glrt.right),
            met: r.network.right >= 0.99,
        });
        targets.push(TargetCheck {
            target: "0.1 deg: offset estimated within 0.02 deg (refined estimate, share of runs)"
                .into(),
            network: format!(
                "{:.2}% (largest error {:.4} deg)",
                100.0 * r.network.refined_within_002,
                r.network.max_refined_error_deg
            ),
            glrt: format!(
                "{:.2}% (largest error {:.4} deg)",
                100.0 * r.glrt.refined_within_002,
                r.glrt.max_refined_error_deg
            ),
            met: r.network.refined_within_002 >= 0.99,
        });
    }
    // `--healthy-hours 0`: no healthy running, no target on it.
    if let Some(healthy) = rows[0].healthy {
        targets.push(healthy_target(&healthy));
    }
    for r in &rows {
        let lat = r.network.median_latency_s / r.glrt.median_latency_s - 1.0;
        let acc = r.glrt.right - r.network.right;
        targets.push(TargetCheck {
            target: format!(
                "{}: network within 10% of the reference (accuracy and median latency)",
                r.label
            ),
            network: format!(
                "{:.2}% / {:.0} ms",
                100.0 * r.network.right,
                1e3 * r.network.median_latency_s
            ),
            glrt: format!(
                "{:.2}% / {:.0} ms",
                100.0 * r.glrt.right,
                1e3 * r.glrt.median_latency_s
            ),
            met: lat <= 0.10 && acc <= 0.10 * r.glrt.right,
        });
    }
    Ok(StudyResult {
        kind: "magnitude".into(),
        description: format!(
            "Each run: the emulated rig (default noise: optical 0.5 mm along / 0.12 mm across the line of sight, 0.05 deg; 250 Hz) runs a random point-to-point program whose seed no training set uses; the offset appears at a random time 1-2 s into the run (signs alternate) and the run goes on 1.5 s. The cell was commissioned (arm, registration, delay, noise) on {COMMISSION_S} s of healthy running first. Both detectors see the same samples through the daemon's engine, with the same debounce (raise after {} decisions, clear after {}). Model: {}. {runs} runs per joint and size; healthy running: {hours} h of ten-minute runs.",
            DecisionConfig::default().raise_after,
            DecisionConfig::default().clear_after,
            a.model_spec
        ),
        x_name: "offset (deg)".into(),
        rows,
        targets,
        sections: Vec::new(),
        figures: Vec::new(),
        seconds: 0.0,
    })
}

/// Against the optical noise (0.5, 1, 2, 4 x the default), commissioned at each level.
pub fn noise(a: &SuiteSettings) -> Result<StudyResult> {
    let runs = a.runs.unwrap_or(20);
    let hours = a.healthy_hours.unwrap_or(0.5);
    let model = a.model.clone();
    let mut rows = Vec::new();
    for (i, scale) in [0.5, 1.0, 2.0, 4.0].into_iter().enumerate() {
        let mut s = setup(model.clone(), scale, a);
        s.baseline = Some(commission(&s, COMMISSION_S, a.seed + i as u64)?);
        rows.push(row(
            format!("x{scale}"),
            scale,
            &s,
            &[0.1, 0.5],
            runs,
            hours,
            a.seed + i as u64,
        ));
    }
    Ok(StudyResult {
        kind: "noise".into(),
        description: format!(
            "The optical noise scaled by 0.5, 1, 2 and 4 (x1 = 0.5 mm along / 0.12 mm across the line of sight, 0.05 deg); at each level the cell is commissioned on {COMMISSION_S} s of healthy running, so both detectors know the noise. Offsets of 0.1 and 0.5 deg (pooled), {runs} runs per joint and size, random programs never used in training, onset 1-2 s into the run. Model: {}; it was trained at x1 only.",
            a.model_spec
        ),
        x_name: "noise scale".into(),
        rows,
        targets: Vec::new(),
        sections: Vec::new(),
        figures: Vec::new(),
        seconds: 0.0,
    })
}

/// Against the window length (10, 25, 50, 100 samples), a network trained for each.
pub fn window(a: &SuiteSettings) -> Result<StudyResult> {
    let runs = a.runs.unwrap_or(20);
    let hours = a.healthy_hours.unwrap_or(0.5);
    let sizes: Vec<f64> = [0.1, 0.2, 0.5, 1.0].repeat(9);
    let spec = EmulatedDatasetSpec {
        program: ProgramSpec::Random { speed_deg_s: 60.0 },
        model: "ur10".into(),
        rate_hz: 250.0,
        duration_s: 6.0,
        fault_deg: sizes,
        onset_s: Some((1.0, 3.0)),
        optical: OpticalNoise::default(),
        imu: ImuNoise::default(),
        orientation: OrientationSource::Optical,
        cell: Default::default(),
        seed: 11,
    };
    eprintln!("  generating the training database (as for the shipped model)");
    let rows_train = spec.generate()?;
    let mut rows = Vec::new();
    for w in [10usize, 25, 50, 100] {
        eprintln!("  training the {w}-sample network");
        let mut options = TrainOptions::new(TrainerKind::Lm);
        options.max_fail = 30;
        let cfg = FitConfig {
            name: format!("residual-w{w}"),
            hidden: 13,
            options,
            seed: 1,
            split_seed: 1,
            restarts: 1,
            good_enough_val_mse: 0.0,
        };
        let settings = ResidualSettings {
            window: w,
            ..Default::default()
        };
        let fitted = fit_residual_model(
            &rows_train,
            "study training database",
            "-",
            "ur10",
            &cfg,
            &settings,
            &mut |_| {},
        )?;
        let file = fitted.model;
        let model = Arc::new(InferenceModel::new(&file, [0; 32], &file.name)?);
        let mut s = setup(model, 1.0, a);
        s.baseline = Some(commission(&s, COMMISSION_S, a.seed)?);
        rows.push(row(
            format!("{w} samples"),
            w as f64,
            &s,
            &[0.1, 0.5],
            runs,
            hours,
            a.seed,
        ));
    }
    Ok(StudyResult {
        kind: "window".into(),
        description: format!(
            "For each window length a residual network is trained on the shipped model's training database (random programs, seed 11); the detectors are then run at the default noise on unseen random programs, offsets of 0.1 and 0.5 deg pooled, {runs} runs per joint and size, after commissioning. Shorter windows react sooner but see less evidence per decision."
        ),
        x_name: "window (samples)".into(),
        rows,
        targets: Vec::new(),
        sections: Vec::new(),
        figures: Vec::new(),
        seconds: 0.0,
    })
}
