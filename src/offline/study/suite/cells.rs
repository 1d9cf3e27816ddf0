//! The studies of whole cells: `mismatch` (cells that depart from the nominal model, each
//! commissioned first) and `shift` (a production shift on a compliant, loaded, warming arm).

use anyhow::{Context, Result, bail};

use super::{COMMISSION_S, ShiftOptions, SuiteSettings, setup};
use crate::study::report::{StudyResult, StudyRow, TargetCheck, per_8h};

/// On cells that depart from the nominal model, each commissioned first, the targets checked.
// Long (83 lines): runs the nine cells in order, then builds the study's rows, targets, cells
// section and description from their results; each part a few lines
pub fn mismatch(a: &SuiteSettings) -> Result<StudyResult> {
    use crate::study::mismatch::{MismatchSettings, SIZES, conditions, run_cell};
    let settings = MismatchSettings {
        runs: a.runs.unwrap_or(50),
        hours: a.healthy_hours.unwrap_or(8.0),
        commission_s: COMMISSION_S,
        seed: a.seed,
    };
    let base = setup(a.model.clone(), 1.0, a);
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
    let rows = cells
        .iter()
        .enumerate()
        .map(|(i, r)| StudyRow {
            label: r.condition.name.into(),
            x: i as f64,
            network: r.network,
            glrt: r.glrt,
            sequential: r.sequential,
            healthy: r.healthy,
            runs: Vec::new(),
        })
        .collect();
    let targets = cells
        .iter()
        .flat_map(|r| mismatch_targets(r, nominal))
        .collect();
    let commissioning = commissioning_table(&cells);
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
            a.model_spec
        ),
        x_name: "cell (index in the list below)".into(),
        rows,
        targets,
        sections: vec![cells_md, commissioning],
        figures: Vec::new(),
        seconds: 0.0,
    })
}

/// A mismatch cell's targets: 0.1 deg within 1 s, false events, latency against the nominal
/// cell's (`nominal`: its network's and GLRT's median, s), commissioning time.
fn mismatch_targets(
    r: &crate::study::mismatch::CellResult,
    nominal: (f64, f64),
) -> Vec<TargetCheck> {
    let name = r.condition.name;
    let k = &r.commissioned;
    let mut targets = Vec::new();
    targets.push(TargetCheck {
        target: format!("{name}: 0.1 deg raised on the right joint within 1 s in >= 99% of runs"),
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
    targets
}

/// The report's table of what each cell's commissioning found.
fn commissioning_table(cells: &[crate::study::mismatch::CellResult]) -> String {
    let mut commissioning = String::from(
        "## Commissioning\n\n| cell | fit time | stream delay found (true) | residual RMS before (x, y, z mm; deg) | after | directions identified |\n|---|---:|---:|---|---|---:|",
    );
    for r in cells {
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
    }
    commissioning
}

/// A production shift per cell, commissioned cold, with fault episodes through the shift.
pub fn shift(a: &ShiftOptions) -> Result<StudyResult> {
    use crate::study::shift::{ShiftSettings, cells, episodes, report, run_cell};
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
    let study = SuiteSettings {
        model: a.model.clone(),
        model_spec: a.model_spec.clone(),
        runs: None,
        healthy_hours: None,
        threads: 1,
        seed: a.seed,
        registration_only: false,
    };
    let base = setup(a.model.clone(), 1.0, &study);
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
    Ok(report::build(&results, &settings, &a.model_spec))
}
