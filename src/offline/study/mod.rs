//! Online detection studies on the emulated rig, on trajectories never used in training: runs
//! in which an offset starts mid-run, and long healthy runs, each seen by the network and by
//! the reference GLRT side by side (same samples, same baseline, same debounce).

pub mod drift;
pub mod limit;
pub mod mismatch;
pub mod report;
pub mod shift;
pub mod suite;
pub mod table;

use std::sync::Arc;

use serde::Serialize;

use jointwatch_detect::baseline::Baseline;
use jointwatch_detect::commission;
use jointwatch_detect::engine::{DecisionConfig, Detector, InferenceModel, RobotEngine};
use jointwatch_feed::wire::Stamps;
use jointwatch_ipc::{EventKind, FaultEvent};
use jointwatch_kin::{RobotModel, ToUr};
use jointwatch_rig::emulator::{
    CellSpec, Emulator, EmulatorConfig, FaultSpec, OrientationSource, Program,
};
use jointwatch_rig::emulator::{row_from_frame, sample_from_frame};
use jointwatch_rig::sensors::imu::ImuNoise;
use jointwatch_rig::sensors::optitrack::OpticalNoise;

/// Program seeds of study runs start here: far from any seed a training set uses.
pub(crate) const STUDY_SEED_BASE: u64 = 7_000_000;

/// How the rig and the detectors are set up for a study.
#[derive(Clone)]
pub struct Setup {
    pub model: Arc<InferenceModel>,
    /// Debounce and hysteresis.
    pub decision: DecisionConfig,
    /// Optical noise of the rig.
    pub optical: OpticalNoise,
    /// Camera rate, Hz.
    pub rate_hz: f64,
    /// The cell's commissioned baseline (both detectors use it).
    pub baseline: Option<Baseline>,
    /// Worker threads.
    pub threads: usize,
    /// How the cell departs from the nominal one (the same cell in every run).
    pub cell: CellSpec,
    /// How the cell is commissioned (default: everything, the arm's kinematics included).
    pub commission: jointwatch_detect::baseline::CommissionOptions,
}

/// What one detector did in one run.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct DetectorRun {
    /// Seconds from onset to the first raise of the right joint (within the run).
    pub latency_s: Option<f64>,
    /// Offset reported with that raise, deg.
    pub(crate) raise_estimate_deg: Option<f64>,
    /// Refined estimate published a second after the raise, deg.
    pub(crate) refined_estimate_deg: Option<f64>,
    /// Raises of another joint after the onset.
    pub wrong_raises: u32,
    /// The first such other joint.
    pub(crate) first_wrong_joint: Option<u8>,
    /// Whether the first raise after the onset named another joint (what a line controller
    /// acting on the first event would send maintenance to).
    pub wrong_first: bool,
    /// Raises before the onset (false alarms).
    pub early_raises: u32,
    /// Drift events naming another joint after the onset (a second joint named beside the
    /// raised one where only one is off).
    pub wrong_drifts: u32,
    /// Seconds from onset to the first `Suspect` event (the sequential test's evidence past
    /// the threshold before a joint is isolated), where there was one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) suspect_s: Option<f64>,
}

impl DetectorRun {
    /// Takes an event of a run whose offset is on `joint`, `since_onset_s` after the onset;
    /// `faulty`: whether the frame carries the offset by the emulator's truth, not by its
    /// stamp (a stamp's jitter can put the first faulty frame a fraction of a millisecond
    /// before the onset).
    pub fn record(&mut self, ev: &FaultEvent, joint: u8, faulty: bool, since_onset_s: f64) {
        let right = ev.joint == u32::from(joint);
        match ev.kind() {
            Some(EventKind::Raised | EventKind::Reassigned) if !faulty => self.early_raises += 1,
            Some(EventKind::Raised | EventKind::Reassigned)
                if right && self.latency_s.is_none() =>
            {
                self.latency_s = Some(since_onset_s.max(0.0));
                self.raise_estimate_deg = ev.offset_deg.is_finite().then_some(ev.offset_deg);
            }
            // The right joint again (after a switch away and back) changes nothing.
            Some(EventKind::Raised | EventKind::Reassigned) if right => {}
            Some(EventKind::Raised | EventKind::Reassigned) => {
                self.wrong_first |= self.wrong_raises == 0 && self.latency_s.is_none();
                self.wrong_raises += 1;
                self.first_wrong_joint.get_or_insert(ev.joint as u8);
            }
            Some(EventKind::Drift) if faulty && !right => self.wrong_drifts += 1,
            Some(EventKind::Suspect) if faulty && self.suspect_s.is_none() => {
                self.suspect_s = Some(since_onset_s.max(0.0));
            }
            Some(EventKind::Estimate) if right && self.refined_estimate_deg.is_none() => {
                self.refined_estimate_deg = ev.offset_deg.is_finite().then_some(ev.offset_deg);
            }
            _ => {}
        }
    }
}

