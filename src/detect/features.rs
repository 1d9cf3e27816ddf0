//! What a model sees of a sample: feature definitions, stored in the model file so that
//! inference computes exactly what training did, and the class targets of eq. 10.

use serde::{Deserialize, Serialize};

use jointwatch_feed::FeedRow;
use jointwatch_kin::rotation::wrap_deg;

/// Largest residual window a model may ask for: the engine's ring holds this many samples.
pub(crate) const MAX_WINDOW: usize = 256;

/// Names of the seven classes, in label order.
pub const CLASS_NAMES: [&str; 7] = [
    "healthy", "joint1", "joint2", "joint3", "joint4", "joint5", "joint6",
];

/// Target row of M (eq. 10) for a label: all zeros for healthy, a one at joint j.
pub fn target(label: u8) -> [f64; 6] {
    let mut t = [0.0; 6];
    if (1..=6).contains(&label) {
        t[label as usize - 1] = 1.0;
    }
    t
}

/// A feature definition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
// Loaded once per model; the size difference does not matter.
#[allow(clippy::large_enum_variant)]
pub enum FeatureSpec {
    /// The paper's input: the measured end pose x, y, z (mm), roll, pitch, yaw (deg). Each
    /// angle is unwrapped to within 180 deg of a centre (the circular mean of the training
    /// poses), so that a trajectory through +-180 deg stays continuous.
    PoseEuler {
        /// Centre of each angle's unwrapping, deg.
        wrap_center_deg: [f64; 3],
    },
    /// The residual window: per joint j the signed GLRT score `z_j = sum J_j^T W r / sqrt(sum
    /// J_j^T W J_j)` over the last `window` samples (pose residual against the kinematic model
    /// at the reported joints), in units of `sqrt(threshold)`, log-compressed. Independent
    /// of the configuration: the same fault gives the same features anywhere in the workspace.
    ResidualWindow {
        /// Samples per window.
        window: usize,
        /// Kinematic model of the residuals.
        kin_model: String,
        /// Noise assumed when the cell has no commissioned baseline.
        noise: crate::residual::NoiseModel,
        /// GLRT threshold (chi-square(1) quantile) the scores are scaled by.
        threshold: f64,
    },
}

impl FeatureSpec {
    /// The pose feature fitted on some rows: centres at the circular means of the angles.
    pub fn fit_pose_euler<'a>(rows: impl IntoIterator<Item = &'a FeedRow>) -> Self {
        let mut s = [0.0; 3];
        let mut c = [0.0; 3];
        for r in rows {
            for a in 0..3 {
                let v = r.pose[3 + a].to_radians();
                s[a] += v.sin();
                c[a] += v.cos();
            }
        }
        FeatureSpec::PoseEuler {
            wrap_center_deg: std::array::from_fn(|a| s[a].atan2(c[a]).to_degrees()),
        }
    }

    /// Checks values that can never work: a threshold that is not a positive number, a window
    /// the engine cannot hold, an unwrapping centre that is not a number.
    pub fn validate(&self) -> Result<(), String> {
        match self {
            FeatureSpec::PoseEuler { wrap_center_deg } => {
                if wrap_center_deg.iter().any(|v| !v.is_finite()) {
                    return Err("features.wrap_center_deg must be finite numbers".into());
                }
            }
            FeatureSpec::ResidualWindow {
                window, threshold, ..
            } => {
                let max = MAX_WINDOW;
                if !(1..=max).contains(window) {
                    return Err(format!("features.window {window} must be 1..={max}"));
                }
                if !(threshold.is_finite() && *threshold > 0.0) {
                    return Err(format!(
                        "features.threshold {threshold} must be a positive number"
                    ));
                }
            }
        }
        Ok(())
    }

    /// Number of features.
    pub fn dim(&self) -> usize {
        match self {
            FeatureSpec::PoseEuler { .. } => 6,
            FeatureSpec::ResidualWindow { .. } => 7,
        }
    }

    /// Whether the feature needs the reported joint angles.
    pub fn needs_joints(&self) -> bool {
        matches!(self, FeatureSpec::ResidualWindow { .. })
    }

    /// Computes the per-row features into `out` (length [`dim`](Self::dim)). Window features
    /// are not per row: for them this leaves `out` alone and returns false.
    pub fn compute(&self, row: &FeedRow, out: &mut [f64]) -> bool {
        match self {
            FeatureSpec::PoseEuler { wrap_center_deg } => {
                out[..3].copy_from_slice(&row.pose[..3]);
                for a in 0..3 {
                    let c = wrap_center_deg[a];
                    out[3 + a] = c + wrap_deg(row.pose[3 + a] - c);
                }
                true
            }
            FeatureSpec::ResidualWindow { .. } => false,
        }
    }

    /// Short description for reports.
    pub fn describe(&self) -> String {
        match self {
            FeatureSpec::PoseEuler { wrap_center_deg: c } => format!(
                "end pose (x, y, z, roll, pitch, yaw), angles unwrapped around ({:.1}, {:.1}, {:.1}) deg",
                c[0], c[1], c[2]
            ),
            FeatureSpec::ResidualWindow {
                window,
                threshold,
                kin_model,
                ..
            } => format!(
                "residual window: GLRT scores of the six joints over {window} samples against {kin_model}, scaled by sqrt({threshold:.1})"
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(roll: f64) -> FeedRow {
        FeedRow {
            t_s: 0.0,
            pose: [0.0, 0.0, 0.0, roll, 0.0, 0.0],
            q: None,
            joints_t_s: None,
            label: None,
            fault_deg: None,
            signals: jointwatch_feed::ControllerSignals::NONE,
        }
    }

    #[test]
    fn angles_across_the_wrap_stay_continuous() {
        let rows = [row(179.0), row(-179.0), row(170.0)];
        let f = FeatureSpec::fit_pose_euler(&rows);
        let mut out = [0.0; 6];
        f.compute(&row(-179.0), &mut out);
        assert!((out[3] - 181.0).abs() < 1e-9, "{out:?}");
        f.compute(&row(170.0), &mut out);
        assert!((out[3] - 170.0).abs() < 1e-9);
        assert_eq!(target(0), [0.0; 6]);
        assert_eq!(target(3), [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
    }
}
