//! `study limit`: how close each detector comes to what the samples allow. Each step run has,
//! beside every detector's delay, the oracle's: Page's CUSUM of the one offset the run has (it
//! knows the joint, the size and the sign) against none, on the engine's own projections of
//! the same samples, from zero at the onset, its threshold set for one false alarm per eight
//! hours among six such statistics. Offsets of 0.01-0.25 deg, two and three joints off at once, and the
//! ramps of `study drift`, on any cell of `study mismatch` and `study shift`, each
//! commissioned first.

pub mod report;
pub mod study;
pub mod table;

use serde::Serialize;

use super::drift::{DriftRun, drift_runs_on};
use super::mismatch::Condition;
use super::{DetectorRun, HealthyResult, STUDY_SEED_BASE, Setup, commission, emulator, engine};
use super::{healthy, sample};
use jointwatch_detect::baseline::BaselineError;
use jointwatch_detect::engine::Detector;
use jointwatch_detect::residual::Projection;
use jointwatch_detect::residual::wander::WanderMeasure;
use jointwatch_ipc::{EventKind, FaultEvent};
use jointwatch_rig::emulator::FaultSpec;

/// The step sizes, deg.
pub const SIZES_DEG: [f64; 5] = [0.01, 0.02, 0.05, 0.1, 0.25];

/// Seconds a step run goes on after its onset (the 0.01 deg target is 10 s).
pub(crate) const AFTER_S: f64 = 10.0;

/// The size of each joint's offset in a run with two or three joints off, deg (a collision).
pub(crate) const PAIR_DEG: f64 = 0.25;

/// Seconds a run with two or three joints off goes on after its onset.
pub(crate) const PAIR_AFTER_S: f64 = 3.0;

/// The detectors a run is seen by, in this order.
pub(crate) const DETECTORS: [Detector; DETECTOR_COUNT] = [
    Detector::NetworkSequential,
    Detector::Network,
    Detector::Glrt,
    Detector::Sequential,
];

/// How many detectors the study runs.
pub(crate) const DETECTOR_COUNT: usize = 4;

/// The oracle's threshold, nats: one false alarm per eight hours at `rate_hz` among six
/// statistics (one per joint, each knowing its size), by Lorden's bound.
pub(crate) fn oracle_threshold_nats(rate_hz: f64) -> f64 {
    (8.0 * 3600.0 * rate_hz * 6.0).ln()
}

/// Page's CUSUM of an offset of `deg` on joint `joint` (0-based) against none.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Oracle {
    joint: usize,
    deg: f64,
    nats: f64,
}

impl Oracle {
    /// An oracle for a signed offset of `deg` on `joint` (0-based), its evidence zero.
    pub fn new(joint: usize, deg: f64) -> Self {
        Oracle {
            joint,
            deg,
            nats: 0.0,
        }
    }

    /// Takes a sample's projections; the evidence after it, nats.
    pub fn update(&mut self, p: &Projection) -> f64 {
        let (s, i) = (p.s[self.joint], p.i[self.joint]);
        self.nats = (self.nats + self.deg * s - 0.5 * self.deg * self.deg * i).max(0.0);
        self.nats
    }
}

/// One step run: an offset from `onset_s` on.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct StepRun {
    /// Joint 1..6.
    pub joint: u8,
    /// Signed offset, deg.
    pub deg: f64,
    pub onset_s: f64,
    /// Seconds from the onset to the oracle's crossing (none within the run).
    pub oracle_s: Option<f64>,
    /// Each detector of `DETECTORS`.
    pub detectors: [DetectorRun; DETECTOR_COUNT],
}

/// What one detector did in a run with several joints off at once. A joint counts as named
/// while it is the raised one or once a drift event has named it; a reassignment away
/// un-names it.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SetDetectorRun {
    /// Seconds from the onset until every joint of the run was named at once.
    pub all_s: Option<f64>,
    /// Seconds from the onset until each joint was first named.
    pub(crate) named_s: Vec<Option<f64>>,
    /// The offset each joint was last reported with (by its raise, its refined estimate or
    /// the drift event naming it), deg.
    pub offsets_deg: Vec<Option<f64>>,
    /// Raises, reassignments and drift events naming a joint outside the run's after the
    /// onset.
    pub other_joint: u32,
    /// Raises, reassignments and drift events before the onset.
    pub early: u32,
    /// The joint raised now (1..6), and the joints a drift event has named.
    #[serde(skip)]
    raised: Option<u8>,
    #[serde(skip)]
    drifted: [bool; 6],
}

impl SetDetectorRun {
    fn new(joints: usize) -> Self {
        SetDetectorRun {
            named_s: vec![None; joints],
            offsets_deg: vec![None; joints],
            ..SetDetectorRun::default()
        }
    }

