//! Commissioning: a cell's healthy baseline, learned once from a healthy recording. It holds
//! the arm as this cell has it: the kinematic calibration (the arm's own DH deltas with the
//! camera-to-base and tool registration folded in, [`crate::calib`]), the delay between the
//! pose and the joint streams, each joint's compliance under the load it carries (where the
//! recording varies it), and the residual noise covariance left after them. Against it
//! the detectors test for change: a joint offset is a change from the commissioned state (its
//! joint zeros included), and a camera misregistration, a lagging camera or an arm off its
//! nominal table is not a fault.

use std::path::Path;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::calib::fit::Unexcited;
use crate::calib::{Estimate, FitError, FitOptions, JointTrack, Observation, Scope, fit};
use crate::residual::NoiseModel;
use crate::residual::wander::WanderMeasure;
use jointwatch_feed::FeedRow;
use jointwatch_kin::gravity::gravity_torques;
use jointwatch_kin::{
    EulerPaper, JointConvention, LinkMasses, ModelError, Payload, RobotModel, ToUr,
};

/// The `format` of baseline files.
pub(crate) const FORMAT: &str = "jointwatch-baseline";
/// The version this build writes; it reads this and [`VERSION_RIGID`].
pub(crate) const VERSION: u32 = 3;
/// The version before the joints' compliances (a rigid model; still read).
pub(crate) const VERSION_RIGID: u32 = 2;

/// What the calibration found and how well the recording pinned it down.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationReport {
    /// `full` (the arm's kinematics too) or `registration` (base, tool and delay only).
    pub scope: String,
    /// Every parameter against the starting model, with its standard error where the
    /// recording identifies it on its own.
    pub estimates: Vec<Estimate>,
    /// Groups of parameters no recording can tell apart (held at the starting model; the
    /// group acts as one).
    pub unidentifiable: Vec<Vec<String>>,
    /// Directions the recording identified.
    pub rank: usize,
    /// The most any recording identifies.
    pub structural_rank: usize,
    /// Largest standard deviation of the commissioned model's own error in the recording's
    /// joint ranges, in noise sigmas.
    pub worst_prediction_sd: f64,
    /// Each joint's range of motion in the recording, deg.
    pub(crate) joint_range_deg: [f64; 6],
    /// Levenberg-Marquardt iterations.
    pub(crate) iterations: usize,
    /// Where the joints' loads came from: `torques` (the controller's), `gravity model`
    /// (UR's published link masses with the payload the controller is set to, where the
    /// recording has no torques), or `rigid` (no compliance fitted).
    #[serde(default)]
    pub compliance_load: String,
    /// The joints whose compliance the recording does not excite (held rigid).
    #[serde(default)]
    pub unexcited_compliance: Vec<Unexcited>,
}

/// A cell's healthy baseline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Baseline {
    /// Always `FORMAT`.
    pub format: String,
    /// Format version (`VERSION`).
    pub version: u32,
    /// The model commissioning started from.
    pub kin_model: String,
    /// The recording it came from.
    pub source: String,
    /// SHA-256 of that recording.
    pub source_sha256: String,
    /// Samples used.
    pub samples: usize,
    /// The commissioned arm, in the UR controller's joint convention (the wire's): calibrated
    /// chain, base registration in front, tool registration after the flange.
    pub model: RobotModel,
    /// The pose shows the arm this long before its sample's joint time stamp, ms (the
    /// daemon reads the joints at the pose's instant; negative: the joints lag).
    pub stream_delay_ms: f64,
    /// Standard error of the delay, ms.
    pub stream_delay_se_ms: Option<f64>,
    /// Residual noise after the calibration.
    pub noise: NoiseModel,
    /// Residual RMS per axis against the starting model (mm, deg).
    pub rms_before: [f64; 6],
    /// Residual RMS per axis against the commissioned one.
    pub rms_after: [f64; 6],
    /// The calibration's parameters and conditioning.
    pub calibration: CalibrationReport,
    /// How far a healthy joint's offset fitted over 2 s wanders where the calibration was not
    /// fitted (the largest bias, deg): it sets the smallest offset the sequential test tunes
    /// a statistic to ([`crate::residual::wander`]). Absent in baselines made before it was
    /// measured (the test then starts at 0.025 deg, as it did).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wander: Option<WanderMeasure>,
}

