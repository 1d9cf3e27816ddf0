//! Commissioning: a cell's healthy baseline, learned once from a healthy recording. It holds the
//! residual camera-to-base registration (a correction in front of the model) and tool
//! registration (a correction after the flange), fitted by damped Gauss-Newton, and the residual
//! noise covariance left after them. Against it the detectors test for change: without it a
//! small camera-yaw misregistration is indistinguishable from a joint-1 offset.

use std::path::Path;

use nalgebra::{DMatrix, DVector, Vector3};
use serde::{Deserialize, Serialize};

use crate::feed::FeedRow;
use crate::kin::{EulerPaper, FrameSpec, Pose, RobotModel};
use crate::residual::{NoiseModel, residual};

/// The `format` of baseline files.
pub const FORMAT: &str = "jointwatch-baseline";

/// A cell's healthy baseline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Baseline {
    /// Always [`FORMAT`].
    pub format: String,
    /// Format version (1).
    pub version: u32,
    /// Kinematic model it was fitted for.
    pub kin_model: String,
    /// The recording it came from.
    pub source: String,
    /// SHA-256 of that recording.
    pub source_sha256: String,
    /// Samples used.
    pub samples: usize,
    /// Correction in front of the model (residual base registration).
    pub base_correction: FrameSpec,
    /// Correction after the flange (residual tool registration).
    pub tool_correction: FrameSpec,
    /// Residual noise after the corrections.
    pub noise: NoiseModel,
    /// Residual RMS per axis before the corrections (mm, deg).
    pub rms_before: [f64; 6],
    /// Residual RMS per axis after them.
    pub rms_after: [f64; 6],
}

/// Why commissioning failed or a baseline cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    /// Not enough usable rows.
    #[error("commissioning needs at least 200 healthy rows with joint angles; got {0}")]
    TooFew(usize),
    /// The recording has faulty rows.
    #[error("the recording has {0} rows labelled faulty; commission from a healthy recording")]
    Faulty(usize),
    /// File problems.
    #[error("baseline {path}: {message}")]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
}

fn pose_of(row: &FeedRow) -> (Vector3<f64>, nalgebra::Rotation3<f64>) {
    let r = EulerPaper {
        roll_deg: row.pose[3],
        pitch_deg: row.pose[4],
        yaw_deg: row.pose[5],
    }
    .to_rotation();
    (Vector3::new(row.pose[0], row.pose[1], row.pose[2]), r)
}

fn frame(p: &[f64]) -> FrameSpec {
    FrameSpec {
        xyz_mm: [p[0], p[1], p[2]],
        rotvec_deg: [p[3], p[4], p[5]],
    }
}

impl Baseline {
    /// The model with the corrections applied: `base_correction * base * FK(q) * tool *
    /// tool_correction`.
    pub fn apply(&self, model: &RobotModel) -> RobotModel {
        corrected(model, &self.base_correction, &self.tool_correction)
    }