    fn record(&mut self, ev: &FaultEvent, joints: &[u8], faulty: bool, since_onset_s: f64) {
        let joint = ev.joint as u8;
        let naming = matches!(
            ev.kind(),
            Some(EventKind::Raised | EventKind::Reassigned | EventKind::Drift)
        );
        match ev.kind() {
            _ if naming && !faulty => self.early += 1,
            Some(EventKind::Raised | EventKind::Reassigned) => self.raised = Some(joint),
            Some(EventKind::Drift) if (1..=6).contains(&joint) => {
                self.drifted[joint as usize - 1] = true
            }
            Some(EventKind::Cleared) => self.raised = None,
            Some(EventKind::Estimate) => {}
            _ => return,
        }
        if !faulty {
            return;
        }
        if naming && !joints.contains(&joint) {
            self.other_joint += 1;
        }
        if let Some(k) = joints.iter().position(|&j| j == joint)
            && ev.offset_deg.is_finite()
            && ev.kind() != Some(EventKind::Cleared)
        {
            self.offsets_deg[k] = Some(ev.offset_deg);
        }
        let named = |j: u8| self.raised == Some(j) || self.drifted[j as usize - 1];
        for (k, &j) in joints.iter().enumerate() {
            if named(j) && self.named_s[k].is_none() {
                self.named_s[k] = Some(since_onset_s.max(0.0));
            }
        }
        if self.all_s.is_none() && joints.iter().all(|&j| named(j)) {
            self.all_s = Some(since_onset_s.max(0.0));
        }
    }

    /// The largest error of the joints' last reported offsets against `deg`, deg (`None`
    /// while a joint has none).
    pub(crate) fn offset_error_deg(&self, deg: &[f64]) -> Option<f64> {
        self.offsets_deg
            .iter()
            .zip(deg)
            .map(|(x, d)| x.map(|x| (x - d).abs()))
            .try_fold(0.0f64, |m, e| e.map(|e| m.max(e)))
    }
}

/// One run with several joints off: their offsets from `onset_s` on.
#[derive(Debug, Clone, Serialize)]
pub struct SetRun {
    /// Joints 1..6.
    pub joints: Vec<u8>,
    /// Signed offsets, deg.
    pub deg: Vec<f64>,
    pub onset_s: f64,
    /// Each detector of `DETECTORS`.
    pub detectors: [SetDetectorRun; DETECTOR_COUNT],
}

/// How a cell's runs are made.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct LimitSettings {
    /// Step runs per joint and size (signs alternating).
    pub runs: usize,
    /// Two-joint runs (the 15 pairs in turn).
    pub pair_runs: usize,
    /// Three-joint runs (the 20 triples in turn).
    pub triple_runs: usize,
    /// Ramps per joint and size (0: none).
    pub ramp_runs: usize,
    /// Hours of healthy running (0: none).
    pub healthy_hours: f64,
    /// Seconds of healthy running the cell is commissioned on.
    pub commission_s: f64,
    /// Seed of the runs and the commissioning.
    pub seed: u64,
}

/// One cell's study.
#[derive(Debug, Clone, Serialize)]
pub struct CellLimit {
    pub cell: Condition,
    /// The step runs.
    pub steps: Vec<StepRun>,
    /// The two-joint runs.
    pub pairs: Vec<SetRun>,
    /// The three-joint runs.
    pub triples: Vec<SetRun>,
    /// The ramps (the sequential detector deciding faults).
    pub ramps: Vec<DriftRun>,
    /// Healthy running, where measured.
    pub healthy: Option<HealthyResult>,
    /// The commissioned wander per joint: the bias of a joint's 2-s offset fit where the
    /// calibration was not fitted, which sets the smallest size the sequential test takes.
    pub wander: Option<WanderMeasure>,
    /// Projections the oracle did not see (a sample that released several waiting poses
    /// gives the oracle only the last one).
    pub oracle_missed: u64,
    /// The camera's sample rate, Hz: a delay within one interval of the onset is the first
    /// sample's, whoever decides.
    pub rate_hz: f64,
    /// Wall time, s.
    pub seconds: f64,
}

/// The runs' seeds start here (none of another study's).
const SEED_BASE: u64 = STUDY_SEED_BASE + 60_000_000;