/// One run with a mid-run onset.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct FaultRun {
    /// Faulty joint.
    pub joint: u8,
    /// Offset, deg.
    pub deg: f64,
    pub onset_s: f64,
    pub network: DetectorRun,
    /// The reference.
    pub glrt: DetectorRun,
    /// The sequential test, where the study ran it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sequential: Option<DetectorRun>,
}

fn emulator(setup: &Setup, seed: u64, faults: Vec<FaultSpec>) -> Emulator {
    let model = RobotModel::ur10();
    let cfg = EmulatorConfig {
        model: model.clone(),
        rate_hz: setup.rate_hz,
        optical: setup.optical,
        imu: ImuNoise::default(),
        orientation: OrientationSource::Optical,
        faults,
        seed,
        cell: setup.cell.clone(),
    };
    Emulator::new(cfg, Program::random(&model, seed, 60.0))
        .expect("the study's cell is checked when it is set up")
}

/// The wire sample of a study frame (the rig is a nominal UR10 convention arm).
fn sample(
    f: &jointwatch_rig::emulator::EmulatedFrame,
    seq: u64,
) -> (jointwatch_ipc::PoseSample, u64) {
    let stamps = Stamps::of(1_000_000_000, 1.0, f.t_s, f.joints_t_s, 0.0);
    let s = sample_from_frame(f, 1, seq, stamps, stamps.sensor_ns, 0, &ToUr::IDENTITY);
    (s, stamps.sensor_ns)
}

fn engines(setup: &Setup) -> [RobotEngine; 2] {
    [Detector::Network, Detector::Glrt].map(|d| engine(setup, d))
}

fn engine(setup: &Setup, d: Detector) -> RobotEngine {
    RobotEngine::with_baseline(
        1,
        setup.model.clone(),
        setup.decision,
        setup.baseline.as_ref(),
        d,
    )
    .expect("studies need a residual model")
}

/// Runs one offset starting at `onset_s`, for `after_s` more seconds.
pub(crate) fn fault_run(
    setup: &Setup,
    seed: u64,
    joint: u8,
    deg: f64,
    onset_s: f64,
    after_s: f64,
) -> FaultRun {
    let mut emu = emulator(setup, seed, vec![FaultSpec::step(joint, deg, onset_s)]);
    let [net, glrt] = engines(setup);
    let mut eng = [net, glrt, engine(setup, Detector::Sequential)];
    let mut out = [DetectorRun::default(); 3];
    let mut seq = 0u64;
    loop {
        let f = emu.next_frame();
        if f.t_s >= onset_s + after_s {
            break;
        }
        let (s, t_ns) = sample(&f, seq);
        seq += 1;
        for (k, e) in eng.iter_mut().enumerate() {
            let _ = e.process(&s, t_ns, &mut |ev| {
                out[k].record(&ev, joint, f.label != 0, f.t_s - onset_s)
            });
        }
    }
    FaultRun {
        joint,
        deg,
        onset_s,
        network: out[0],
        glrt: out[1],
        sequential: Some(out[2]),
    }
}

