//! The robot kinematic model as data: a standard Denavit-Hartenberg chain with per-joint zero
//! offsets and limits (and, for links between parallel axes, Hayati's rotation about y, which
//! the standard table cannot express), optional base and tool frames, the joint convention, the
//! two built-in UR10 models, and loading a user's calibrated model from TOML or JSON.

use std::path::{Path, PathBuf};

use nalgebra::{Rotation3, Translation3, Vector3};

use super::convention::{JointConvention, ToUr};
use super::{Joints, Pose};
use serde::{Deserialize, Serialize};

/// Largest joint compliance a model may hold, deg per kNm.
pub(crate) const MAX_COMPLIANCE_DEG_PER_KNM: f64 = 10.0;

/// Names of the built-in models.
pub(crate) const BUILTIN_MODELS: [&str; 2] = ["ur10", "ur10-paper"];

/// One row of a standard DH table: `A = Rz(theta) Tz(d) Tx(a) Rx(alpha) Ry(beta)`, with
/// `theta = q + offset`. `beta` (Hayati's parameter, 0 in every nominal table) lets a
/// calibrated link between nominally parallel axes tilt about its own y axis: in the standard
/// table such a tilt needs a huge `d` (see `calib`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DhJoint {
    /// Link length a_i in mm.
    pub a_mm: f64,
    /// Link twist alpha_i in degrees.
    pub alpha_deg: f64,
    /// Joint offset d_i in mm.
    pub d_mm: f64,
    /// Zero offset: theta_DH = q + offset, in degrees.
    #[serde(default)]
    pub offset_deg: f64,
    /// Lower joint limit in degrees (the model's convention).
    #[serde(default = "default_min")]
    pub(crate) min_deg: f64,
    /// Upper joint limit in degrees.
    #[serde(default = "default_max")]
    pub(crate) max_deg: f64,
    /// Rotation about the link's y axis after the twist, in degrees (0 for a standard row).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub beta_deg: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn default_min() -> f64 {
    -360.0
}
fn default_max() -> f64 {
    360.0
}

/// A rigid frame: translation in mm and a rotation vector in degrees (axis times angle).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct FrameSpec {
    /// Translation in mm.
    pub xyz_mm: [f64; 3],
    /// Rotation vector in degrees.
    #[serde(default)]
    pub rotvec_deg: [f64; 3],
}

impl std::str::FromStr for FrameSpec {
    type Err = String;

    /// `X,Y,Z,RX,RY,RZ`: translation mm, rotation vector deg.
    fn from_str(s: &str) -> Result<Self, String> {
        let jointwatch_util::numbers::Numbers([x, y, z, rx, ry, rz]) = s
            .parse()
            .map_err(|e| format!("X,Y,Z,RX,RY,RZ (mm, deg): {e}"))?;
        Ok(FrameSpec {
            xyz_mm: [x, y, z],
            rotvec_deg: [rx, ry, rz],
        })
    }
}

impl FrameSpec {
    /// The frame as an isometry (mm).
    pub fn isometry(&self) -> Pose {
        let r = Vector3::from(self.rotvec_deg) * (std::f64::consts::PI / 180.0);
        Pose::from_parts(
            Translation3::from(Vector3::from(self.xyz_mm)),
            Rotation3::from_scaled_axis(r),
        )
    }
}

/// A six-joint serial arm described by a standard DH table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotModel {
    /// Name used in model files, feeds (`# model:`) and reports.
    pub name: String,
    /// Free text: where the parameters come from.
    #[serde(default)]
    pub description: String,
    /// The DH rows, joint 1 first.
    pub joints: [DhJoint; 6],
    /// World (or base mounting) to DH base frame; identity when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<FrameSpec>,
    /// Flange to tool point; identity when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool: Option<FrameSpec>,
    /// The convention of the joint angles the model takes; when absent it is recognised from
    /// the zero offsets (about 0 for `ur`, about (0, -90, 0, -90, 0, 0) for `paper`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub convention: Option<JointConvention>,
    /// Each joint's effective compliance, deg per kNm: under a load it turns by this times the
    /// torque gravity puts on it (an elasto-geometric calibration; [`super::gravity`]). Forward
    /// kinematics does not apply it, as it needs the load; absent for a rigid model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compliance_deg_per_knm: Option<[f64; 6]>,
}

/// Why a model could not be found, read or accepted.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// Neither a built-in name nor an existing file.
    #[error(
        "unknown kinematic model '{0}': use one of {BUILTIN_MODELS:?} or the path of a .toml/.json model file"
    )]
    Unknown(String),
    /// The file could not be read.
    #[error("cannot read model file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a valid model description.
    #[error("model file {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the parser said (with line and key where it knows them).
        message: String,
    },
    /// The joint convention is neither given nor recognisable from the zero offsets.
    #[error(
        "model '{model}': cannot tell its joint convention from its zero offsets {offsets_deg:?} deg; add convention = \"ur\" or \"paper\" to the model file"
    )]
    Convention {
        /// Model name.
        model: String,
        /// Its zero offsets.
        offsets_deg: [f64; 6],
    },
    /// A parameter is out of range.
    #[error("model '{model}': field {field}: {why}")]
    Invalid {
        /// Model name.
        model: String,
        /// Which field, e.g. `joints[2].a_mm`.
        field: String,
        /// What is wrong with it.
        why: String,
    },
}

