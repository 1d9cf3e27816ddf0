//! `study drift`: a joint zero that creeps (a slipping encoder coupling, a loosening flange),
//! 0.02-0.1 deg over 1-30 min, on a cell commissioned first and its slow change tracked as
//! the daemon tracks it. For each run: when the joint's health estimate reports it as a
//! drift and what the true offset was then, whether and when a fault is raised, and any
//! event on another joint. The drift must be seen, not absorbed by the nuisance tracking.

use serde::Serialize;

use super::{Setup, commission, emulator, engine, sample};
use jointwatch_detect::engine::Detector;
use jointwatch_ipc::EventKind;
use jointwatch_rig::emulator::FaultSpec;

/// The ramps: offset, deg, and the seconds it takes to grow.
pub const RAMPS: [(f64, f64); 3] = [(0.02, 60.0), (0.05, 600.0), (0.1, 1800.0)];

/// Seconds of healthy running before a ramp starts (the health estimate and the tracked
/// nuisance settled).
pub(crate) const LEAD_S: f64 = 120.0;

/// Seconds of running after a ramp has reached its size.
pub(crate) const AFTER_S: f64 = 60.0;

/// One ramp run.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct DriftRun {
    /// Joint 1..6.
    pub joint: u8,
    /// The offset the ramp reaches, deg.
    pub deg: f64,
    /// Seconds it takes.
    pub ramp_s: f64,
    /// Seconds from the ramp's start to the first `Drift` event on the joint.
    pub drift_s: Option<f64>,
    /// The true offset then, deg.
    pub drift_true_deg: Option<f64>,
    /// The offset the event reported, deg.
    pub(crate) drift_estimate_deg: Option<f64>,
    /// Seconds from the ramp's start to the first raise (or reassignment) of the joint.
    pub raised_s: Option<f64>,
    /// The true offset then, deg.
    pub raised_true_deg: Option<f64>,
    /// Drift events on other joints after the start.
    pub wrong_drifts: u32,
    /// Raises or reassignments of other joints after the start.
    pub wrong_raises: u32,
    /// Raises or reassignments before the start.
    pub early_events: u32,
    /// Drift events before the start.
    pub early_drifts: u32,
}

/// Runs one ramp with the detector `d` deciding.
pub(crate) fn drift_run(
    setup: &Setup,
    seed: u64,
    joint: u8,
    deg: f64,
    ramp_s: f64,
    d: Detector,
) -> DriftRun {
    let fault = FaultSpec {
        joint,
        deg,
        at_s: LEAD_S,
        until_s: None,
        ramp_s,
    };
    let mut emu = emulator(setup, seed, vec![fault]);
    let mut eng = engine(setup, d);
    let mut r = DriftRun {
        joint,
        deg,
        ramp_s,
        ..DriftRun::default()
    };
    let truth = |t: f64| deg * ((t - LEAD_S) / ramp_s).clamp(0.0, 1.0);
    let mut seq = 0;
    loop {
        let f = emu.next_frame();
        if f.t_s >= LEAD_S + ramp_s + AFTER_S {
            return r;
        }
        let (s, t_ns) = sample(&f, seq);
        seq += 1;
        let since = f.t_s - LEAD_S;
        let _ = eng.process(&s, t_ns, &mut |ev| {
            let on_joint = ev.joint == u32::from(joint);
            match ev.kind() {
                Some(EventKind::Drift) if f.label == 0 => r.early_drifts += 1,
                Some(EventKind::Raised | EventKind::Reassigned) if f.label == 0 => {
                    r.early_events += 1;
                }
                Some(EventKind::Drift) if on_joint && r.drift_s.is_none() => {
                    r.drift_s = Some(since);
                    r.drift_true_deg = Some(truth(f.t_s));
                    r.drift_estimate_deg = Some(ev.offset_deg);
                }
                Some(EventKind::Drift) if !on_joint => r.wrong_drifts += 1,
                Some(EventKind::Raised | EventKind::Reassigned) if on_joint => {
                    r.raised_s.get_or_insert(since);
                    r.raised_true_deg.get_or_insert(truth(f.t_s));
                }
                Some(EventKind::Raised | EventKind::Reassigned) => r.wrong_raises += 1,
                _ => {}
            }
        });
    }
}

/// A cell's ramps: commissioned on `commission_s` of healthy running first, then `runs` ramps
/// of each size on each joint (signs alternating), in parallel; results in a fixed order.
pub fn drift_runs(
    base: &Setup,
    commission_s: f64,
    runs: usize,
    seed: u64,
    d: Detector,
) -> Result<Vec<DriftRun>, jointwatch_detect::baseline::BaselineError> {
    let mut setup = base.clone();
    setup.baseline = Some(commission(&setup, commission_s, seed)?);
    Ok(drift_runs_on(&setup, runs, seed, d))
}

/// `runs` ramps of each size on each joint (signs alternating) on a cell already commissioned
/// (`setup.baseline`), in parallel; results in a fixed order.
pub(crate) fn drift_runs_on(setup: &Setup, runs: usize, seed: u64, d: Detector) -> Vec<DriftRun> {
    let mut jobs = Vec::new();
    for (ri, &(deg, ramp_s)) in RAMPS.iter().enumerate() {
        for joint in 1..=6u8 {
            for k in 0..runs {
                let n = (ri * 6 + joint as usize - 1) * runs + k;
                let run_seed = super::STUDY_SEED_BASE + 30_000_000 + seed * 10_000 + n as u64;
                let signed = if k % 2 == 1 { -deg } else { deg };
                jobs.push((run_seed, joint, signed, ramp_s));
            }
        }
    }
    jointwatch_util::parallel::run_indexed(setup.threads, jobs.len(), |i| {
        let (s, j, deg, ramp) = jobs[i];
        drift_run(setup, s, j, deg, ramp, d)
    })
}

