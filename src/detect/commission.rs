//! Commissioning a cell from a healthy recording: the calibration ([`Baseline::calibrate`])
//! and what it leaves of each joint's wander where it was not fitted
//! ([`crate::residual::wander`]): the recording's halves each calibrated on its own
//! and run, as the engine would see it (the joints at each pose's instant, bent by the
//! commissioned compliances), through the other half, each joint's offset fitted over 2-s
//! blocks. On its own samples a calibration has absorbed part of the bias it would show
//! elsewhere.

use crate::baseline::{Baseline, BaselineError, CommissionOptions, observation};
use crate::calib::JointTrack;
use crate::calib::fit::PREDICTION_SD_LIMIT;
use crate::engine::residual_state::ResidualState;
use crate::engine::sample::Measurement;
use crate::residual::wander::{Wander, WanderMeasure};
use jointwatch_feed::FeedRow;
use jointwatch_kin::{RobotModel, ToUr};

/// The shortest recording whose wander is measured, s: each half must calibrate on its own.
pub const MIN_CROSS_S: f64 = 60.0;

/// The most a half's model error may reach where the arm works, noise sigmas: half a
/// recording pins the model down less well than the whole (its error then shows as wander,
/// which only keeps more of the smallest sizes off).
const HALF_PREDICTION_SD: f64 = 1.0;

/// Commissions from the healthy rows of a recording whose joints are in `rows_to_ur`'s
/// source convention, starting from `start` (any convention; the baseline's model takes the
/// UR controller's). A recording shorter than [`MIN_CROSS_S`] gives a baseline without its
/// wander (the sequential test then keeps to its sizes from 0.025 deg).
pub fn commission(
    rows: &[FeedRow],
    rows_to_ur: &ToUr,
    start: &RobotModel,
    opts: CommissionOptions,
    source: &str,
    sha256: &str,
) -> Result<Baseline, BaselineError> {
    let faulty = rows
        .iter()
        .filter(|r| r.label.is_some_and(|l| l != 0))
        .count();
    if faulty > 0 {
        return Err(BaselineError::Faulty(faulty));
    }
    let with_q: Vec<&FeedRow> = rows.iter().filter(|r| r.q.is_some()).collect();
    if with_q.is_empty() {
        return Err(BaselineError::NoJoints);
    }
    let start = start.in_ur_convention()?;
    let (mut baseline, track) = Baseline::calibrate(
        &with_q,
        rows_to_ur,
        &start,
        opts,
        PREDICTION_SD_LIMIT,
        (source, sha256),
    )?;
    baseline.wander = cross_wander(&with_q, rows_to_ur, &start, opts, &track);
    Ok(baseline)
}

/// Each half calibrated and measured on the other; the larger per joint. `None` on a
/// recording too short to halve, or where a half does not calibrate.
fn cross_wander(
    with_q: &[&FeedRow],
    rows_to_ur: &ToUr,
    start: &RobotModel,
    opts: CommissionOptions,
    track: &JointTrack,
) -> Option<WanderMeasure> {
    let (first, last) = (with_q.first()?.t_s, with_q.last()?.t_s);
    if last - first < MIN_CROSS_S {
        return None;
    }
    let half = with_q.partition_point(|r| r.t_s < 0.5 * (first + last));
    let (a, b) = with_q.split_at(half);
    let mut wander = WanderMeasure::NONE;
    for (fitted, measured) in [(a, b), (b, a)] {
        let (half_baseline, _) = Baseline::calibrate(
            fitted,
            rows_to_ur,
            start,
            opts,
            HALF_PREDICTION_SD,
            ("", ""),
        )
        .ok()?;
        let w = measure(&half_baseline, measured, track)?;
        for j in 0..6 {
            wander.largest_deg[j] = wander.largest_deg[j].max(w.largest_deg[j]);
        }
    }
    Some(wander)
}

/// The wander of `rows` (healthy, with joints) seen through `baseline`, the joints read from
/// `track` (the UR controller's convention); `None` when the baseline's noise cannot whiten
/// them.
fn measure(baseline: &Baseline, rows: &[&FeedRow], track: &JointTrack) -> Option<WanderMeasure> {
    let mut state =
        ResidualState::new(&baseline.kin_model, 1, &baseline.noise, Some(baseline)).ok()?;
    let mut wander = Wander::measuring();
    let mut hint = 0;
    for (seq, row) in rows.iter().enumerate() {
        // The pose shows the arm `stream_delay_ms` before its joints' stamp.
        let Some((q, _)) = track.at(row.t_s - 1e-3 * baseline.stream_delay_ms, &mut hint) else {
            continue;
        };
        let t_ns = (row.t_s.max(0.0) * 1e9) as u64;
        let pose = observation(row, [0.0; 6]);
        let m = Measurement {
            seq: seq as u64,
            sensor_time_ns: t_ns,
            publish_time_ns: t_ns,
            position: pose.position,
            rotation: pose.rotation,
            joints: Some(q),
            joints_time_ns: t_ns,
            torques_nm: row.signals.torques_nm,
            payload: row.signals.payload,
            temperatures_c: row.signals.temperatures_c,
        };
        if let Some((p, _)) = state.push(&m) {
            wander.take(&p, t_ns);
        }
    }
    wander.count_waiting();
    Some(wander.measure())
}

#[cfg(test)]
mod tests {
    use super::*;
    use jointwatch_rig::emulator::{Emulator, EmulatorConfig, Program, row_from_frame};

    /// A rigid arm's calibration leaves each joint's 2-s fit within a few thousandths of a
    /// degree where it was not fitted; measured, and more than nothing (a calibration is
    /// never exact), below 0.01 deg on every joint.
    #[test]
    fn commissioning_a_rigid_arm_measures_a_small_wander() {
        let model = RobotModel::ur10();
        let cfg = EmulatorConfig::realistic(model.clone(), 250.0, 11);
        let mut e = Emulator::new(cfg, Program::random(&model, 11, 60.0)).unwrap();
        let rows: Vec<FeedRow> = (0..250 * 120)
            .map(|_| row_from_frame(&e.next_frame()))
            .collect();
        let opts = CommissionOptions {
            compliance: false,
            ..CommissionOptions::default()
        };
        let b = commission(&rows, &ToUr::IDENTITY, &model, opts, "mem", "00").unwrap();
        let w = b.wander.expect("measured");
        assert!(w.largest_deg.iter().any(|&d| d > 0.0), "{w:?}");
        assert!(w.largest_deg.iter().all(|&d| d < 0.01), "{w:?}");
    }
}
