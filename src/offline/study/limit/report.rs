//! The limit study's figures and report: per cell and offset size, the oracle's delay beside
//! each detector's; the smallest offset each raises on the right joint within 2 s in 99% of
//! runs; two joints at once; the ramps; the targets checked per cell.

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::{
    AFTER_S, CellLimit, DETECTOR_COUNT as D, DETECTORS, LimitSettings, PAIR_AFTER_S, PAIR_DEG,
    SIZES_DEG, SetDetectorRun, SetRun, StepRun,
};
use crate::plot;
use crate::study::report::per_8h;
use crate::study::{DetectorRun, FaultRun, Stats, quantile, stats_by};
use jointwatch_detect::residual::sequential::{ALWAYS_ON_DEG, smallest_tuned_deg};
use jointwatch_detect::residual::wander::WanderMeasure;

/// The detectors' names in the report, in `DETECTORS` order.
pub const NAMES: [&str; D] = ["network-sequential", "network", "GLRT", "sequential"];

/// The share of runs a size must be raised in within [`DEADLINE_S`] to count as raised.
pub(crate) const SHARE: f64 = 0.99;

/// The deadline of the smallest-offset figure, s.
pub(crate) const DEADLINE_S: f64 = 2.0;

/// One offset size on one cell.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SizeFigures {
    /// Offset, deg.
    pub deg: f64,
    pub runs: usize,
    /// The oracle's median delay, s (over the runs it crossed in).
    pub oracle_median_s: f64,
    /// Share of runs the oracle crossed within `DEADLINE_S`.
    pub oracle_within_2s: f64,
    /// Share of runs the oracle crossed within [`AFTER_S`].
    pub(crate) oracle_within_10s: f64,
    /// Each detector's figures, right joint within `DEADLINE_S`.
    pub within_2s: [Stats; D],
    /// Share of runs each detector raised the right joint within `AFTER_S`.
    pub within_10s: [f64; D],
    /// Raises before the onset (false alarms), per detector.
    pub early_raises: [u32; D],
    /// Drift events naming another joint after the onset, per detector.
    pub wrong_drifts: [u32; D],
    /// Each detector's median latency over the oracle's on the same runs (runs in which both
    /// crossed).
    pub over_oracle: [f64; D],
    /// Each detector's median, over the same runs, of its own delay over the oracle's, each
    /// at least one sample interval (the first sample after the onset is as soon as anyone
    /// can decide). Where the runs' delays fall in two groups (the oracle's for 0.1 deg: 0-9
    /// ms on joints 1-3, 20-40 ms on the wrist), the ratio of the medians compares the edges
    /// of the groups; this compares each run with itself.
    pub per_run_over_oracle: [f64; D],
}

/// Two joints at once on one cell, per detector.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SetFigures {
    pub runs: usize,
    /// Share of runs with every joint of the run named within 1 s and no other joint.
    pub all_within_1s: [f64; D],
    /// Share of runs in which another joint was named.
    pub other_joint: [f64; D],
    /// Share of runs with at least one of the joints named within 1 s.
    pub(crate) one_within_1s: [f64; D],
    /// Share of runs whose every joint's last reported offset is within 0.02 deg of its own.
    pub offsets_within_002: [f64; D],
    /// The median over the runs of the largest error of a joint's last reported offset, deg
    /// (a run with a joint never reported counts as infinite).
    pub(crate) median_offset_error_deg: [f64; D],
}

/// The ramps on one cell.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct RampFigures {
    /// Ramps of 0.05 deg over 10 min.
    pub runs: usize,
    /// Share of those reported as a drift on the right joint before 0.03 deg.
    pub drift_before_003: f64,
    /// Share raised as a fault on the right joint before 0.03 deg.
    pub fault_before_003: f64,
    /// Events on another joint, all ramps.
    pub wrong_events: u32,
}

/// One cell's figures.
#[derive(Debug, Clone, Serialize)]
pub struct CellFigures {
    /// Cell name.
    pub cell: &'static str,
    /// By offset size, [`SIZES_DEG`] order.
    pub sizes: Vec<SizeFigures>,
    /// The smallest size of [`SIZES_DEG`] raised on the right joint within `DEADLINE_S` in
    /// `SHARE` of runs, it and every larger one: the oracle's, then each detector's.
    pub smallest_deg: [Option<f64>; D + 1],
    /// Share of step runs whose first raise named the right joint, per detector.
    pub(crate) right_first: [f64; D],
    /// Two joints at once.
    pub pairs: Option<SetFigures>,
    /// Three joints at once.
    pub triples: Option<SetFigures>,
    /// The 0.05 deg / 10 min ramps.
    pub ramps: Option<RampFigures>,
    /// False events per 8 h of healthy running, per detector, where measured.
    pub false_per_8h: Option<[f64; D]>,
    /// The commissioned wander, where measured.
    pub wander: Option<WanderMeasure>,
}