/// The drift study's table: per ramp the share reported as a drift and raised as a fault, at
/// which true offset, the events on another joint or before the ramp; then its target.
pub fn table(runs: &[DriftRun]) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<16} {:>5} {:>7} {:>12} {:>12} {:>8} {:>12} {:>12} {:>6} {:>6}",
        "ramp",
        "runs",
        "drift%",
        "drift_at_med",
        "drift_at_max",
        "raised%",
        "raise_at_med",
        "raise_at_max",
        "wrong",
        "early"
    );
    let mut target = None;
    for &(deg, ramp_s) in &RAMPS {
        let these: Vec<&DriftRun> = runs
            .iter()
            .filter(|r| r.deg.abs() == deg && r.ramp_s == ramp_s)
            .collect();
        let at: Vec<f64> = these
            .iter()
            .filter_map(|r| r.drift_true_deg.map(f64::abs))
            .collect();
        let max_at = at.iter().copied().fold(f64::NAN, f64::max);
        let raised_at: Vec<f64> = these
            .iter()
            .filter_map(|r| r.raised_true_deg.map(f64::abs))
            .collect();
        let max_raised = raised_at.iter().copied().fold(f64::NAN, f64::max);
        let wrong: u32 = these.iter().map(|r| r.wrong_drifts + r.wrong_raises).sum();
        let early: u32 = these.iter().map(|r| r.early_events + r.early_drifts).sum();
        let _ = writeln!(
            out,
            "{:<16} {:>5} {:>7.1} {:>8.4} deg {:>8.4} deg {:>8.1} {:>8.4} deg {:>8.4} deg {:>6} {:>6}",
            format!("{deg} deg/{:.0} min", ramp_s / 60.0),
            these.len(),
            pct(&these, |r| r.drift_s.is_some()),
            median(at),
            max_at,
            pct(&these, |r| r.raised_s.is_some()),
            median(raised_at),
            max_raised,
            wrong,
            early
        );
        if deg == 0.05 && ramp_s == 600.0 {
            let before = |t: Option<f64>| t.is_some_and(|t| t.abs() < 0.03);
            let as_drift = pct(&these, |r| before(r.drift_true_deg));
            let either = pct(&these, |r| {
                before(r.drift_true_deg) || before(r.raised_true_deg)
            });
            target = Some((as_drift, either, wrong));
        }
    }
    if let Some((as_drift, either, wrong)) = target {
        let verdict = |ok: bool| if ok { "met" } else { "NOT MET" };
        let _ = writeln!(
            out,
            "target: 0.05 deg over 10 min reported as drift on the right joint before 0.03 deg: {as_drift:.1}% of runs -> {}",
            verdict(as_drift >= 100.0 && wrong == 0)
        );
        let _ = writeln!(
            out,
            "        as a drift or a fault on the right joint before 0.03 deg: {either:.1}% of runs, {wrong} events on another joint -> {}",
            verdict(either >= 100.0 && wrong == 0)
        );
    }
    out
}

/// The share of `runs` for which `f` holds, in percent.
fn pct(runs: &[&DriftRun], f: impl Fn(&DriftRun) -> bool) -> f64 {
    100.0 * runs.iter().filter(|r| f(r)).count() as f64 / runs.len().max(1) as f64
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[cfg(test)]
mod tests {
    use super::*;
    use jointwatch_detect::engine::DecisionConfig;
    use std::sync::Arc;

    /// The nominal cell, commissioned.
    fn nominal() -> Setup {
        let mut setup = Setup {
            model: Arc::new(jointwatch_detect::registry::load_model("builtin:residual").unwrap()),
            decision: DecisionConfig::default(),
            optical: Default::default(),
            rate_hz: 250.0,
            baseline: None,
            threads: 1,
            cell: Default::default(),
            commission: Default::default(),
        };
        setup.baseline = Some(commission(&setup, 120.0, 3).unwrap());
        setup
    }

    /// Under the default detector a creeping joint zero is raised as a fault first (below the
    /// warning level) and called a drift once it has grown past the warning level, before 0.03
    /// deg; no drift event names another joint, nothing is raised before the ramp.
    #[test]
    fn a_creeping_zero_is_raised_then_called_a_drift_before_0_03_deg() {
        let setup = nominal();
        let r = drift_run(&setup, 77, 2, -0.05, 600.0, Detector::NetworkSequential);
        let (raised, drift) = (r.raised_true_deg.unwrap(), r.drift_true_deg.unwrap());
        assert!(raised.abs() < 0.02, "{r:?}");
        assert!(
            drift.abs() > 0.02 && drift.abs() < 0.03 && r.drift_s > r.raised_s,
            "{r:?}"
        );
        // (A raise may move to a neighbouring joint and back while the offset is a few
        // thousandths of a degree: `study limit` counts those; no drift names another joint.)
        assert_eq!(r.wrong_drifts + r.early_events + r.early_drifts, 0, "{r:?}");
    }
}