fn dh(a_mm: f64, alpha_deg: f64, d_mm: f64, offset_deg: f64) -> DhJoint {
    DhJoint {
        a_mm,
        alpha_deg,
        d_mm,
        offset_deg,
        min_deg: -360.0,
        max_deg: 360.0,
        beta_deg: 0.0,
    }
}

/// How far (deg) a model's zero offsets may be from a convention's nominal ones and still be
/// recognised as that convention (a calibrated arm's own zeros are a fraction of a degree off).
const CONVENTION_TOLERANCE_DEG: f64 = 10.0;

impl RobotModel {
    /// The UR controller's convention with the manufacturer's nominal UR10 parameters
    /// (d4 = 163.941 mm, no offsets), as the UR controller and the Robotics Toolbox use them.
    pub fn ur10() -> Self {
        RobotModel {
            name: "ur10".into(),
            description:
                "UR10 nominal DH parameters (manufacturer), UR controller joint convention".into(),
            joints: [
                dh(0.0, 90.0, 127.3, 0.0),
                dh(-612.0, 0.0, 0.0, 0.0),
                dh(-572.3, 0.0, 0.0, 0.0),
                dh(0.0, 90.0, 163.941, 0.0),
                dh(0.0, -90.0, 115.7, 0.0),
                dh(0.0, 0.0, 92.2, 0.0),
            ],
            base: None,
            tool: None,
            convention: Some(JointConvention::Ur),
            compliance_deg_per_knm: None,
        }
    }

    /// The paper's model: Table I exactly as printed (d4 = 163.9 mm) with the paper's joint
    /// convention theta_DH = q + (0, -90, 0, -90, 0, 0) deg. Reproduces Table II.
    pub fn ur10_paper() -> Self {
        RobotModel {
            name: "ur10-paper".into(),
            description:
                "UR10 as in the paper's Table I, paper joint convention (reproduces Table II)"
                    .into(),
            joints: [
                dh(0.0, 90.0, 127.3, 0.0),
                dh(-612.0, 0.0, 0.0, -90.0),
                dh(-572.3, 0.0, 0.0, 0.0),
                dh(0.0, 90.0, 163.9, -90.0),
                dh(0.0, -90.0, 115.7, 0.0),
                dh(0.0, 0.0, 92.2, 0.0),
            ],
            base: None,
            tool: None,
            convention: Some(JointConvention::Paper),
            compliance_deg_per_knm: None,
        }
    }

    /// A built-in model by name.
    pub fn builtin(name: &str) -> Option<Self> {
        match name {
            "ur10" => Some(Self::ur10()),
            "ur10-paper" => Some(Self::ur10_paper()),
            _ => None,
        }
    }

    /// A built-in model by name, or a model file (`.toml` or `.json`) by path.
    pub fn resolve(name_or_path: &str) -> Result<Self, ModelError> {
        if let Some(m) = Self::builtin(name_or_path) {
            return Ok(m);
        }
        let path = Path::new(name_or_path);
        if path.exists() {
            return Self::load(path);
        }
        Err(ModelError::Unknown(name_or_path.to_string()))
    }

    /// Loads and validates a model file; JSON when the name ends in `.json`, TOML otherwise.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let text =
            jointwatch_util::files::read_text_bounded(path).map_err(|source| ModelError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        let parse_err = |message: String| ModelError::Parse {
            path: path.to_path_buf(),
            message,
        };
        let model: RobotModel = if path.extension().is_some_and(|e| e == "json") {
            serde_json::from_str(&text).map_err(|e| parse_err(e.to_string()))?
        } else {
            toml::from_str(&text).map_err(|e| parse_err(e.to_string()))?
        };
        model.validate()?;
        Ok(model)
    }