fn share(n: usize, of: usize) -> f64 {
    n as f64 / of.max(1) as f64
}

fn as_fault_run(r: &StepRun, k: usize) -> FaultRun {
    FaultRun {
        joint: r.joint,
        deg: r.deg,
        onset_s: r.onset_s,
        network: r.detectors[k],
        glrt: DetectorRun::default(),
        sequential: None,
    }
}

fn size_figures(runs: &[&StepRun], deg: f64, interval_s: f64) -> SizeFigures {
    let oracle: Vec<f64> = runs.iter().filter_map(|r| r.oracle_s).collect();
    let per = |k: usize| -> Vec<FaultRun> { runs.iter().map(|r| as_fault_run(r, k)).collect() };
    let within_2s = std::array::from_fn(|k| stats_by(&per(k), |r| r.network, DEADLINE_S));
    let within_10s = std::array::from_fn(|k| {
        let n = runs
            .iter()
            .filter(|r| r.detectors[k].latency_s.is_some_and(|l| l <= AFTER_S))
            .count();
        share(n, runs.len())
    });
    let over_oracle = std::array::from_fn(|k| {
        let both: Vec<(f64, f64)> = runs
            .iter()
            .filter_map(|r| Some((r.detectors[k].latency_s?, r.oracle_s?)))
            .collect();
        let d: Vec<f64> = both.iter().map(|b| b.0).collect();
        let o: Vec<f64> = both.iter().map(|b| b.1).collect();
        quantile(&d, 0.5) / quantile(&o, 0.5)
    });
    let per_run_over_oracle = std::array::from_fn(|k| {
        let ratios: Vec<f64> = runs
            .iter()
            .filter_map(|r| Some((r.detectors[k].latency_s?, r.oracle_s?)))
            .map(|(d, o)| d.max(interval_s) / o.max(interval_s))
            .collect();
        quantile(&ratios, 0.5)
    });
    SizeFigures {
        deg,
        runs: runs.len(),
        oracle_median_s: quantile(&oracle, 0.5),
        oracle_within_2s: share(
            oracle.iter().filter(|o| **o <= DEADLINE_S).count(),
            runs.len(),
        ),
        oracle_within_10s: share(oracle.len(), runs.len()),
        wrong_drifts: std::array::from_fn(|k| {
            runs.iter().map(|r| r.detectors[k].wrong_drifts).sum()
        }),
        early_raises: std::array::from_fn(|k| {
            runs.iter().map(|r| r.detectors[k].early_raises).sum()
        }),
        within_2s,
        within_10s,
        over_oracle,
        per_run_over_oracle,
    }
}

/// The figures of runs with several joints off (`None` without runs).
fn set_figures(runs: &[SetRun]) -> Option<SetFigures> {
    let n = runs.len();
    let count = |k: usize, f: &dyn Fn(&SetRun, &SetDetectorRun) -> bool| {
        share(runs.iter().filter(|r| f(r, &r.detectors[k])).count(), n)
    };
    let error = |r: &SetRun, k: usize| r.detectors[k].offset_error_deg(&r.deg);
    (n > 0).then(|| SetFigures {
        runs: n,
        all_within_1s: std::array::from_fn(|k| {
            count(k, &|_, d| {
                d.other_joint == 0 && d.all_s.is_some_and(|t| t <= 1.0)
            })
        }),
        other_joint: std::array::from_fn(|k| count(k, &|_, d| d.other_joint > 0)),
        one_within_1s: std::array::from_fn(|k| {
            count(k, &|_, d| d.named_s.iter().flatten().any(|t| *t <= 1.0))
        }),
        offsets_within_002: std::array::from_fn(|k| {
            count(k, &|r, _| error(r, k).is_some_and(|e| e <= 0.02))
        }),
        median_offset_error_deg: std::array::from_fn(|k| {
            let e: Vec<f64> = runs
                .iter()
                .map(|r| error(r, k).unwrap_or(f64::INFINITY))
                .collect();
            quantile(&e, 0.5)
        }),
    })
}