    /// Reads a baseline file.
    pub fn load(path: &Path) -> Result<Self, BaselineError> {
        let err = |message: String| BaselineError::File {
            path: path.display().to_string(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        let b: Baseline = serde_json::from_str(&text).map_err(|e| err(e.to_string()))?;
        if b.format != FORMAT || b.version != 1 {
            return Err(err(format!(
                "format '{}' version {} is not {FORMAT} version 1",
                b.format, b.version
            )));
        }
        if b.noise.information().is_none() {
            return Err(err("the noise covariance is singular".into()));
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

    /// Fits a baseline to healthy rows (with joint angles) of a recording.
    pub fn commission(
        rows: &[FeedRow],
        model: &RobotModel,
        source: &str,
        sha256: &str,
    ) -> Result<Self, BaselineError> {
        let faulty = rows
            .iter()
            .filter(|r| r.label.is_some_and(|l| l != 0))
            .count();
        if faulty > 0 {
            return Err(BaselineError::Faulty(faulty));
        }
        let usable: Vec<&FeedRow> = rows.iter().filter(|r| r.q.is_some()).collect();
        if usable.len() < 200 {
            return Err(BaselineError::TooFew(usable.len()));
        }
        // At most 3000 rows, evenly spread, are plenty for 12 parameters.
        let step = usable.len().div_ceil(3000);
        let fit: Vec<&FeedRow> = usable.iter().step_by(step).copied().collect();
        let residuals = |p: &[f64]| -> Vec<f64> {
            let m = corrected(model, &frame(&p[..6]), &frame(&p[6..]));
            let mut out = Vec::with_capacity(fit.len() * 6);
            for row in &fit {
                let (pos, rot) = pose_of(row);
                let r = residual(&pos, &rot, &m.fk(&row.q.expect("filtered")));
                // Scale rotations (deg) to be comparable with millimetres (about 0.3 mm ~ 0.05 deg).
                out.extend([r[0], r[1], r[2], 6.0 * r[3], 6.0 * r[4], 6.0 * r[5]]);
            }
            out
        };
        let mut p = vec![0.0; 12];
        let mut e = residuals(&p);
        let mut cost: f64 = e.iter().map(|v| v * v).sum();
        let mut mu = 1e-3;
        for _ in 0..50 {
            let mut jac = DMatrix::<f64>::zeros(e.len(), 12);
            for k in 0..12 {
                let mut q = p.clone();
                let h = if k % 6 < 3 { 1e-4 } else { 1e-5 };
                q[k] += h;
                let e2 = residuals(&q);
                for (r, (a, b)) in e2.iter().zip(&e).enumerate() {
                    jac[(r, k)] = (a - b) / h;
                }
            }
            let jt = jac.transpose();
            let jtj = &jt * &jac;
            let g = &jt * DVector::from_column_slice(&e);
            let mut improved = false;
            for _ in 0..20 {
                let mut a = jtj.clone();
                for d in 0..12 {
                    a[(d, d)] += mu * (1.0 + jtj[(d, d)]);
                }
                let Some(step) = a.cholesky().map(|c| c.solve(&(-&g))) else {
                    mu *= 10.0;
                    continue;
                };
                let trial: Vec<f64> = p.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
                let e2 = residuals(&trial);
                let c2: f64 = e2.iter().map(|v| v * v).sum();
                if c2 < cost {
                    let done = (cost - c2) < 1e-12 * cost.max(1e-30);
                    p = trial;
                    e = e2;
                    cost = c2;
                    mu = (mu * 0.3).max(1e-9);
                    improved = !done;
                    break;
                }
                mu *= 10.0;
            }
            if !improved {
                break;
            }
        }
        let base = frame(&p[..6]);
        let tool = frame(&p[6..]);
        let m = corrected(model, &base, &tool);
        let stats = |m: &RobotModel| -> (Vec<[f64; 6]>, [f64; 6]) {
            let rs: Vec<[f64; 6]> = usable
                .iter()
                .map(|row| {
                    let (pos, rot) = pose_of(row);
                    let r = residual(&pos, &rot, &m.fk(&row.q.expect("filtered")));
                    std::array::from_fn(|i| r[i])
                })
                .collect();
            let rms = std::array::from_fn(|i| {
                (rs.iter().map(|r| r[i] * r[i]).sum::<f64>() / rs.len() as f64).sqrt()
            });
            (rs, rms)
        };
        let (_, rms_before) = stats(model);
        let (rs, rms_after) = stats(&m);
        let n = rs.len() as f64;
        let mean: [f64; 6] = std::array::from_fn(|i| rs.iter().map(|r| r[i]).sum::<f64>() / n);
        let mut cov = [[0.0; 6]; 6];
        for r in &rs {
            for a in 0..6 {
                for b in 0..6 {
                    cov[a][b] += (r[a] - mean[a]) * (r[b] - mean[b]) / (n - 1.0);
                }
            }
        }
        Ok(Baseline {
            format: FORMAT.into(),
            version: 1,
            kin_model: model.name.clone(),
            source: source.into(),
            source_sha256: sha256.into(),
            samples: usable.len(),
            base_correction: base,
            tool_correction: tool,
            noise: NoiseModel { covariance: cov },
            rms_before,
            rms_after,
        })
    }
}

/// `model` with a correction in front and one after the tool.
pub fn corrected(model: &RobotModel, base: &FrameSpec, tool: &FrameSpec) -> RobotModel {
    let mut m = model.clone();
    let b: Pose = base.isometry() * model.base_frame();
    let t: Pose = model.tool_frame() * tool.isometry();
    m.base = Some(frame_of(&b));
    m.tool = Some(frame_of(&t));
    m
}

fn frame_of(p: &Pose) -> FrameSpec {
    let v = crate::kin::rotation::rotation_log(&p.rotation) * (180.0 / std::f64::consts::PI);
    let t = p.translation.vector;
    FrameSpec {
        xyz_mm: [t.x, t.y, t.z],
        rotvec_deg: [v.x, v.y, v.z],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert::row_from_frame;
    use crate::emulator::{Emulator, EmulatorConfig, OrientationSource, Program};
    use crate::sensors::imu::ImuNoise;
    use crate::sensors::optitrack::OpticalNoise;

    #[test]
    fn learns_a_base_yaw_misregistration_and_the_noise() {
        let model = RobotModel::ur10();
        let cfg = EmulatorConfig {
            model: model.clone(),
            rate_hz: 120.0,
            optical: OpticalNoise::default(),
            imu: ImuNoise::default(),
            orientation: OrientationSource::Optical,
            faults: vec![],
            seed: 4,
            cell: Default::default(),
        };
        let mut e = Emulator::new(cfg, Program::random(&model, 4, 60.0)).unwrap();
        let yaw = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), 0.2f64.to_radians());
        let rows: Vec<FeedRow> = (0..2400)
            .map(|_| {
                let mut f = e.next_frame();
                // The camera-to-base registration is off by 0.2 deg of yaw.
                f.position_mm = (yaw * Vector3::from(f.position_mm)).into();
                f.rotation = yaw * f.rotation;
                row_from_frame(&f)
            })
            .collect();
        let b = Baseline::commission(&rows, &model, "mem", "00").unwrap();
        assert!(
            (b.base_correction.rotvec_deg[2] - 0.2).abs() < 0.02,
            "{:?}",
            b.base_correction
        );
        assert!(
            b.rms_after[5] < b.rms_before[5] / 2.0,
            "{:?} -> {:?}",
            b.rms_before,
            b.rms_after
        );
        // The remaining noise is the emulator's: about 0.05 deg per rotation axis.
        let sd = b.noise.covariance[5][5].sqrt();
        assert!(sd > 0.03 && sd < 0.08, "{sd}");
    }
}