/// Fault runs for every joint and size, `runs` each, in parallel; results in a fixed order.
pub fn fault_runs(setup: &Setup, sizes: &[f64], runs: usize, seed: u64) -> Vec<FaultRun> {
    let mut jobs = Vec::new();
    for (si, &deg) in sizes.iter().enumerate() {
        for joint in 1..=6u8 {
            for r in 0..runs {
                let k = (si * 6 + joint as usize - 1) * runs + r;
                let run_seed = STUDY_SEED_BASE + seed * 100_000 + k as u64;
                // Onset between 1 and 2 s (the window is full by then); signs alternate.
                let onset = 1.0 + (run_seed % 1000) as f64 / 1000.0;
                let signed = if r % 2 == 1 { -deg } else { deg };
                jobs.push((run_seed, joint, signed, onset));
            }
        }
    }
    jointwatch_util::parallel::run_indexed(setup.threads, jobs.len(), |i| {
        let (s, j, d, o) = jobs[i];
        fault_run(setup, s, j, d, o, 2.5)
    })
}

/// Healthy running: false raises of each detector over `hours` of emulated time (runs of ten
/// minutes, random programs).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct HealthyResult {
    /// Emulated hours.
    pub hours: f64,
    /// Samples processed.
    pub samples: u64,
    /// Raises by the network (gated by the threshold, as the daemon runs it).
    pub network_false: u64,
    /// Raises by the reference.
    pub glrt_false: u64,
    /// Raises the network would make without the threshold gate (where measured).
    pub(crate) ungated_false: Option<u64>,
    /// Raises by the sequential test (where measured).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sequential_false: Option<u64>,
    /// Its `Suspect` events (where measured): evidence past the threshold that never
    /// isolated a joint, or did so later.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sequential_suspects: Option<u64>,
    /// Raises by the network on the sequential test's statistics, the daemon's default
    /// (where measured).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) network_sequential_false: Option<u64>,
}

/// Runs healthy emulation for `hours`.
pub fn healthy(setup: &Setup, hours: f64, seed: u64) -> HealthyResult {
    let run_s = 600.0;
    let n = ((hours * 3600.0) / run_s).ceil().max(1.0) as usize;
    let results = jointwatch_util::parallel::run_indexed(setup.threads, n, |i| {
        let mut emu = emulator(
            setup,
            STUDY_SEED_BASE + 50_000_000 + seed * 10_000 + i as u64,
            vec![],
        );
        let [net, glrt] = engines(setup);
        let ungated = engine(setup, Detector::NetworkUngated);
        let mut eng = [
            net,
            glrt,
            ungated,
            engine(setup, Detector::Sequential),
            engine(setup, Detector::NetworkSequential),
        ];
        let mut counts = [0u64; 7];
        let mut seq = 0;
        loop {
            let f = emu.next_frame();
            if f.t_s >= run_s {
                break;
            }
            let (s, t_ns) = sample(&f, seq);
            seq += 1;
            counts[0] += 1;
            let mut suspects = 0;
            for (k, e) in eng.iter_mut().enumerate() {
                let c = &mut counts[k + 1];
                let _ = e.process(&s, t_ns, &mut |ev| match ev.kind() {
                    // A drift warning on a healthy arm is a false event as much as a raise.
                    Some(EventKind::Raised | EventKind::Reassigned | EventKind::Drift) => *c += 1,
                    // The sequential test's own suspicions.
                    Some(EventKind::Suspect) if k == 3 => suspects += 1,
                    _ => {}
                });
            }
            counts[6] += suspects;
        }
        counts
    });
    let sum = |k: usize| results.iter().map(|c| c[k]).sum::<u64>();
    HealthyResult {
        hours: n as f64 * run_s / 3600.0,
        samples: sum(0),
        network_false: sum(1),
        glrt_false: sum(2),
        ungated_false: Some(sum(3)),
        sequential_false: Some(sum(4)),
        sequential_suspects: Some(sum(6)),
        network_sequential_false: Some(sum(5)),
    }
}

/// Commissions a baseline from `seconds` of healthy emulation of the setup's cell.
pub fn commission(
    setup: &Setup,
    seconds: f64,
    seed: u64,
) -> Result<Baseline, jointwatch_detect::baseline::BaselineError> {
    let mut emu = emulator(setup, STUDY_SEED_BASE + 90_000_000 + seed, vec![]);
    let mut rows = Vec::new();
    loop {
        let f = emu.next_frame();
        if f.t_s >= seconds {
            break;
        }
        rows.push(row_from_frame(&f));
    }
    commission::commission(
        &rows,
        &ToUr::IDENTITY,
        &RobotModel::ur10(),
        setup.commission,
        "study commissioning run",
        "-",
    )
}