/// The smallest size from which on every size's share passes [`SHARE`].
fn smallest(sizes: &[SizeFigures], share_of: impl Fn(&SizeFigures) -> f64) -> Option<f64> {
    let mut best = None;
    for s in sizes.iter().rev() {
        if share_of(s) < SHARE {
            break;
        }
        best = Some(s.deg);
    }
    best
}

/// A cell's figures from its runs.
pub fn figures(c: &CellLimit) -> CellFigures {
    let sizes: Vec<SizeFigures> = SIZES_DEG
        .iter()
        .map(|&deg| {
            let runs: Vec<&StepRun> = c
                .steps
                .iter()
                .filter(|r| (r.deg.abs() - deg).abs() < 1e-12)
                .collect();
            size_figures(&runs, deg, 1.0 / c.rate_hz)
        })
        .collect();
    let smallest_deg = std::array::from_fn(|k| match k {
        0 => smallest(&sizes, |s| s.oracle_within_2s),
        k => smallest(&sizes, |s| s.within_2s[k - 1].right),
    });
    let right_first = std::array::from_fn(|k| {
        let raised = c
            .steps
            .iter()
            .filter(|r| r.detectors[k].latency_s.is_some() || r.detectors[k].wrong_raises > 0);
        let (n, right) = raised.fold((0, 0), |(n, right), r| {
            (n + 1, right + usize::from(!r.detectors[k].wrong_first))
        });
        share(right, n)
    });
    let (pairs, triples) = (set_figures(&c.pairs), set_figures(&c.triples));
    let ramps = (!c.ramps.is_empty()).then(|| {
        let these: Vec<_> = c
            .ramps
            .iter()
            .filter(|r| r.deg.abs() == 0.05 && r.ramp_s == 600.0)
            .collect();
        let before = |t: Option<f64>| t.is_some_and(|t| t.abs() < 0.03);
        RampFigures {
            runs: these.len(),
            drift_before_003: share(
                these.iter().filter(|r| before(r.drift_true_deg)).count(),
                these.len(),
            ),
            fault_before_003: share(
                these.iter().filter(|r| before(r.raised_true_deg)).count(),
                these.len(),
            ),
            wrong_events: c
                .ramps
                .iter()
                .map(|r| r.wrong_drifts + r.wrong_raises)
                .sum(),
        }
    });
    let false_per_8h = c.healthy.map(|h| {
        [
            per_8h(h.network_sequential_false.unwrap_or(0), h.hours),
            per_8h(h.network_false, h.hours),
            per_8h(h.glrt_false, h.hours),
            per_8h(h.sequential_false.unwrap_or(0), h.hours),
        ]
    });
    CellFigures {
        cell: c.cell.name,
        sizes,
        smallest_deg,
        right_first,
        pairs,
        triples,
        ramps,
        false_per_8h,
        wander: c.wander,
    }
}

fn pct(v: f64) -> String {
    if v.is_finite() {
        format!("{:.1}%", 100.0 * v)
    } else {
        "-".into()
    }
}

fn ms(v: f64) -> String {
    if v.is_finite() {
        format!("{:.0} ms", 1e3 * v)
    } else {
        "-".into()
    }
}

fn deg(v: Option<f64>) -> String {
    v.map_or("none".into(), |d| format!("{d} deg"))
}

fn ratio(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2}x")
    } else {
        "-".into()
    }
}

/// The per-cell target table: the decision-maker (the network on the sequential statistics)
/// against the targets, with the window network, the GLRT and the sequential test
/// alone beside it.
fn targets(cells: &[CellFigures]) -> String {
    let mut s = String::from(
        "## Targets, per cell\n\nEach cell: the decision-maker's figure (network-sequential: the network on the sequential test's statistics, the daemon's default), then in brackets the network on the residual window's, the GLRT's and the sequential test's alone.\n\n\
         | cell | 0.1 deg median / oracle (<= 2x) | 0.1 deg per run / oracle (median) | right joint first (100%) | 0.02 deg within 2 s (>= 99%) | 0.01 deg within 10 s (>= 99%) | two joints within 1 s (>= 99%) | 0.05 deg / 10 min as drift before 0.03 deg (100%) | false events per 8 h (<= 1) |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    let three = |v: [f64; D], f: &dyn Fn(f64) -> String| {
        format!("{} ({}, {}, {})", f(v[0]), f(v[1]), f(v[2]), f(v[3]))
    };
    for c in cells {
        let by = |d: f64| c.sizes.iter().find(|s| (s.deg - d).abs() < 1e-12);
        let tenth = by(0.1).map_or("-".into(), |s| three(s.over_oracle, &ratio));
        let per_run = by(0.1).map_or("-".into(), |s| three(s.per_run_over_oracle, &ratio));
        let two = by(0.02).map_or("-".into(), |s| {
            three(std::array::from_fn(|k| s.within_2s[k].right), &pct)
        });
        let one = by(0.01).map_or("-".into(), |s| three(s.within_10s, &pct));
        let pairs = c
            .pairs
            .as_ref()
            .map_or("-".into(), |p| three(p.all_within_1s, &pct));
        let ramps = c.ramps.as_ref().map_or("-".into(), |r| {
            format!("{} ({} runs)", pct(r.drift_before_003), r.runs)
        });
        let fa = c
            .false_per_8h
            .map_or("not measured".into(), |f| three(f, &|v| format!("{v:.2}")));
        let _ = writeln!(
            s,
            "| {} | {tenth} | {per_run} | {} | {two} | {one} | {pairs} | {ramps} | {fa} |",
            c.cell,
            three(c.right_first, &pct)
        );
    }
    s
}

