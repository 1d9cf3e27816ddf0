//! The parameters kinematic calibration identifies: per link the DH deltas (zero offset, d, a,
//! twist, and Hayati's tilt about y for a link between parallel axes), the base registration
//! (a correction in front of the chain, world frame), the tool registration (a correction after
//! the flange, tool frame), the delay between the pose and the joint streams, and each
//! joint's compliance under gravity's torque (an elasto-geometric calibration). Lengths are
//! in mm, angles in degrees, the delay in ms, compliances in deg per kNm. Frames are updated multiplicatively, so that
//! each step's Jacobian is exact at the current estimate.

use nalgebra::{Rotation3, Translation3, Vector3};
use serde::{Deserialize, Serialize};

use jointwatch_kin::{FrameSpec, Pose, RobotModel};

/// One identifiable parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Param {
    /// Joint zero offset of link `i` (0-based), deg.
    Theta(usize),
    /// d of link `i`, mm.
    D(usize),
    /// a of link `i`, mm.
    A(usize),
    /// Twist alpha of link `i`, deg.
    Alpha(usize),
    /// Hayati tilt beta of link `i`, deg (only links between parallel axes).
    Beta(usize),
    /// Base registration translation along world axis `k`, mm.
    BaseTranslation(usize),
    /// Base registration rotation about world axis `k`, deg.
    BaseRotation(usize),
    /// Tool registration translation along tool axis `k`, mm.
    ToolTranslation(usize),
    /// Tool registration rotation about tool axis `k`, deg.
    ToolRotation(usize),
    /// Pose-to-joint stream delay, ms.
    Delay,
    /// Compliance of joint `i` (0-based): deg per kNm of gravity's torque on it.
    Compliance(usize),
}

const AXES: [&str; 3] = ["x", "y", "z"];

impl Param {
    /// A name for reports: `joint2.d_mm`, `base.rz_deg`, `delay_ms`.
    pub fn name(self) -> String {
        match self {
            Param::Theta(i) => format!("joint{}.theta_deg", i + 1),
            Param::D(i) => format!("joint{}.d_mm", i + 1),
            Param::A(i) => format!("joint{}.a_mm", i + 1),
            Param::Alpha(i) => format!("joint{}.alpha_deg", i + 1),
            Param::Beta(i) => format!("joint{}.beta_deg", i + 1),
            Param::BaseTranslation(k) => format!("base.{}_mm", AXES[k]),
            Param::BaseRotation(k) => format!("base.r{}_deg", AXES[k]),
            Param::ToolTranslation(k) => format!("tool.{}_mm", AXES[k]),
            Param::ToolRotation(k) => format!("tool.r{}_deg", AXES[k]),
            Param::Delay => "delay_ms".into(),
            Param::Compliance(i) => format!("joint{}.compliance_deg_per_knm", i + 1),
        }
    }

    /// The joint whose link the parameter belongs to (1-based), if any.
    pub fn joint(self) -> Option<usize> {
        match self {
            Param::Theta(i)
            | Param::D(i)
            | Param::A(i)
            | Param::Alpha(i)
            | Param::Beta(i)
            | Param::Compliance(i) => Some(i + 1),
            _ => None,
        }
    }
}

/// Which parameters a fit may move.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scope {
    /// The arm's kinematics, base and tool registration and the delay: a full commissioning.
    Full,
    /// Base and tool registration and the delay only, the chain held (to check a given
    /// calibration, such as the controller's own, against a recording).
    Registration,
}

/// A link is between parallel axes when its twist and tilt leave `z` within this angle of the
/// previous one, deg: its `d` is then ill-defined and it takes a Hayati tilt instead.
const PARALLEL_DEG: f64 = 5.0;

/// The parameters of a model, in a fixed order.
pub fn parameters(model: &RobotModel, scope: Scope, with_delay: bool) -> Vec<Param> {
    let mut p = Vec::new();
    if scope == Scope::Full {
        for (i, j) in model.joints.iter().enumerate() {
            p.extend([Param::Theta(i), Param::D(i), Param::A(i), Param::Alpha(i)]);
            // The last link's z is the flange's, not a joint axis: the tool takes its tilt.
            let cos_tilt = j.alpha_deg.to_radians().cos() * j.beta_deg.to_radians().cos();
            if i < 5 && cos_tilt.abs() > PARALLEL_DEG.to_radians().cos() {
                p.push(Param::Beta(i));
            }
        }
    }
    p.extend((0..3).map(Param::BaseTranslation));
    p.extend((0..3).map(Param::BaseRotation));
    p.extend((0..3).map(Param::ToolTranslation));
    p.extend((0..3).map(Param::ToolRotation));
    if with_delay {
        p.push(Param::Delay);
    }
    p
}

