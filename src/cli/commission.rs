//! `jointwatch commission`: learns a cell's healthy baseline from a healthy recording: the
//! arm's own kinematics and its joints' compliances, the camera and tool registration, the
//! stream delay and the noise.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use jointwatch_detect::baseline::{Baseline, CommissionOptions};
use jointwatch_detect::calib::Scope;
use jointwatch_detect::commission::{self, MIN_CROSS_S};
use jointwatch_detect::residual::sequential::{ALWAYS_ON_DEG, smallest_tuned_deg};
use jointwatch_kin::RobotModel;

use super::load_feed;

#[derive(Debug, Args)]
pub struct CommissionArgs {
    /// A recording of the cell in a healthy state (feed CSV with q1_deg..q6_deg), at least 20 s
    /// (120 s recommended) of a program that moves every joint.
    file: PathBuf,
    /// The model to start from (default: the feed's `# model:` line, else ur10): a built-in
    /// name or a model file, e.g. the controller's factory calibration from
    /// `jointwatch kin import-ur-calibration`.
    #[arg(long)]
    model: Option<String>,
    /// Hold the arm's kinematics as the starting model has them; fit only the camera and tool
    /// registration and the stream delay (to check a given calibration against the cell).
    #[arg(long)]
    registration_only: bool,
    /// Take the pose and joint streams as simultaneous instead of estimating their delay.
    #[arg(long)]
    no_delay: bool,
    /// Take the arm as rigid: fit no joint compliance (by default each joint's turn under the
    /// load it carries is fitted where the recording varies that load: the controller's
    /// torques where the recording has them, else UR's published link masses with the
    /// payload the controller is set to).
    #[arg(long)]
    rigid: bool,
    #[command(flatten)]
    rows: super::RowArgs,
    /// Where to write the baseline JSON.
    #[arg(short, long)]
    output: PathBuf,
    /// Also write the commissioned arm as a model file (TOML).
    #[arg(long)]
    model_out: Option<PathBuf>,
    /// Print the baseline's report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

pub fn run(a: CommissionArgs) -> Result<ExitCode> {
    let started = Instant::now();
    let loaded = load_feed(&a.file, &a.rows)?;
    let feed_model = loaded
        .feed
        .meta
        .model()
        .unwrap_or(jointwatch_feed::DEFAULT_MODEL)
        .to_string();
    let rows_to_ur = RobotModel::resolve(&feed_model)
        .and_then(|m| m.to_ur())
        .with_context(|| format!("feed {} declares '# model: {feed_model}'", a.file.display()))?;
    let name = a.model.clone().unwrap_or(feed_model);
    let start = RobotModel::resolve(&name)?;
    eprintln!(
        "commissioning from {} ({} rows, starting model {name})...",
        a.file.display(),
        loaded.feed.rows.len()
    );
    let opts = CommissionOptions {
        scope: if a.registration_only {
            Scope::Registration
        } else {
            Scope::Full
        },
        delay: !a.no_delay,
        compliance: !a.rigid,
    };
    let b = commission::commission(
        &loaded.feed.rows,
        &rows_to_ur,
        &start,
        opts,
        &a.file.display().to_string(),
        &loaded.sha256,
    )
    .with_context(|| format!("cannot commission from {}", a.file.display()))?;
    b.save(&a.output)
        .with_context(|| format!("cannot write {}", a.output.display()))?;
    if let Some(p) = &a.model_out {
        std::fs::write(p, b.model.to_toml())
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    let seconds = started.elapsed().as_secs_f64();
    if a.json {
        println!("{}", serde_json::to_string(&b)?);
    }
    report(&b, &a, &name, seconds);
    Ok(ExitCode::SUCCESS)
}

fn report(b: &Baseline, a: &CommissionArgs, name: &str, seconds: f64) {
    let c = &b.calibration;
    eprintln!(
        "commissioned {} from {} healthy samples of {} (start {name}, {} fit, {:.1} s)",
        a.output.display(),
        b.samples,
        a.file.display(),
        c.scope,
        seconds
    );
    match b.stream_delay_se_ms {
        Some(se) => eprintln!(
            "  stream delay: the pose shows the arm {:+.3} ms (+-{se:.3}) before its joint stamp",
            b.stream_delay_ms
        ),
        None if a.no_delay => eprintln!("  stream delay: not estimated (--no-delay)"),
        None => eprintln!(
            "  stream delay: {:+.3} ms, not identified",
            b.stream_delay_ms
        ),
    }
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
    match &b.wander {
        Some(w) => eprintln!(
            "  wander: a joint's 2-s offset fit, where the calibration was not fitted, is off by at most {} deg; the sequential test tunes statistics from {} deg",
            w.largest_text(" "),
            smallest_tuned_deg(w.smallest_size_deg())
        ),
        None => eprintln!(
            "  wander: not measured (a recording of at least {MIN_CROSS_S} s whose halves each calibrate is needed); the sequential test tunes statistics from {ALWAYS_ON_DEG} deg"
        ),
    }
    eprintln!(
        "  identified {} of the {} parameter directions any recording can; the model's own error stays under {:.3} noise sigmas in the recorded joint ranges",
        c.rank, c.structural_rank, c.worst_prediction_sd
    );
    if !c.unidentifiable.is_empty() {
        eprintln!("  held together (no recording tells them apart; each group acts as one):");
        for g in &c.unidentifiable {
            eprintln!("    {}", g.join(" ~ "));
        }
    }
    compliance_report(b);
    let mut strongest: Vec<_> = c
        .estimates
        .iter()
        .filter_map(|e| e.standard_error.map(|se| (e, se)))
        .filter(|(e, _)| e.name != "delay_ms" && !e.name.contains("compliance"))
        .collect();
    strongest.sort_by(|x, y| (y.0.value / y.1).abs().total_cmp(&(x.0.value / x.1).abs()));
    eprintln!("  largest departures from the starting model (value +- standard error):");
    for (e, se) in strongest.iter().take(8) {
        eprintln!("    {:<18} {:+.4} +- {:.4}", e.name, e.value, se);
    }
}

/// The joints' compliances: each as a stiffness with its standard error, and those the
/// recording did not excite.
fn compliance_report(b: &Baseline) {
    let c = &b.calibration;
    if c.compliance_load == "rigid" || c.compliance_load.is_empty() {
        eprintln!("  joints taken as rigid");
        return;
    }
    eprintln!(
        "  joint compliance (loads from the {}; stiffness = 1 / compliance):",
        if c.compliance_load == "torques" {
            "controller's torques"
        } else {
            "gravity model: UR's published link masses and the controller's payload"
        }
    );
    for e in c.estimates.iter().filter(|e| e.name.contains("compliance")) {
        let rad_per_nm = e.value.to_radians() * 1e-3;
        let stiffness = if rad_per_nm > 0.0 {
            format!("{:.3e} Nm/rad", 1.0 / rad_per_nm)
        } else {
            "none (not above zero)".into()
        };
        match e.standard_error {
            Some(se) => eprintln!(
                "    {:<34} {:+.4} +- {:.4} deg/kNm, stiffness {stiffness}",
                e.name, e.value, se
            ),
            None => eprintln!("    {:<34} {:+.4} deg/kNm, not identified", e.name, e.value),
        }
    }
    for u in &c.unexcited_compliance {
        eprintln!(
            "    joint{}: not excited (its load varied by {:.1} Nm, under {} Nm): held rigid",
            u.joint,
            u.load_range_nm,
            jointwatch_detect::calib::fit::MIN_LOAD_RANGE_NM
        );
    }
}