/// Runs one step with every detector and the oracle: the oracle's delay, the detectors', and
/// the projections the oracle missed.
pub(crate) fn step_run(
    setup: &Setup,
    seed: u64,
    joint: u8,
    deg: f64,
    onset_s: f64,
) -> (StepRun, u64) {
    let mut emu = emulator(setup, seed, vec![FaultSpec::step(joint, deg, onset_s)]);
    let mut eng = DETECTORS.map(|d| engine(setup, d));
    let mut run = StepRun {
        joint,
        deg,
        onset_s,
        oracle_s: None,
        detectors: [DetectorRun::default(); DETECTOR_COUNT],
    };
    let threshold = oracle_threshold_nats(setup.rate_hz);
    let mut oracle = Oracle::new(joint as usize - 1, deg);
    let (mut seq, mut missed) = (0u64, 0u64);
    loop {
        let f = emu.next_frame();
        if f.t_s >= onset_s + AFTER_S {
            return (run, missed);
        }
        let (s, t_ns) = sample(&f, seq);
        seq += 1;
        let since = f.t_s - onset_s;
        // The oracle reads the reference's engine (its projections are every detector's until
        // one raises: the nuisance tracking then follows each engine's own decision).
        let before = eng[1].inferences();
        for (k, e) in eng.iter_mut().enumerate() {
            let r = &mut run.detectors[k];
            let _ = e.process(&s, t_ns, &mut |ev| {
                r.record(&ev, joint, f.label != 0, since)
            });
        }
        let stepped = eng[1].inferences() - before;
        missed += stepped.saturating_sub(1);
        if f.label != 0
            && stepped > 0
            && run.oracle_s.is_none()
            && let Some(p) = eng[1].last_projection()
            && oracle.update(&p) > threshold
        {
            run.oracle_s = Some(since.max(0.0));
        }
    }
}

/// Every set of `n` joints (1..6), in order: the 15 pairs, the 20 triples.
fn joint_sets(n: usize) -> Vec<Vec<u8>> {
    let mut sets: Vec<Vec<u8>> = vec![Vec::new()];
    for _ in 0..n {
        sets = sets
            .into_iter()
            .flat_map(|s| {
                let from = s.last().map_or(1, |l| l + 1);
                (from..=6u8).map(move |j| [s.as_slice(), &[j]].concat())
            })
            .collect();
    }
    sets
}

/// Runs offsets of `deg` on `joints` from the same instant.
pub(crate) fn set_run(
    setup: &Setup,
    seed: u64,
    joints: &[u8],
    deg: &[f64],
    onset_s: f64,
) -> SetRun {
    let faults = joints
        .iter()
        .zip(deg)
        .map(|(&j, &d)| FaultSpec::step(j, d, onset_s))
        .collect();
    let mut emu = emulator(setup, seed, faults);
    let mut eng = DETECTORS.map(|d| engine(setup, d));
    let mut run = SetRun {
        joints: joints.to_vec(),
        deg: deg.to_vec(),
        onset_s,
        detectors: std::array::from_fn(|_| SetDetectorRun::new(joints.len())),
    };
    let mut seq = 0u64;
    loop {
        let f = emu.next_frame();
        if f.t_s >= onset_s + PAIR_AFTER_S {
            return run;
        }
        let (s, t_ns) = sample(&f, seq);
        seq += 1;
        for (k, e) in eng.iter_mut().enumerate() {
            let r = &mut run.detectors[k];
            let since = f.t_s - onset_s;
            let _ = e.process(&s, t_ns, &mut |ev| {
                r.record(&ev, joints, f.label != 0, since)
            });
        }
    }
}

/// `runs` runs of [`PAIR_DEG`] on each of `n` joints, the sets of [`joint_sets`] in turn,
/// each offset's sign from the run's seed (`base` the first seed's offset).
fn set_runs(setup: &Setup, s: &LimitSettings, n: usize, runs: usize, base: u64) -> Vec<SetRun> {
    let sets = joint_sets(n);
    jointwatch_util::parallel::run_indexed(setup.threads, runs, |i| {
        let seed = SEED_BASE + base + s.seed * 100_000 + i as u64;
        let deg: Vec<f64> = (0..n)
            .map(|k| {
                if (seed >> k) & 1 == 1 {
                    -PAIR_DEG
                } else {
                    PAIR_DEG
                }
            })
            .collect();
        set_run(setup, seed, &sets[i % sets.len()], &deg, onset(seed))
    })
}

/// The onset of a run, s: between 1 and 2 s (the detectors' windows full), from its seed.
fn onset(run_seed: u64) -> f64 {
    1.0 + (run_seed % 1000) as f64 / 1000.0
}