fn by_size(cells: &[CellFigures]) -> String {
    let mut s = String::from(
        "## Each cell by offset size\n\n\
         | cell | offset | runs | oracle median | oracle within 2 s | oracle within 10 s | detector | right joint within 2 s | within 10 s | median latency | over the oracle | per run over the oracle | wrong joint first | suspected before the raise | raised before the onset | drift events on another joint |\n\
         |---|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for c in cells {
        for z in &c.sizes {
            for k in 0..DETECTORS.len() {
                let st = &z.within_2s[k];
                let _ = writeln!(
                    s,
                    "| {} | {} deg | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                    c.cell,
                    z.deg,
                    z.runs,
                    ms(z.oracle_median_s),
                    pct(z.oracle_within_2s),
                    pct(z.oracle_within_10s),
                    NAMES[k],
                    pct(st.right),
                    pct(z.within_10s[k]),
                    ms(st.median_latency_s),
                    ratio(z.over_oracle[k]),
                    ratio(z.per_run_over_oracle[k]),
                    pct(st.wrong_first_runs),
                    pct(st.suspected_first_runs),
                    z.early_raises[k],
                    z.wrong_drifts[k]
                );
            }
        }
    }
    s
}

fn smallest_section(cells: &[CellFigures]) -> String {
    let mut s = format!(
        "## The smallest offset raised on the right joint within {DEADLINE_S} s in {}% of runs\n\n\
         (it and every larger size of {SIZES_DEG:?} deg)\n\n| cell | oracle | network-sequential | network | GLRT | sequential |\n|---|---|---|---|---|---|\n",
        100.0 * SHARE
    );
    for c in cells {
        let d = c.smallest_deg;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} |",
            c.cell,
            deg(d[0]),
            deg(d[1]),
            deg(d[2]),
            deg(d[3]),
            deg(d[4])
        );
    }
    s
}

fn wander_section(cells: &[CellFigures]) -> String {
    let mut s = String::from(
        "## The commissioned wander\n\n\
         Per joint, the largest bias of its offset fitted over 2 s where the calibration was not fitted (each half of the \
         commissioning recording calibrated alone, measured on the other), and the smallest size the sequential test's \
         statistics take: 6 times the largest, from the grid's sizes (`docs/detection.md`).\n\n\
         | cell | J1 | J2 | J3 | J4 | J5 | J6 | statistics from |\n|---|---|---|---|---|---|---|---|\n",
    );
    for c in cells {
        let Some(w) = &c.wander else {
            let _ = writeln!(
                s,
                "| {} | not measured |||||| {ALWAYS_ON_DEG} deg |",
                c.cell
            );
            continue;
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} deg |",
            c.cell,
            w.largest_text(" | "),
            smallest_tuned_deg(w.smallest_size_deg())
        );
    }
    s
}

fn sets_section(cells: &[CellFigures]) -> String {
    let mut s = format!(
        "## Two and three joints at once ({PAIR_DEG} deg each, from the same instant)\n\n\
         A joint is named while it is the raised one or once a drift event has named it. Its offset is the last one an event naming it reported: the raise's, the refined estimate a second after it, or the drift event's; the error is the largest of the run's joints, {PAIR_AFTER_S} s after the onset.\n\n\
         | cell | joints | runs | detector | all named within 1 s, no other | one named within 1 s | another joint named | every offset within 0.02 deg | median largest offset error |\n|---|---:|---:|---|---:|---:|---:|---:|---:|\n"
    );
    for c in cells {
        for (joints, f) in [(2, &c.pairs), (3, &c.triples)] {
            let Some(p) = f else { continue };
            for k in 0..DETECTORS.len() {
                let _ = writeln!(
                    s,
                    "| {} | {joints} | {} | {} | {} | {} | {} | {} | {} |",
                    c.cell,
                    p.runs,
                    NAMES[k],
                    pct(p.all_within_1s[k]),
                    pct(p.one_within_1s[k]),
                    pct(p.other_joint[k]),
                    pct(p.offsets_within_002[k]),
                    deg_or_dash(p.median_offset_error_deg[k])
                );
            }
        }
    }
    s
}

