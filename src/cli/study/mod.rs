//! `jointwatch study magnitude|noise|window`: detection on trajectories never used in training,
//! the network beside the reference GLRT, against offset size, noise level and window length.

mod drift;
mod inputs;
mod limit;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use inputs::{residual_model, write_json};
use jointwatch_detect::baseline::CommissionOptions;
use jointwatch_detect::calib::Scope;
use jointwatch_detect::engine::{DecisionConfig, InferenceModel};
use jointwatch_nn::{TrainOptions, TrainerKind};
use jointwatch_offline::emulated_dataset::{EmulatedDatasetSpec, ProgramSpec};
use jointwatch_offline::study::report::{StudyResult, StudyRow, TargetCheck, per_8h};
use jointwatch_offline::study::{Setup, commission, fault_runs, healthy, stats};
use jointwatch_offline::train::FitConfig;
use jointwatch_offline::train::residual::{ResidualSettings, fit_residual_model};
use jointwatch_rig::emulator::OrientationSource;
use jointwatch_rig::sensors::imu::ImuNoise;
use jointwatch_rig::sensors::optitrack::OpticalNoise;

/// Seconds of healthy running each study cell is commissioned from.
const COMMISSION_S: f64 = 120.0;

#[derive(Debug, Subcommand)]
pub enum StudyCommand {
    /// Against the offset size (0.1, 0.2, 0.5, 1 deg) at the emulator's default noise, with the
    /// issue's targets checked and long healthy running.
    Magnitude(StudyArgs),
    /// Against the noise level (0.5, 1, 2, 4 x the default optical noise); the cell is
    /// commissioned at each level.
    Noise(StudyArgs),
    /// Against the window length (10, 25, 50, 100 samples); a network is trained for each.
    Window(StudyArgs),
    /// On cells that depart from the nominal model (DH error, misregistration, anisotropic
    /// noise, stream delay, drops and jitter, all together), each commissioned first, with the
    /// targets checked.
    Mismatch(StudyArgs),
    /// A production shift on a real arm (compliant joints, a pick-and-place payload, a
    /// warm-up from cold, each alone and together), commissioned cold, with fault episodes
    /// that come and go through the shift, the targets checked per cell.
    Shift(ShiftArgs),
    /// A joint zero that creeps (0.02 deg over a minute, 0.05 over 10, 0.1 over 30) on a
    /// commissioned cell: when each joint's health estimate reports the drift, at what true
    /// offset, and whether a fault is raised.
    Drift(drift::DriftArgs),
    /// How close each detector comes to what the samples allow: per run the oracle's delay
    /// (the CUSUM that knows the joint and the size) beside each detector's, offsets of
    /// 0.01-0.25 deg, two joints at once and slow ramps, on the nominal cell and the cells of
    /// `study mismatch` and `study shift`, each commissioned; the targets checked per cell.
    Limit(limit::LimitArgs),
}

#[derive(Debug, Args)]
pub struct ShiftArgs {
    /// Hours of each cell's shift.
    #[arg(long, default_value_t = 8.0)]
    hours: f64,
    /// Fault episodes in each shift (at least 45 s apart).
    #[arg(long, default_value_t = 48)]
    episodes: usize,
    /// Only these cells, comma-separated (default: all): rigid, compliance, payload, warm-up,
    /// stiffer, softer, stiffer-factory, softer-combined, softer-creep.
    #[arg(long, value_delimiter = ',')]
    cells: Vec<String>,
    /// Model (a residual-window model).
    #[arg(long, default_value = jointwatch_detect::registry::DEFAULT_MODEL)]
    model: String,
    /// Worker threads (one cell each).
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Seed of the program, the episodes and the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    report: ReportArgs,
}

