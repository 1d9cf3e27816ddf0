//! `study shift`: a production shift on a real arm. Each cell runs one production cycle (a
//! pick-and-place that alternates 0 and 5 kg every move) from a cold start, continuously, for
//! hours; it is commissioned cold on its first minutes first. The arm bends under its load,
//! carries the payload and warms; fault episodes (an offset on one joint that appears and is
//! later removed, as by a repair) come at seeded random times through the shift. The network
//! (on the sequential test's statistics, as the daemon runs it by default) and the GLRT see
//! the same samples through the daemon's engine. What is measured: whether the
//! first event of each episode names the right joint within 1 s, the latency against the rigid
//! cell's (same program, same episodes, same noise), and every event raised outside an episode.

use rand::rngs::ChaCha8Rng;
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use serde::Serialize;

use super::{DetectorRun, FaultRun, STUDY_SEED_BASE, Setup, Stats, engine, sample, stats};
use jointwatch_detect::baseline::{Baseline, BaselineError};
use jointwatch_detect::commission;
use jointwatch_detect::engine::{Detector, RobotEngine};
use jointwatch_ipc::{EventKind, FaultEvent};
use jointwatch_kin::gravity::compliance_deg_per_knm;
use jointwatch_kin::{RobotModel, ToUr};
use jointwatch_rig::emulator::{
    Emulator, EmulatorConfig, FaultSpec, OrientationSource, Program, row_from_frame,
};
use jointwatch_rig::sensors::imu::ImuNoise;

pub mod cells;
pub mod report;

pub use cells::{ShiftCell, cells};

/// Offsets of the fault episodes, deg.
pub const SIZES: [f64; 4] = [0.1, 0.25, 0.5, 1.0];
/// How long an episode's offset stays before it is removed, s.
pub(crate) const EPISODE_S: f64 = 20.0;
/// After a repair, events in this many seconds are counted apart (still false events).
pub(crate) const AFTER_REPAIR_S: f64 = 2.0;
/// Moves in the production cycle.
pub(crate) const CYCLE_MOVES: usize = 12;
/// The production program's peak joint speed, deg/s.
pub(crate) const CYCLE_SPEED_DEG_S: f64 = 60.0;
/// The least time between two episodes' onsets, s.
pub(crate) const MIN_SLOT_S: f64 = 45.0;
/// Minutes between two points of the growth figure.
const GROWTH_EVERY_S: f64 = 60.0;

/// How long and how many.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ShiftSettings {
    /// Hours of each shift.
    pub hours: f64,
    /// Fault episodes in each shift.
    pub episodes: usize,
    /// Seconds of the production program each cell is commissioned from.
    pub commission_s: f64,
    /// Seed of the program, the episodes and the noise.
    pub seed: u64,
}

/// Why the study cannot run.
#[derive(Debug, thiserror::Error)]
pub enum ShiftError {
    /// The shift is too short for its episodes.
    #[error(
        "{episodes} episodes in a {hours} h shift leave {slot_s:.0} s between onsets; at least {MIN_SLOT_S} s are needed (fewer --episodes or more --hours)"
    )]
    TooShort {
        /// Episodes asked for.
        episodes: usize,
        /// Hours asked for.
        hours: f64,
        /// Seconds between onsets they leave.
        slot_s: f64,
    },
    /// A cell could not be commissioned.
    #[error("commissioning cell '{cell}': {source}")]
    Commission {
        cell: &'static str,
        /// Why.
        source: BaselineError,
    },
}