/// Commissions `cell` and runs its steps, pairs, ramps and healthy running; `progress` hears
/// what is starting.
pub fn run_cell(
    base: &Setup,
    cell: &Condition,
    s: &LimitSettings,
    progress: &dyn Fn(&str),
) -> Result<CellLimit, BaselineError> {
    let started = std::time::Instant::now();
    let mut setup = base.clone();
    setup.optical = cell.optical;
    setup.cell = cell.cell.clone();
    setup.baseline = Some(commission(&setup, s.commission_s, s.seed)?);
    let mut jobs = Vec::new();
    for (si, &deg) in SIZES_DEG.iter().enumerate() {
        for joint in 1..=6u8 {
            for r in 0..s.runs {
                let k = (si * 6 + joint as usize - 1) * s.runs + r;
                let run_seed = SEED_BASE + s.seed * 100_000 + k as u64;
                let signed = if r % 2 == 1 { -deg } else { deg };
                jobs.push((run_seed, joint, signed));
            }
        }
    }
    progress(&format!("{} step runs", jobs.len()));
    let done = jointwatch_util::parallel::run_indexed(setup.threads, jobs.len(), |i| {
        let (seed, joint, deg) = jobs[i];
        step_run(&setup, seed, joint, deg, onset(seed))
    });
    let oracle_missed = done.iter().map(|d| d.1).sum();
    let steps = done.into_iter().map(|d| d.0).collect();
    progress(&format!("{} two-joint runs", s.pair_runs));
    let pairs = set_runs(&setup, s, 2, s.pair_runs, 50_000);
    progress(&format!("{} three-joint runs", s.triple_runs));
    let triples = set_runs(&setup, s, 3, s.triple_runs, 70_000);
    let ramps = if s.ramp_runs > 0 {
        progress(&format!(
            "{} ramps",
            s.ramp_runs * 6 * super::drift::RAMPS.len()
        ));
        drift_runs_on(&setup, s.ramp_runs, s.seed, Detector::NetworkSequential)
    } else {
        Vec::new()
    };
    let healthy = (s.healthy_hours > 0.0).then(|| {
        progress(&format!("{} h of healthy running", s.healthy_hours));
        healthy(&setup, s.healthy_hours, s.seed)
    });
    Ok(CellLimit {
        cell: cell.clone(),
        wander: setup.baseline.as_ref().and_then(|b| b.wander),
        steps,
        pairs,
        triples,
        ramps,
        healthy,
        oracle_missed,
        rate_hz: setup.rate_hz,
        seconds: started.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_oracle_crosses_after_about_its_threshold_over_the_information() {
        // An offset of 0.1 deg with 2 deg^-2 of information a sample: 0.01 nats a sample.
        let (deg, info) = (0.1, 2.0);
        let mut o = Oracle::new(2, deg);
        let mut p = Projection::default();
        p.i[2] = info;
        p.s[2] = info * deg;
        let h = oracle_threshold_nats(250.0);
        let n = (1..100_000).find(|_| o.update(&p) > h).unwrap();
        let expected = h / (0.5 * deg * deg * info);
        assert!((n as f64 - expected).abs() <= 1.0, "{n} vs {expected}");
        // Another joint's evidence is not the oracle's.
        let mut o = Oracle::new(1, deg);
        assert_eq!(o.update(&p), 0.0);
    }

    #[test]
    fn a_pair_is_named_only_while_both_joints_are() {
        let ev = |kind: EventKind, joint: u32| FaultEvent {
            robot_id: 1,
            kind: kind as u32,
            event_seq: 0,
            joint,
            second_opinion_joint: jointwatch_ipc::wire::NO_SECOND_OPINION,
            offset_deg: 0.25,
            scores: [0.0; 7],
            trigger_seq: 0,
            trigger_sensor_time_ns: 0,
            trigger_publish_time_ns: 0,
            decision_time_ns: 0,
        };
        let mut r = SetDetectorRun::new(2);
        r.record(&ev(EventKind::Raised, 2), &[2, 3], true, 0.01);
        r.record(&ev(EventKind::Reassigned, 3), &[2, 3], true, 0.02);
        assert_eq!(r.all_s, None, "a reassignment away un-names joint 2");
        assert_eq!(r.named_s, [Some(0.01), Some(0.02)]);
        assert_eq!(r.offset_error_deg(&[0.25, -0.25]), Some(0.5));
        r.record(&ev(EventKind::Drift, 2), &[2, 3], true, 0.5);
        assert_eq!(r.all_s, Some(0.5));
        r.record(&ev(EventKind::Drift, 5), &[2, 3], true, 0.6);
        assert_eq!(r.other_joint, 1);
        r.record(&ev(EventKind::Raised, 4), &[2, 3], false, -0.1);
        assert_eq!(r.early, 1);
    }

    #[test]
    fn the_sets_of_joints_are_the_pairs_and_the_triples() {
        let (pairs, triples) = (joint_sets(2), joint_sets(3));
        assert_eq!((pairs.len(), triples.len()), (15, 20));
        assert_eq!(pairs[0], [1, 2]);
        assert_eq!(triples[19], [4, 5, 6]);
        assert!(triples.iter().all(|t| t[0] < t[1] && t[1] < t[2]));
    }
}