    /// Checks that every parameter is finite and every joint range is non-empty.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |field: String, why: &str| ModelError::Invalid {
            model: self.name.clone(),
            field,
            why: why.to_string(),
        };
        if self.name.trim().is_empty() {
            return Err(bad("name".into(), "must not be empty"));
        }
        for (i, j) in self.joints.iter().enumerate() {
            for (f, v) in [
                ("a_mm", j.a_mm),
                ("alpha_deg", j.alpha_deg),
                ("d_mm", j.d_mm),
                ("offset_deg", j.offset_deg),
                ("min_deg", j.min_deg),
                ("max_deg", j.max_deg),
                ("beta_deg", j.beta_deg),
            ] {
                if !v.is_finite() {
                    return Err(bad(format!("joints[{i}].{f}"), "must be a finite number"));
                }
            }
            if j.min_deg >= j.max_deg {
                return Err(bad(format!("joints[{i}].min_deg"), "must be below max_deg"));
            }
        }
        for (f, frame) in [("base", &self.base), ("tool", &self.tool)] {
            if let Some(fr) = frame
                && !fr
                    .xyz_mm
                    .iter()
                    .chain(fr.rotvec_deg.iter())
                    .all(|v| v.is_finite())
            {
                return Err(bad(f.into(), "must hold finite numbers"));
            }
        }
        if let Some(c) = &self.compliance_deg_per_knm
            && !c
                .iter()
                .all(|v| v.is_finite() && v.abs() <= MAX_COMPLIANCE_DEG_PER_KNM)
        {
            return Err(bad(
                "compliance_deg_per_knm".into(),
                "must hold finite numbers within +-10 deg/kNm (a stiffness of 5.7e3 Nm/rad or more)",
            ));
        }
        Ok(())
    }

    /// The convention of the joint angles this model takes: the declared one, or the one its
    /// zero offsets show.
    pub fn joint_convention(&self) -> Result<JointConvention, ModelError> {
        if let Some(c) = self.convention {
            return Ok(c);
        }
        JointConvention::ALL
            .into_iter()
            .find(|c| {
                let nominal = c.nominal_offsets_deg();
                self.joints
                    .iter()
                    .zip(nominal)
                    .all(|(j, o)| (j.offset_deg - o).abs() <= CONVENTION_TOLERANCE_DEG)
            })
            .ok_or_else(|| ModelError::Convention {
                model: self.name.clone(),
                offsets_deg: std::array::from_fn(|i| self.joints[i].offset_deg),
            })
    }

    /// The conversion of this model's joint angles to the UR controller's convention.
    pub fn to_ur(&self) -> Result<ToUr, ModelError> {
        Ok(ToUr::from_convention(self.joint_convention()?))
    }

    /// The same arm taking joint angles in the UR controller's convention (what the wire
    /// carries): the convention's shift moved into the zero offsets, limits shifted with it.
    pub fn in_ur_convention(&self) -> Result<RobotModel, ModelError> {
        let conv = self.joint_convention()?;
        let shift = conv.to_ur_deg();
        let mut m = self.clone();
        for (j, s) in m.joints.iter_mut().zip(shift) {
            j.offset_deg -= s;
            j.min_deg += s;
            j.max_deg += s;
        }
        m.convention = Some(JointConvention::Ur);
        Ok(m)
    }

    /// The base frame (identity when the model has none).
    pub fn base_frame(&self) -> Pose {
        self.base.map_or_else(Pose::identity, |f| f.isometry())
    }

    /// The tool frame (identity when the model has none).
    pub fn tool_frame(&self) -> Pose {
        self.tool.map_or_else(Pose::identity, |f| f.isometry())
    }

    /// Whether `q` lies within every joint's limits.
    pub(crate) fn within_limits(&self, q: &Joints) -> bool {
        self.joints
            .iter()
            .zip(q)
            .all(|(j, &v)| v >= j.min_deg - 1e-9 && v <= j.max_deg + 1e-9)
    }

    /// The model as TOML, the format a user edits.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a model always serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_validate_and_round_trip_through_toml() {
        for name in BUILTIN_MODELS {
            let m = RobotModel::builtin(name).unwrap();
            m.validate().unwrap();
            let back: RobotModel = toml::from_str(&m.to_toml()).unwrap();
            assert_eq!(back, m);
        }
    }

    #[test]
    fn unknown_keys_and_bad_values_are_rejected() {
        let mut text = RobotModel::ur10().to_toml();
        text.push_str("\nbogus = 1\n");
        assert!(toml::from_str::<RobotModel>(&text).is_err());
        let mut m = RobotModel::ur10();
        m.joints[2].min_deg = 400.0;
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("joints[2].min_deg"), "{e}");
    }

    #[test]
    fn conventions_are_declared_or_recognised_and_convert_to_the_same_pose() {
        let paper = RobotModel::ur10_paper();
        let mut undeclared = paper.clone();
        undeclared.convention = None;
        assert_eq!(
            undeclared.joint_convention().unwrap(),
            JointConvention::Paper
        );
        let mut calibrated = RobotModel::ur10();
        calibrated.convention = None;
        calibrated.joints[1].offset_deg = 0.3;
        assert_eq!(calibrated.joint_convention().unwrap(), JointConvention::Ur);
        calibrated.joints[1].offset_deg = 45.0;
        let e = calibrated.joint_convention().unwrap_err().to_string();
        assert!(e.contains("convention") && e.contains("45"), "{e}");
        // The paper's model in the UR convention is the UR model's chain (d4 aside).
        let twin = paper.in_ur_convention().unwrap();
        let q_paper = [10.0, -80.0, 70.0, -60.0, 80.0, 20.0];
        let q_ur = paper.to_ur().unwrap().apply(&q_paper);
        let (a, b) = (paper.fk(&q_paper), twin.fk(&q_ur));
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-9);
        assert_eq!(q_ur, [10.0, -170.0, 70.0, -150.0, 80.0, 20.0]);
        let ur = RobotModel::ur10().fk(&q_ur);
        assert!((ur.translation.vector - b.translation.vector).norm() < 0.1);
    }

    #[test]
    fn resolve_names_the_choices() {
        let e = RobotModel::resolve("ur5e").unwrap_err().to_string();
        assert!(e.contains("ur10-paper"), "{e}");
    }
}