/// The shift's fault episodes: sizes and joints in turn (signs alternating), shuffled by the
/// seed, one onset at a random time in each slot of the shift.
pub fn episodes(s: &ShiftSettings) -> Result<Vec<FaultSpec>, ShiftError> {
    let duration_s = s.hours * 3600.0;
    let slot_s = duration_s / s.episodes.max(1) as f64;
    if slot_s < MIN_SLOT_S || !slot_s.is_finite() {
        return Err(ShiftError::TooShort {
            episodes: s.episodes,
            hours: s.hours,
            slot_s,
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(STUDY_SEED_BASE + 70_000_000 + s.seed);
    let mut kinds: Vec<(u8, f64)> = (0..s.episodes)
        .map(|k| {
            let deg = SIZES[k % SIZES.len()];
            let joint = (k / SIZES.len()) % 6 + 1;
            let sign = if (k / (SIZES.len() * 6)) % 2 == 1 {
                -1.0
            } else {
                1.0
            };
            (joint as u8, sign * deg)
        })
        .collect();
    kinds.shuffle(&mut rng);
    Ok(kinds
        .into_iter()
        .enumerate()
        .map(|(k, (joint, deg))| {
            // Onsets leave the slot's first 20 s healthy and the episode ends 5 s before the
            // next slot.
            let room = slot_s - 25.0 - EPISODE_S;
            let at_s = k as f64 * slot_s + 20.0 + rng.random_range(0.0..1.0) * room;
            FaultSpec {
                joint,
                deg,
                at_s,
                until_s: Some(at_s + EPISODE_S),
                ramp_s: 0.0,
            }
        })
        .collect())
}

/// The production program of a run (the same for every cell of a run).
fn production(seed: u64) -> Program {
    Program::cycle(
        &RobotModel::ur10(),
        STUDY_SEED_BASE + 80_000_000 + seed,
        CYCLE_SPEED_DEG_S,
        CYCLE_MOVES,
    )
}

fn emulator(setup: &Setup, seed: u64, noise_seed: u64, faults: Vec<FaultSpec>) -> Emulator {
    let cfg = EmulatorConfig {
        model: RobotModel::ur10(),
        rate_hz: setup.rate_hz,
        optical: setup.optical,
        imu: ImuNoise::default(),
        orientation: OrientationSource::Optical,
        faults,
        seed: noise_seed,
        cell: setup.cell.clone(),
    };
    Emulator::new(cfg, production(seed)).expect("the study's cells are valid")
}

/// What commissioning found on one cell.
#[derive(Debug, Clone, Serialize)]
pub struct ShiftCommissioned {
    /// Wall time of the fit, s.
    pub seconds: f64,
    /// Residual RMS after commissioning (x, y, z mm; rx, ry, rz deg).
    pub rms_after: [f64; 6],
    /// Each joint's compliance fitted, deg/kNm (absent: a rigid fit).
    pub compliance_deg_per_knm: Option<[f64; 6]>,
    /// The arm's true compliance, deg/kNm.
    pub(crate) true_compliance_deg_per_knm: [f64; 6],
    /// What the fit took the loads from.
    pub compliance_load: String,
    /// Joints whose compliance the recording did not excite.
    pub(crate) unexcited: Vec<usize>,
}

/// One detector over one shift.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ShiftDetector {
    /// Events raised outside every episode.
    pub false_events: u64,
    /// Of those, in the [`AFTER_REPAIR_S`] after a repair.
    pub(crate) after_repair: u64,
    /// When (s into the shift) and on which joint, the first [`FALSE_EVENTS_KEPT`] of them.
    pub(crate) false_at: Vec<(f64, u8)>,
}

/// False events kept in a result with their time and joint.
pub(crate) const FALSE_EVENTS_KEPT: usize = 20;

/// One cell's shift.
#[derive(Debug, Clone, Serialize)]
pub struct ShiftResult {
    pub cell: ShiftCell,
    /// Its commissioning.
    pub commissioned: ShiftCommissioned,
    /// Each episode as seen by both detectors (latency only when the first event named the
    /// right joint).
    pub episodes: Vec<FaultRun>,
    /// The network's false events.
    pub network: ShiftDetector,
    /// The reference's.
    pub glrt: ShiftDetector,
    /// Hours of healthy running (the shift less its episodes).
    pub healthy_hours: f64,
    /// Samples processed.
    pub samples: u64,
    /// (minute, true growth ppm, growth tracked by the network's engine ppm), once a minute.
    pub growth_ppm: Vec<(f64, f64, f64)>,
    /// On a warming cell: a step held through the warm-up.
    pub held: Option<HeldStep>,
    /// Wall time of the shift, s.
    pub seconds: f64,
}

impl ShiftResult {
    /// Figures of one detector over the episodes of size `deg` (all sizes: `None`).
    pub fn stats(&self, network: bool, deg: Option<f64>) -> Stats {
        let runs: Vec<FaultRun> = self
            .episodes
            .iter()
            .filter(|e| deg.is_none_or(|d| (e.deg.abs() - d).abs() < 1e-9))
            .copied()
            .collect();
        stats(&runs, network, 1.0)
    }
}

/// Commissions the cell on the first `seconds` of its production program, cold.
fn commission(
    setup: &Setup,
    cell: &ShiftCell,
    s: &ShiftSettings,
) -> Result<(Baseline, f64), ShiftError> {
    let mut emu = emulator(setup, s.seed, STUDY_SEED_BASE + 91_000_000 + s.seed, vec![]);
    let mut rows = Vec::new();
    loop {
        let f = emu.next_frame();
        if f.t_s >= s.commission_s {
            break;
        }
        rows.push(row_from_frame(&f));
    }
    let started = std::time::Instant::now();
    let b = commission::commission(
        &rows,
        &ToUr::IDENTITY,
        &RobotModel::ur10(),
        setup.commission,
        "study shift commissioning run",
        "-",
    )
    .map_err(|source| ShiftError::Commission {
        cell: cell.name,
        source,
    })?;
    Ok((b, started.elapsed().as_secs_f64()))
}

/// Where one detector stands in the shift.
#[derive(Default)]
struct Tally {
    runs: Vec<DetectorRun>,
    counts: ShiftDetector,
}

impl Tally {
    /// The refined estimate of `joint`, deg, at `t_s`.
    fn estimate(&mut self, t_s: f64, joint: u8, deg: f64, current: Option<(usize, &FaultSpec)>) {
        if let Some((k, e)) = current
            && t_s <= e.until_s.unwrap_or(f64::INFINITY)
            && joint == e.joint
        {
            let r = &mut self.runs[k];
            r.refined_estimate_deg = r.refined_estimate_deg.or(deg.is_finite().then_some(deg));
        }
    }

    /// One raise of `joint` at `t_s` with its offset estimate `deg`; `current` is the episode
    /// in progress or the last one.
    fn raised(&mut self, t_s: f64, joint: u8, deg: f64, current: Option<(usize, &FaultSpec)>) {
        match current {
            Some((k, e)) if t_s >= e.at_s && t_s <= e.until_s.unwrap_or(f64::INFINITY) => {
                let r = &mut self.runs[k];
                let first = r.latency_s.is_none() && r.wrong_raises == 0;
                if joint == e.joint {
                    if first {
                        r.latency_s = Some(t_s - e.at_s);
                        r.raise_estimate_deg = deg.is_finite().then_some(deg);
                    }
                } else {
                    r.wrong_raises += 1;
                    r.first_wrong_joint.get_or_insert(joint);
                }
            }
            Some((_, e)) => {
                self.false_event(t_s, joint);
                let until = e.until_s.unwrap_or(f64::INFINITY);
                if t_s > until && t_s <= until + AFTER_REPAIR_S {
                    self.counts.after_repair += 1;
                }
            }
            None => self.false_event(t_s, joint),
        }
    }

    fn false_event(&mut self, t_s: f64, joint: u8) {
        self.counts.false_events += 1;
        if self.counts.false_at.len() < FALSE_EVENTS_KEPT {
            self.counts.false_at.push((t_s, joint));
        }
    }
}

/// Runs one cell's shift.
// Long (92 lines): commission, then one drive whose callbacks write the tallies and growth
// series it then assembles into the result; mostly the result's fields
pub fn run_cell(
    base: &Setup,
    cell: ShiftCell,
    s: ShiftSettings,
) -> Result<ShiftResult, ShiftError> {
    let faults = episodes(&s)?;
    let mut setup = base.clone();
    setup.optical = cell.optical;
    setup.cell = cell.cell.clone();
    let (baseline, fit_s) = commission(&setup, &cell, &s)?;
    let commissioned = ShiftCommissioned {
        seconds: fit_s,
        rms_after: baseline.rms_after,
        compliance_deg_per_knm: baseline.model.compliance_deg_per_knm,
        true_compliance_deg_per_knm: cell.cell.mechanics.stiffness_nm_per_rad.map(|k| {
            if k > 0.0 {
                compliance_deg_per_knm(k)
            } else {
                0.0
            }
        }),
        compliance_load: baseline.calibration.compliance_load.clone(),
        unexcited: baseline
            .calibration
            .unexcited_compliance
            .iter()
            .map(|u| u.joint)
            .collect(),
    };
    setup.baseline = Some(baseline);
    let started = std::time::Instant::now();
    let duration_s = s.hours * 3600.0;
    let mut tally: [Tally; 2] = std::array::from_fn(|_| Tally {
        runs: vec![DetectorRun::default(); faults.len()],
        ..Tally::default()
    });
    let warm = cell.cell.mechanics.warmup;
    let mut growth_ppm = Vec::new();
    let samples = drive(
        &setup,
        &s,
        &faults,
        duration_s,
        &mut |k, t_s, ev| {
            // The episode in progress, or the last one begun.
            let current = faults.partition_point(|e| e.at_s <= t_s).checked_sub(1);
            let (joint, episode) = (ev.joint as u8, current.map(|k| (k, &faults[k])));
            match ev.kind() {
                Some(EventKind::Raised | EventKind::Reassigned) => {
                    tally[k].raised(t_s, joint, ev.offset_deg, episode)
                }
                Some(EventKind::Estimate) => tally[k].estimate(t_s, joint, ev.offset_deg, episode),
                _ => {}
            }
        },
        &mut |t_s, eng| {
            let truth = warm.rise_at(t_s) * warm.growth_per_k;
            let tracked = eng[0].tracked_nuisance().map_or(f64::NAN, |n| n.growth);
            growth_ppm.push((t_s / 60.0, 1e6 * truth, 1e6 * tracked));
        },
    );
    let seconds = started.elapsed().as_secs_f64();
    let held = Some(held_step(&setup, &s));
    let [net, glrt] = tally;
    let episodes_s: f64 = faults
        .iter()
        .map(|e| EPISODE_S.min(duration_s - e.at_s))
        .sum();
    Ok(ShiftResult {
        episodes: faults
            .iter()
            .zip(net.runs.iter().zip(&glrt.runs))
            .map(|(e, (n, g))| FaultRun {
                joint: e.joint,
                deg: e.deg,
                onset_s: e.at_s,
                network: *n,
                glrt: *g,
                sequential: None,
            })
            .collect(),
        network: net.counts,
        glrt: glrt.counts,
        healthy_hours: (duration_s - episodes_s) / 3600.0,
        samples,
        growth_ppm,
        held,
        seconds,
        commissioned,
        cell,
    })
}

/// Runs the cell's production program from a cold start for `duration_s` with `faults`
/// through both detectors (network first): each event goes to `on_event` with the
/// detector's index and the sample's time, and `on_minute` sees the engines once a minute.
/// Returns the samples processed.
fn drive(
    setup: &Setup,
    s: &ShiftSettings,
    faults: &[FaultSpec],
    duration_s: f64,
    on_event: &mut dyn FnMut(usize, f64, &FaultEvent),
    on_minute: &mut dyn FnMut(f64, &[RobotEngine; 2]),
) -> u64 {
    let noise_seed = STUDY_SEED_BASE + 92_000_000 + s.seed;
    let mut emu = emulator(setup, s.seed, noise_seed, faults.to_vec());
    // The network as the daemon runs it by default (on the sequential test's statistics),
    // and the reference.
    let mut eng = [Detector::NetworkSequential, Detector::Glrt].map(|d| engine(setup, d));
    let (mut seq, mut next_minute_s) = (0u64, 0.0);
    loop {
        let f = emu.next_frame();
        if f.t_s >= duration_s {
            return seq;
        }
        let (smp, t_ns) = sample(&f, seq);
        seq += 1;
        for (k, e) in eng.iter_mut().enumerate() {
            let _ = e.process(&smp, t_ns, &mut |ev| on_event(k, f.t_s, &ev));
        }
        if f.t_s >= next_minute_s {
            next_minute_s += GROWTH_EVERY_S;
            on_minute(f.t_s, &eng);
        }
    }
}

/// The held step's offset, deg, joint, onset (s from the cold start) and length, s.
pub(crate) const HELD_STEP: (f64, u8, f64, f64) = (0.1, 3, 120.0, 3600.0);

/// What one detector did with a step held through the warm-up.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Held {
    /// When the step was first raised (s after its onset), and on which joint.
    pub first: Option<(f64, u8)>,
    /// When it was first raised on its own joint, s after its onset.
    pub(crate) on_joint_s: Option<f64>,
    /// Clears after that while the step was there.
    pub clears: u32,
    /// Raises of another joint after that.
    pub(crate) other_raises: u32,
    /// The last refined estimate of the step, deg.
    pub(crate) last_estimate_deg: Option<f64>,
}

impl Held {
    /// Raised on its joint and held there to the end.
    pub fn held(&self) -> bool {
        self.on_joint_s.is_some() && self.clears == 0 && self.other_raises == 0
    }
}

/// A step held through the warm-up (the arm grows while the fault is raised and the growth
/// tracking frozen): raised once on its joint and held, or not.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct HeldStep {
    /// Offset, deg.
    pub deg: f64,
    pub joint: u8,
    /// Onset, s from the cold start.
    pub onset_s: f64,
    /// How long it was held, s.
    pub(crate) held_s: f64,
    pub network: Held,
    /// The reference.
    pub glrt: Held,
}