/// Figures of one detector over a set of runs.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Stats {
    pub runs: usize,
    /// Share of runs in which the right joint was raised within `deadline_s`.
    pub right: f64,
    /// Median latency over those runs, s.
    pub median_latency_s: f64,
    /// 90th percentile latency, s.
    pub p90_latency_s: f64,
    /// Largest latency, s.
    pub max_latency_s: f64,
    /// Share of runs with a wrong-joint raise after the onset.
    pub wrong_raise_runs: f64,
    /// Share of runs whose first raise after the onset named another joint.
    #[serde(default)]
    pub wrong_first_runs: f64,
    /// Share of runs with a `Suspect` event after the onset before the right joint's raise.
    #[serde(default)]
    pub suspected_first_runs: f64,
    /// Median time from onset to the first event that would stop a line (a suspicion or a
    /// raise of any joint), s.
    #[serde(default)]
    pub median_first_event_s: f64,
    /// Median |estimate at raise - truth|, deg.
    pub(crate) median_raise_error_deg: f64,
    /// Share of runs whose refined estimate is within 0.02 deg of the truth.
    pub refined_within_002: f64,
    /// Largest |refined estimate - truth|, deg.
    pub max_refined_error_deg: f64,
}

fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

/// Summarises one detector's runs: the network's, or the reference's.
pub fn stats(runs: &[FaultRun], network: bool, deadline_s: f64) -> Stats {
    stats_by(
        runs,
        |r| if network { r.network } else { r.glrt },
        deadline_s,
    )
}

/// Summarises the sequential test's runs, where every run has it.
pub fn sequential_stats(runs: &[FaultRun], deadline_s: f64) -> Option<Stats> {
    runs.iter()
        .all(|r| r.sequential.is_some())
        .then(|| stats_by(runs, |r| r.sequential.unwrap_or_default(), deadline_s))
}

/// Summarises the runs of the detector `pick` takes.
fn stats_by(runs: &[FaultRun], pick: impl Fn(&FaultRun) -> DetectorRun, deadline_s: f64) -> Stats {
    let lat: Vec<f64> = runs
        .iter()
        .filter_map(|r| pick(r).latency_s)
        .filter(|l| *l <= deadline_s)
        .collect();
    let raise_err: Vec<f64> = runs
        .iter()
        .filter_map(|r| pick(r).raise_estimate_deg.map(|e| (e - r.deg).abs()))
        .collect();
    let refined: Vec<f64> = runs
        .iter()
        .map(|r| {
            pick(r)
                .refined_estimate_deg
                .map_or(f64::INFINITY, |e| (e - r.deg).abs())
        })
        .collect();
    let first_event: Vec<f64> = runs
        .iter()
        .filter_map(|r| {
            let d = pick(r);
            [d.suspect_s, d.latency_s]
                .into_iter()
                .flatten()
                .reduce(f64::min)
        })
        .collect();
    let n = runs.len().max(1) as f64;
    Stats {
        runs: runs.len(),
        right: lat.len() as f64 / n,
        median_latency_s: quantile(&lat, 0.5),
        p90_latency_s: quantile(&lat, 0.9),
        max_latency_s: lat.iter().copied().fold(f64::NAN, f64::max),
        wrong_raise_runs: runs.iter().filter(|r| pick(r).wrong_raises > 0).count() as f64 / n,
        wrong_first_runs: runs.iter().filter(|r| pick(r).wrong_first).count() as f64 / n,
        suspected_first_runs: runs
            .iter()
            .filter(|r| {
                let d = pick(r);
                d.suspect_s
                    .is_some_and(|s| d.latency_s.is_none_or(|l| s < l))
            })
            .count() as f64
            / n,
        median_first_event_s: quantile(&first_event, 0.5),
        median_raise_error_deg: quantile(&raise_err, 0.5),
        refined_within_002: refined.iter().filter(|e| **e <= 0.02).count() as f64 / n,
        max_refined_error_deg: refined.iter().copied().fold(0.0, f64::max),
    }
}