/// Where a study's report goes.
#[derive(Debug, Args, Default)]
pub struct ReportArgs {
    /// Directory for the Markdown report and SVG figures.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the figures as JSON to this file (`-` for stdout).
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct StudyArgs {
    /// Model for the magnitude and noise studies (a residual-window model).
    #[arg(long, default_value = jointwatch_detect::registry::DEFAULT_MODEL)]
    model: String,
    /// Runs per joint and setting (default: 100 for magnitude, 50 for mismatch, 20 otherwise).
    #[arg(long)]
    runs: Option<usize>,
    /// Hours of healthy running per setting (default: 8 for magnitude and mismatch, 0.5
    /// otherwise).
    #[arg(long)]
    healthy_hours: Option<f64>,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Seed of the study's runs (programs, onsets, noise).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    report: ReportArgs,
    /// Commission each cell as before the arm's calibration: base and tool registration and
    /// the noise only, no kinematics, no stream delay (to see what the calibration buys).
    #[arg(long)]
    registration_only: bool,
}

pub fn run(c: StudyCommand) -> Result<ExitCode> {
    let started = Instant::now();
    match &c {
        StudyCommand::Drift(a) => return drift::run(a),
        StudyCommand::Limit(a) => return limit::run(a),
        _ => {}
    }
    let (mut result, report) = match c {
        StudyCommand::Magnitude(a) => (magnitude(&a)?, a.report),
        StudyCommand::Noise(a) => (noise(&a)?, a.report),
        StudyCommand::Window(a) => (window(&a)?, a.report),
        StudyCommand::Mismatch(a) => (mismatch(&a)?, a.report),
        StudyCommand::Shift(a) => (shift(&a)?, a.report),
        StudyCommand::Drift(_) | StudyCommand::Limit(_) => unreachable!("run above"),
    };
    result.seconds = started.elapsed().as_secs_f64();
    println!(
        "{:<14} {:<10} {:>6} {:>8} {:>10} {:>10} {:>8} {:>8} {:>14}",
        result.x_name.split(' ').next().unwrap_or("x"),
        "detector",
        "runs",
        "right%",
        "median_ms",
        "p90_ms",
        "wrong%",
        "first%",
        "false/8h"
    );
    for row in &result.rows {
        for (name, s, fa) in [
            (
                "network",
                &row.network,
                row.healthy.map(|h| per_8h(h.network_false, h.hours)),
            ),
            (
                "glrt",
                &row.glrt,
                row.healthy.map(|h| per_8h(h.glrt_false, h.hours)),
            ),
        ]
        .into_iter()
        .chain(row.sequential.as_ref().map(|s| {
            (
                "sequential",
                s,
                row.healthy
                    .and_then(|h| h.sequential_false.map(|c| per_8h(c, h.hours))),
            )
        })) {
            println!(
                "{:<14} {:<10} {:>6} {:>8.2} {:>10.0} {:>10.0} {:>8.2} {:>8.2} {:>14}",
                row.label,
                name,
                s.runs,
                100.0 * s.right,
                1e3 * s.median_latency_s,
                1e3 * s.p90_latency_s,
                100.0 * s.wrong_raise_runs,
                100.0 * s.wrong_first_runs,
                fa.map_or("-".into(), |v| format!("{v:.2}"))
            );
        }
    }
    for row in &result.rows {
        if let Some(s) = &row.sequential {
            let healthy = row
                .healthy
                .and_then(|h| h.sequential_suspects.map(|c| (c, h.hours)))
                .map_or(String::new(), |(c, h)| {
                    format!("; {c} suspect events in {h:.1} h of healthy running")
                });
            println!(
                "{:<14} sequential: suspect before the raise in {:.2}% of runs, first event {:.0} ms after onset (median){healthy}",
                row.label,
                100.0 * s.suspected_first_runs,
                1e3 * s.median_first_event_s
            );
        }
    }
    for t in &result.targets {
        println!(
            "target {}: network {}, glrt {} -> {}",
            t.target,
            t.network,
            t.glrt,
            if t.met { "met" } else { "NOT MET" }
        );
    }
    eprintln!("done in {:.0} s", result.seconds);
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    if let Some(dir) = &report.out {
        jointwatch_offline::study::report::write(dir, &result, &command)?;
        eprintln!("report: {}", dir.join("report.md").display());
    }
    if let Some(j) = &report.json {
        write_json(j, &result)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn setup(model: Arc<InferenceModel>, scale: f64, a: &StudyArgs) -> Setup {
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

fn row(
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
        sequential: jointwatch_offline::study::sequential_stats(&r, 1.0),
        healthy: h,
        runs: r,
    }
}

/// The healthy-running target: at most one false event per 8 h, over at least 2 h.
fn healthy_target(healthy: &jointwatch_offline::study::HealthyResult) -> TargetCheck {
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

fn magnitude(a: &StudyArgs) -> Result<StudyResult> {
    let runs = a.runs.unwrap_or(100);
    let hours = a.healthy_hours.unwrap_or(8.0);
    let mut s = setup(residual_model(&a.model)?, 1.0, a);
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
            a.model
        ),
        x_name: "offset (deg)".into(),
        rows,
        targets,
        sections: Vec::new(),
        figures: Vec::new(),
        seconds: 0.0,
    })
}

fn noise(a: &StudyArgs) -> Result<StudyResult> {
    let runs = a.runs.unwrap_or(20);
    let hours = a.healthy_hours.unwrap_or(0.5);
    let model = residual_model(&a.model)?;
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
            a.model
        ),
        x_name: "noise scale".into(),
        rows,
        targets: Vec::new(),
        sections: Vec::new(),
        figures: Vec::new(),
        seconds: 0.0,
    })
}