/// Runs [`HELD_STEP`] on the cell from a cold start.
fn held_step(setup: &Setup, s: &ShiftSettings) -> HeldStep {
    let (deg, joint, onset_s, held_s) = HELD_STEP;
    let fault = FaultSpec::step(joint, deg, onset_s);
    let mut held = [Held::default(); 2];
    drive(
        setup,
        s,
        &[fault],
        onset_s + held_s,
        &mut |k, t_s, ev| {
            let h = &mut held[k];
            let on_joint = ev.joint == u32::from(joint);
            let since = t_s - onset_s;
            match ev.kind() {
                _ if since < 0.0 => {}
                Some(EventKind::Raised | EventKind::Reassigned) => {
                    h.first.get_or_insert((since, ev.joint as u8));
                    match (on_joint, h.on_joint_s) {
                        (true, None) => h.on_joint_s = Some(since),
                        (false, Some(_)) => h.other_raises += 1,
                        _ => {}
                    }
                }
                Some(EventKind::Cleared) if h.on_joint_s.is_some() => h.clears += 1,
                Some(EventKind::Estimate) if on_joint && ev.offset_deg.is_finite() => {
                    h.last_estimate_deg = Some(ev.offset_deg);
                }
                _ => {}
            }
        },
        &mut |_, _| {},
    );
    let [network, glrt] = held;
    HeldStep {
        deg,
        joint,
        onset_s,
        held_s,
        network,
        glrt,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn episodes_cover_every_size_and_joint_and_never_overlap() {
        let s = ShiftSettings {
            hours: 8.0,
            episodes: 48,
            commission_s: 120.0,
            seed: 4,
        };
        let e = episodes(&s).unwrap();
        assert_eq!(e.len(), 48);
        for deg in SIZES {
            for j in 1..=6 {
                let n = e
                    .iter()
                    .filter(|f| f.joint == j && (f.deg.abs() - deg).abs() < 1e-12)
                    .count();
                assert_eq!(n, 2, "joint {j}, {deg} deg");
            }
        }
        for w in e.windows(2) {
            assert!(w[0].until_s.unwrap() + 5.0 <= w[1].at_s, "{w:?}");
        }
        assert!(e[0].at_s >= 20.0 && e[47].until_s.unwrap() <= 8.0 * 3600.0);
        assert_eq!(e, episodes(&s).unwrap());
        let short = ShiftSettings { hours: 0.1, ..s };
        assert!(matches!(episodes(&short), Err(ShiftError::TooShort { .. })));
    }
}