fn deg_or_dash(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3} deg")
    } else {
        "-".into()
    }
}

/// The top of a figure's axis: its largest finite value (at least `floor`) with room above
/// for the legend.
fn headroom(series: &[(String, Vec<f64>)], floor: f64) -> f64 {
    let max = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite())
        .fold(floor, f64::max);
    1.5 * max
}

/// Writes `report.md`, `limit_latency.svg` (the first cell's median delays over the oracle's) and
/// `limit_smallest.svg` into `dir`.
// Long (91 lines): the two figures, then the report's Markdown sections in the order they
// appear (method, targets, smallest, wander, by size, sets); each a few lines
pub fn write(
    dir: &Path,
    cells: &[CellFigures],
    s: &LimitSettings,
    model: &str,
    seconds: f64,
    command: &str,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    if let Some(first) = cells.first() {
        let groups: Vec<String> = first
            .sizes
            .iter()
            .map(|z| format!("{} deg", z.deg))
            .collect();
        let series: Vec<(String, Vec<f64>)> = NAMES
            .iter()
            .enumerate()
            .map(|(k, name)| {
                let ratios = first.sizes.iter().map(|z| z.over_oracle[k]).collect();
                (name.to_string(), ratios)
            })
            .collect();
        plot::grouped_bars_at(
            &dir.join("limit_latency.svg"),
            &format!(
                "{}: median delay over the oracle's on the same runs (1 = the limit)",
                first.cell
            ),
            &groups,
            &series,
            (0.0, headroom(&series, 1.0)),
            "x the oracle's delay",
            plot::Legend::UpperRight,
        )?;
    }
    let groups: Vec<String> = cells.iter().map(|c| c.cell.to_string()).collect();
    let series: Vec<(String, Vec<f64>)> = std::iter::once(&"oracle")
        .chain(&NAMES)
        .enumerate()
        .map(|(k, n)| {
            let smallest = cells.iter().map(|c| c.smallest_deg[k].unwrap_or(f64::NAN));
            (n.to_string(), smallest.collect())
        })
        .collect();
    plot::grouped_bars_at(
        &dir.join("limit_smallest.svg"),
        "smallest offset raised on the right joint within 2 s in 99% of runs (deg; no bar: no size)",
        &groups,
        &series,
        (0.0, headroom(&series, 0.05)),
        "deg",
        plot::Legend::UpperRight,
    )?;
    let mut md = String::from("# Study: limit\n\n");
    let _ = writeln!(
        md,
        "Command: `{command}`  \nWall time: {seconds:.0} s; machine: {}.\n",
        crate::paper::machine_description()
    );
    let _ = writeln!(
        md,
        "Model `{model}`. Per cell: commissioned on {} s of healthy running, then {} step runs per joint and size \
         (offsets {SIZES_DEG:?} deg, signs alternating, onset 1-2 s into a random program never used in training, {AFTER_S} s after it), \
         {} two-joint runs, {} three-joint runs and {} ramps per joint and size of `study drift`; seed {}. The oracle is Page's CUSUM that knows the joint, \
         the size and the sign, on the engine's own projections of the same samples, from zero at the onset, its threshold \
         ln(8 h x rate x 6) = {:.1} nats at 250 Hz. Its delay is the limit the samples allow a test set for one false alarm per 8 h.\n",
        s.commission_s,
        s.runs,
        s.pair_runs,
        s.triple_runs,
        s.ramp_runs,
        s.seed,
        super::oracle_threshold_nats(250.0)
    );
    for section in [
        targets(cells),
        smallest_section(cells),
        wander_section(cells),
        by_size(cells),
        sets_section(cells),
    ] {
        let _ = writeln!(md, "{section}");
    }
    let _ = writeln!(
        md,
        "Figures: `limit_latency.svg` (the first cell's median delays over the oracle's), `limit_smallest.svg`. Every run: the `--json` output."
    );
    std::fs::write(dir.join("report.md"), md)?;
    Ok(())
}