fn window(a: &StudyArgs) -> Result<StudyResult> {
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

fn mismatch(a: &StudyArgs) -> Result<StudyResult> {
    use jointwatch_offline::study::mismatch::{MismatchSettings, SIZES, conditions, run_cell};
    let settings = MismatchSettings {
        runs: a.runs.unwrap_or(50),
        hours: a.healthy_hours.unwrap_or(8.0),
        commission_s: COMMISSION_S,
        seed: a.seed,
    };
    let base = setup(residual_model(&a.model)?, 1.0, a);
    let mut cells = Vec::new();
    for (i, c) in conditions().into_iter().enumerate() {
        eprintln!(
            "  {}: {}; commissioning on {} s, then {} fault runs and {} h healthy",
            c.name,
            c.description,
            COMMISSION_S,
            SIZES.len() * 6 * settings.runs,
            settings.hours
        );
        let name = c.name;
        let r = run_cell(&base, c, settings, i as u64)
            .with_context(|| format!("commissioning cell '{name}'"))?;
        let k = &r.commissioned;
        eprintln!(
            "    commissioned in {:.2} s: delay {:+.3} ms (true {:+.1}), residual RMS y {:.3} -> {:.3} mm",
            k.seconds, k.delay_ms, k.true_delay_ms, k.rms_before[1], k.rms_after[1]
        );
        cells.push(r);
    }
    let nominal = (
        cells[0].network.median_latency_s,
        cells[0].glrt.median_latency_s,
    );
    let mut rows = Vec::new();
    let mut targets = Vec::new();
    let mut commissioning = String::from(
        "## Commissioning\n\n| cell | fit time | stream delay found (true) | residual RMS before (x, y, z mm; deg) | after | directions identified |\n|---|---:|---:|---|---|---:|",
    );
    for (i, r) in cells.iter().enumerate() {
        let name = r.condition.name;
        let k = &r.commissioned;
        let rms = |v: &[f64; 6]| {
            format!(
                "{:.3}, {:.3}, {:.3}; {:.4}",
                v[0],
                v[1],
                v[2],
                (v[3] * v[3] + v[4] * v[4] + v[5] * v[5]).sqrt()
            )
        };
        commissioning.push_str(&format!(
            "\n| {name} | {:.2} s | {:+.3} ms +- {:.3} ({:+.1}) | {} | {} | {} of {} |",
            k.seconds,
            k.delay_ms,
            k.delay_se_ms.unwrap_or(f64::NAN),
            k.true_delay_ms,
            rms(&k.rms_before),
            rms(&k.rms_after),
            k.rank.0,
            k.rank.1
        ));
        targets.push(TargetCheck {
            target: format!(
                "{name}: 0.1 deg raised on the right joint within 1 s in >= 99% of runs"
            ),
            network: format!("{:.2}%", 100.0 * r.network_small.right),
            glrt: format!("{:.2}%", 100.0 * r.glrt_small.right),
            met: r.network_small.right >= 0.99,
        });
        // With --healthy-hours 0 there is no false-event figure to check.
        if let Some(h) = r.healthy {
            targets.push(TargetCheck {
                target: format!(
                    "{name}: at most 1 false event per 8 h ({:.1} h measured)",
                    h.hours
                ),
                network: format!(
                    "{:.2} ({} events)",
                    per_8h(h.network_false, h.hours),
                    h.network_false
                ),
                glrt: format!(
                    "{:.2} ({} events)",
                    per_8h(h.glrt_false, h.hours),
                    h.glrt_false
                ),
                met: per_8h(h.network_false, h.hours) <= 1.0,
            });
        }
        targets.push(TargetCheck {
            target: format!("{name}: median latency within 1.2x of the nominal cell's"),
            network: format!(
                "{:.0} ms, {:.2}x",
                1e3 * r.network.median_latency_s,
                r.network.median_latency_s / nominal.0
            ),
            glrt: format!(
                "{:.0} ms, {:.2}x",
                1e3 * r.glrt.median_latency_s,
                r.glrt.median_latency_s / nominal.1
            ),
            met: r.network.median_latency_s <= 1.2 * nominal.0,
        });
        targets.push(TargetCheck {
            target: format!("{name}: commissioning of a {COMMISSION_S} s recording in under 10 s"),
            network: format!("{:.2} s", k.seconds),
            glrt: "(the same baseline)".into(),
            met: k.seconds < 10.0,
        });
        rows.push(jointwatch_offline::study::report::StudyRow {
            label: name.into(),
            x: i as f64,
            network: r.network,
            glrt: r.glrt,
            sequential: r.sequential,
            healthy: r.healthy,
            runs: Vec::new(),
        });
    }
    let mut cells_md = String::from("## Cells\n");
    for (i, r) in cells.iter().enumerate() {
        cells_md.push_str(&format!(
            "\n{i}. `{}`: {} (optical noise {} mm along / {} mm across the line of sight, {} deg).",
            r.condition.name,
            r.condition.description,
            r.condition.optical.along_mm,
            r.condition.optical.across_mm,
            r.condition.optical.rot_deg
        ));
    }
    Ok(StudyResult {
        kind: "mismatch".into(),
        description: format!(
            "Each cell is commissioned on {COMMISSION_S} s of its own healthy running (a random program; fitted: {}), then runs random programs never used in training with offsets of 0.1 and 0.5 deg (pooled in the table; the targets check 0.1 deg alone) starting 1-2 s into the run, {} runs per joint and size, and {} h of healthy running. The network is the shipped one ({}), not retrained per cell; both detectors see the same samples through the daemon's engine. Latencies count from the offset's true onset to the decision, so a camera that lags adds its delay.",
            if a.registration_only {
                "base and tool registration and the noise only, as before the arm's calibration (--registration-only)"
            } else {
                "the arm's DH deltas, base and tool registration, the stream delay, the compliance of each joint its arm's weight loads enough (the gravity model's loads: these rigid cells report no torques; it comes out near zero) and the noise"
            },
            settings.runs,
            settings.hours,
            a.model
        ),
        x_name: "cell (index in the list below)".into(),
        rows,
        targets,
        sections: vec![cells_md, commissioning],
        figures: Vec::new(),
        seconds: 0.0,
    })
}

fn shift(a: &ShiftArgs) -> Result<StudyResult> {
    use jointwatch_offline::study::shift::{ShiftSettings, cells, episodes, report, run_cell};
    let settings = ShiftSettings {
        hours: a.hours,
        episodes: a.episodes,
        commission_s: COMMISSION_S,
        seed: a.seed,
    };
    // Checked before any cell runs: a shift too short for its episodes is a usage error.
    episodes(&settings)?;
    let mut chosen = cells();
    if !a.cells.is_empty() {
        let known: Vec<&str> = chosen.iter().map(|c| c.name).collect();
        if let Some(bad) = a.cells.iter().find(|n| !known.contains(&n.as_str())) {
            bail!("unknown cell '{bad}': the cells are {}", known.join(", "));
        }
        chosen.retain(|c| a.cells.iter().any(|n| n == c.name));
    }
    let study = StudyArgs {
        model: a.model.clone(),
        runs: None,
        healthy_hours: None,
        threads: 1,
        seed: a.seed,
        report: ReportArgs::default(),
        registration_only: false,
    };
    let base = setup(residual_model(&a.model)?, 1.0, &study);
    eprintln!(
        "  {} cells, {} h each with {} episodes, {} at a time",
        chosen.len(),
        a.hours,
        a.episodes,
        a.threads
    );
    let results = jointwatch_util::parallel::run_indexed(a.threads, chosen.len(), |i| {
        let c = chosen[i].clone();
        let name = c.name;
        let r = run_cell(&base, c, settings);
        match &r {
            Ok(r) => eprintln!(
                "    {name}: commissioned in {:.2} s, shift emulated in {:.0} s: {} false events (network), {} (GLRT)",
                r.commissioned.seconds, r.seconds, r.network.false_events, r.glrt.false_events
            ),
            Err(e) => eprintln!("    {name}: {e}"),
        }
        r
    });
    let results = results.into_iter().collect::<Result<Vec<_>, _>>()?;
    Ok(report::build(&results, &settings, &a.model))
}