/// A small rigid motion (translation mm, rotation vector deg) as a pose.
fn exp(t: Vector3<f64>, r_deg: Vector3<f64>) -> Pose {
    Pose::from_parts(
        Translation3::from(t),
        Rotation3::from_scaled_axis(r_deg * std::f64::consts::PI / 180.0),
    )
}

/// A pose as a frame spec (translation mm, rotation vector deg).
pub(crate) fn frame_spec(p: &Pose) -> FrameSpec {
    let v = jointwatch_kin::rotation::rotation_log(&p.rotation) * (180.0 / std::f64::consts::PI);
    let t = p.translation.vector;
    FrameSpec {
        xyz_mm: [t.x, t.y, t.z],
        rotvec_deg: [v.x, v.y, v.z],
    }
}

/// Applies a step `delta` (one value per entry of `params`) to `model` and `delay_ms`: DH
/// values are added; the base becomes `exp(step) * base` (world frame) and the tool
/// `tool * exp(step)` (tool frame).
pub fn apply(model: &mut RobotModel, delay_ms: &mut f64, params: &[Param], delta: &[f64]) {
    let (mut bt, mut br, mut tt, mut tr) = (
        Vector3::zeros(),
        Vector3::zeros(),
        Vector3::zeros(),
        Vector3::zeros(),
    );
    for (p, &d) in params.iter().zip(delta) {
        match *p {
            Param::Theta(i) => model.joints[i].offset_deg += d,
            Param::D(i) => model.joints[i].d_mm += d,
            Param::A(i) => model.joints[i].a_mm += d,
            Param::Alpha(i) => model.joints[i].alpha_deg += d,
            Param::Beta(i) => model.joints[i].beta_deg += d,
            Param::BaseTranslation(k) => bt[k] = d,
            Param::BaseRotation(k) => br[k] = d,
            Param::ToolTranslation(k) => tt[k] = d,
            Param::ToolRotation(k) => tr[k] = d,
            Param::Delay => *delay_ms += d,
            Param::Compliance(i) => model.compliance_deg_per_knm.get_or_insert([0.0; 6])[i] += d,
        }
    }
    if bt != Vector3::zeros() || br != Vector3::zeros() {
        model.base = Some(frame_spec(&(exp(bt, br) * model.base_frame())));
    }
    if tt != Vector3::zeros() || tr != Vector3::zeros() {
        model.tool = Some(frame_spec(&(model.tool_frame() * exp(tt, tr))));
    }
}

/// The value of each parameter of `model` against `start` (base and tool as the frame that
/// takes the start's to the model's, in the same frame the steps use).
pub fn values(model: &RobotModel, start: &RobotModel, delay_ms: f64, params: &[Param]) -> Vec<f64> {
    let base = frame_spec(&(model.base_frame() * start.base_frame().inverse()));
    let tool = frame_spec(&(start.tool_frame().inverse() * model.tool_frame()));
    params
        .iter()
        .map(|p| match *p {
            Param::Theta(i) => model.joints[i].offset_deg - start.joints[i].offset_deg,
            Param::D(i) => model.joints[i].d_mm - start.joints[i].d_mm,
            Param::A(i) => model.joints[i].a_mm - start.joints[i].a_mm,
            Param::Alpha(i) => model.joints[i].alpha_deg - start.joints[i].alpha_deg,
            Param::Beta(i) => model.joints[i].beta_deg - start.joints[i].beta_deg,
            Param::BaseTranslation(k) => base.xyz_mm[k],
            Param::BaseRotation(k) => base.rotvec_deg[k],
            Param::ToolTranslation(k) => tool.xyz_mm[k],
            Param::ToolRotation(k) => tool.rotvec_deg[k],
            Param::Delay => delay_ms,
            Param::Compliance(i) => {
                let c = |m: &RobotModel| m.compliance_deg_per_knm.map_or(0.0, |c| c[i]);
                c(model) - c(start)
            }
        })
        .collect()
}
