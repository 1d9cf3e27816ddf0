//! What a commissioning found, as the text `jointwatch commission` prints: the stream delay,
//! the residuals before and after, the noise and the calibration's wander, what was identified
//! and what held together, the joints' compliances, and the largest departures from the
//! starting model.

use std::fmt::Write;

use crate::baseline::Baseline;
use crate::commission::MIN_CROSS_S;
use crate::residual::sequential::{ALWAYS_ON_DEG, smallest_tuned_deg};

/// The report's lines after its header; `no_delay`: the delay was not asked for.
pub fn report(b: &Baseline, no_delay: bool) -> String {
    let mut out = String::new();
    let out = &mut out;
    let c = &b.calibration;
    let _ = match b.stream_delay_se_ms {
        Some(se) => writeln!(
            out,
            "  stream delay: the pose shows the arm {:+.3} ms (+-{se:.3}) before its joint stamp",
            b.stream_delay_ms
        ),
        None if no_delay => writeln!(out, "  stream delay: not estimated (--no-delay)"),
        None => writeln!(
            out,
            "  stream delay: {:+.3} ms, not identified",
            b.stream_delay_ms
        ),
    };
    let rms = |r: &[f64; 6]| {
        format!(
            "{:.3} {:.3} {:.3} mm, {:.4} {:.4} {:.4} deg",
            r[0], r[1], r[2], r[3], r[4], r[5]
        )
    };
    let _ = writeln!(out, "  residual RMS before: {}", rms(&b.rms_before));
    let _ = writeln!(out, "  residual RMS after:  {}", rms(&b.rms_after));
    let sd: [f64; 6] = std::array::from_fn(|i| b.noise.covariance[i][i].sqrt());
    let _ = writeln!(out, "  noise (1 sigma):     {}", rms(&sd));
    let _ = match &b.wander {
        Some(w) => writeln!(
            out,
            "  wander: a joint's 2-s offset fit, where the calibration was not fitted, is off by at most {} deg; the sequential test tunes statistics from {} deg",
            w.largest_text(" "),
            smallest_tuned_deg(w.smallest_size_deg())
        ),
        None => writeln!(
            out,
            "  wander: not measured (a recording of at least {MIN_CROSS_S} s whose halves each calibrate is needed); the sequential test tunes statistics from {ALWAYS_ON_DEG} deg"
        ),
    };
    let _ = writeln!(
        out,
        "  identified {} of the {} parameter directions any recording can; the model's own error stays under {:.3} noise sigmas in the recorded joint ranges",
        c.rank, c.structural_rank, c.worst_prediction_sd
    );
    if !c.unidentifiable.is_empty() {
        let _ = writeln!(
            out,
            "  held together (no recording tells them apart; each group acts as one):"
        );
        for g in &c.unidentifiable {
            let _ = writeln!(out, "    {}", g.join(" ~ "));
        }
    }
    compliance_report(b, out);
    let mut strongest: Vec<_> = c
        .estimates
        .iter()
        .filter_map(|e| e.standard_error.map(|se| (e, se)))
        .filter(|(e, _)| e.name != "delay_ms" && !e.name.contains("compliance"))
        .collect();
    strongest.sort_by(|x, y| (y.0.value / y.1).abs().total_cmp(&(x.0.value / x.1).abs()));
    let _ = writeln!(
        out,
        "  largest departures from the starting model (value +- standard error):"
    );
    for (e, se) in strongest.iter().take(8) {
        let _ = writeln!(out, "    {:<18} {:+.4} +- {:.4}", e.name, e.value, se);
    }
    std::mem::take(out)
}

/// The joints' compliances: each as a stiffness with its standard error, and those the
/// recording did not excite.
fn compliance_report(b: &Baseline, out: &mut String) {
    let c = &b.calibration;
    if c.compliance_load == "rigid" || c.compliance_load.is_empty() {
        let _ = writeln!(out, "  joints taken as rigid");
        return;
    }
    let _ = writeln!(
        out,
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
        let _ = match e.standard_error {
            Some(se) => writeln!(
                out,
                "    {:<34} {:+.4} +- {:.4} deg/kNm, stiffness {stiffness}",
                e.name, e.value, se
            ),
            None => writeln!(
                out,
                "    {:<34} {:+.4} deg/kNm, not identified",
                e.name, e.value
            ),
        };
    }
    for u in &c.unexcited_compliance {
        let _ = writeln!(
            out,
            "    joint{}: not excited (its load varied by {:.1} Nm, under {} Nm): held rigid",
            u.joint,
            u.load_range_nm,
            crate::calib::fit::MIN_LOAD_RANGE_NM
        );
    }
}