/// Why commissioning failed or a baseline cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    /// The recording has no joint angles.
    #[error(
        "the recording has no q1_deg..q6_deg columns: commissioning compares the pose with the model at the reported joints"
    )]
    NoJoints,
    /// The recording has faulty rows.
    #[error("the recording has {0} rows labelled faulty; commission from a healthy recording")]
    Faulty(usize),
    /// The recording does not serve.
    #[error(transparent)]
    Fit(#[from] FitError),
    /// The starting model does not serve.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// File problems.
    #[error("baseline {path}: {message}")]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// How to commission.
#[derive(Debug, Clone, Copy)]
pub struct CommissionOptions {
    /// What the fit may move.
    pub scope: Scope,
    /// Whether to estimate the stream delay.
    pub delay: bool,
    /// Whether to fit the joints' compliances (with [`Scope::Full`]).
    pub compliance: bool,
}

impl Default for CommissionOptions {
    fn default() -> Self {
        CommissionOptions {
            scope: Scope::Full,
            delay: true,
            compliance: true,
        }
    }
}

/// Gravity's torque on each joint of `model` (UR convention) at a row's joints `q_ur`: minus
/// the drives' torques where the controller reported them, else the gravity model of UR's
/// published link masses carrying the payload the controller is set to (none where the row
/// does not say).
pub(crate) fn joint_load(row: &FeedRow, q_ur: &[f64; 6], model: &RobotModel) -> [f64; 6] {
    match row.signals.torques_nm {
        Some(t) => t.map(|v| -v),
        None => gravity_torques(
            &model.frames(q_ur),
            &LinkMasses::ur10(),
            &row.signals.payload.unwrap_or(Payload::NONE),
        ),
    }
}

/// A feed row's measured pose, its joints carrying `load_nm`.
pub(crate) fn observation(row: &FeedRow, load_nm: [f64; 6]) -> Observation {
    Observation {
        load_nm,
        t_s: row.t_s,
        position: Vector3::new(row.pose[0], row.pose[1], row.pose[2]),
        rotation: EulerPaper {
            roll_deg: row.pose[3],
            pitch_deg: row.pose[4],
            yaw_deg: row.pose[5],
        }
        .to_rotation(),
    }
}

impl Baseline {
    /// Reads a baseline file.
    pub fn load(path: &Path) -> Result<Self, BaselineError> {
        let text =
            jointwatch_util::files::read_text_bounded(path).map_err(|e| BaselineError::File {
                path: path.display().to_string(),
                message: e.to_string(),
            })?;
        Self::from_json(&text, &path.display().to_string())
    }

    /// Reads and checks a baseline from its JSON text; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Self, BaselineError> {
        let err = |message: String| BaselineError::File {
            path: origin.to_string(),
            message,
        };
        let head: serde_json::Value = serde_json::from_str(text).map_err(|e| err(e.to_string()))?;
        let (format, version) = (head["format"].as_str(), head["version"].as_u64());
        let readable = [VERSION, VERSION_RIGID].map(|v| Some(u64::from(v)));
        if format != Some(FORMAT) || !readable.contains(&version) {
            return Err(err(format!(
                "format {format:?} version {version:?} is not {FORMAT} version {VERSION}{}",
                if version == Some(1) {
                    " (version 1 held only a registration correction: commission the cell again)"
                } else {
                    ""
                }
            )));
        }
        let b: Baseline = serde_json::from_value(head).map_err(|e| err(e.to_string()))?;
        b.model
            .validate()
            .map_err(|e| err(format!("its model: {e}")))?;
        if b.model.joint_convention().ok() != Some(JointConvention::Ur) {
            return Err(err(
                "its model does not take the UR controller's joint convention".into(),
            ));
        }
        if b.noise.information().is_none() {
            return Err(err("the noise covariance is singular".into()));
        }
        if !(b.stream_delay_ms.is_finite()
            && b.stream_delay_ms.abs() <= crate::calib::fit::MAX_DELAY_MS)
        {
            return Err(err(format!(
                "stream_delay_ms {} is out of range",
                b.stream_delay_ms
            )));
        }
        Ok(b)
    }

    /// Writes it as JSON.
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        std::fs::write(
            path,
            serde_json::to_string_pretty(self).expect("serialises") + "\n",
        )
    }

    /// Calibrates `start` (the UR controller's convention) on `with_q` (healthy rows with
    /// joints in `rows_to_ur`'s source convention): the baseline, its wander not measured
    /// (commissioning measures it: [`crate::commission`]), and the joints' track it
    /// read, in the UR controller's convention. The model's error where the arm works may
    /// reach `max_prediction_sd` noise sigmas
    /// (`crate::calib::fit::PREDICTION_SD_LIMIT` to commission).
    // Long (84 lines): builds the fit's observations and joint track, runs the fit, then fills
    // the baseline's fields from it; that struct literal is about half the lines
    pub fn calibrate(
        with_q: &[&FeedRow],
        rows_to_ur: &ToUr,
        start: &RobotModel,
        opts: CommissionOptions,
        max_prediction_sd: f64,
        (source, sha256): (&str, &str),
    ) -> Result<(Self, JointTrack), BaselineError> {
        let obs: Vec<Observation> = with_q
            .iter()
            .map(|r| {
                let q_ur = rows_to_ur.apply(&r.q.expect("filtered"));
                observation(r, joint_load(r, &q_ur, start))
            })
            .collect();
        let heaviest_payload = with_q
            .iter()
            .filter_map(|r| r.signals.payload)
            .max_by(|a, b| a.mass_kg.total_cmp(&b.mass_kg))
            .unwrap_or(Payload::NONE);
        let torques = with_q.iter().all(|r| r.signals.torques_nm.is_some());
        let track = JointTrack::new(
            with_q
                .iter()
                .map(|r| {
                    (
                        r.joints_t_s.unwrap_or(r.t_s),
                        rows_to_ur.apply(&r.q.expect("filtered")),
                    )
                })
                .collect(),
        );
        let compliance = opts.compliance && opts.scope == Scope::Full;
        let f = fit(
            start,
            &obs,
            &track,
            FitOptions {
                scope: opts.scope,
                delay: opts.delay,
                compliance,
                heaviest_payload,
                max_prediction_sd,
            },
        )?;
        let mut model = f.model;
        model.name = format!("{} commissioned", start.name);
        model.description = format!("commissioned from {source} (sha256 {sha256})");
        let baseline = Baseline {
            format: FORMAT.into(),
            version: VERSION,
            kin_model: start.name.clone(),
            source: source.into(),
            source_sha256: sha256.into(),
            samples: f.used,
            model,
            stream_delay_ms: f.delay_ms,
            stream_delay_se_ms: f.delay_se_ms,
            noise: f.noise,
            rms_before: f.rms_before,
            rms_after: f.rms_after,
            calibration: CalibrationReport {
                scope: match opts.scope {
                    Scope::Full => "full".into(),
                    Scope::Registration => "registration".into(),
                },
                estimates: f.estimates,
                unidentifiable: f.structural_groups,
                rank: f.rank,
                structural_rank: f.structural_rank,
                worst_prediction_sd: f.worst_prediction_sd,
                joint_range_deg: f.joint_range_deg,
                iterations: f.iterations,
                compliance_load: match (compliance, torques) {
                    (false, _) => "rigid".into(),
                    (true, true) => "torques".into(),
                    (true, false) => "gravity model".into(),
                },
                unexcited_compliance: f.unexcited_compliance,
            },
            wander: None,
        };
        Ok((baseline, track))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use jointwatch_kin::FrameSpec;
    use jointwatch_rig::emulator::row_from_frame;
    use jointwatch_rig::emulator::{CellSpec, Emulator, EmulatorConfig, Program};

    #[test]
    fn learns_a_base_yaw_misregistration_and_the_noise_and_round_trips() {
        let model = RobotModel::ur10();
        let cfg = EmulatorConfig {
            cell: CellSpec {
                camera_error: FrameSpec {
                    xyz_mm: [0.0; 3],
                    rotvec_deg: [0.0, 0.0, 0.2],
                },
                ..CellSpec::default()
            },
            ..EmulatorConfig::realistic(model.clone(), 120.0, 4)
        };
        let mut e = Emulator::new(cfg, Program::random(&model, 4, 60.0)).unwrap();
        let rows: Vec<FeedRow> = (0..120 * 120)
            .map(|_| row_from_frame(&e.next_frame()))
            .collect();
        let b = crate::commission::commission(
            &rows,
            &ToUr::IDENTITY,
            &model,
            CommissionOptions::default(),
            "mem",
            "00",
        )
        .unwrap();
        // The yaw sits with joint 1's zero in one unidentifiable group: the model as a whole
        // turns by 0.2 deg about the base's z axis.
        let q = [10.0, -80.0, 70.0, -60.0, 80.0, 20.0];
        let (a, m) = (model.fk(&q), b.model.fk(&q));
        let turn = jointwatch_kin::rotation::rotation_log_deg(&m.rotation, &a.rotation);
        assert!((turn.z - 0.2).abs() < 0.01, "{turn}");
        assert!(
            b.rms_after[5] < b.rms_before[5] / 2.0,
            "{:?} -> {:?}",
            b.rms_before,
            b.rms_after
        );
        // The remaining noise is the emulator's: about 0.05 deg per rotation axis.
        let sd = b.noise.covariance[5][5].sqrt();
        assert!(sd > 0.04 && sd < 0.06, "{sd}");
        assert!(b.stream_delay_ms.abs() < 0.1, "{}", b.stream_delay_ms);
        let dir = std::env::temp_dir().join(format!("jw-baseline-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("b.json");
        b.save(&path).unwrap();
        assert_eq!(Baseline::load(&path).unwrap(), b);
        let mut v1: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        v1["version"] = 1.into();
        std::fs::write(&path, v1.to_string()).unwrap();
        let e = Baseline::load(&path).unwrap_err().to_string();
        assert!(e.contains("commission the cell again"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
