//! Joint conventions: where a model's joint angles have their zero. The same arm in the same
//! pose reads `q` on the UR controller (and RTDE's `actual_q`) and `q - (0, -90, 0, -90, 0, 0)`
//! deg in the paper's convention. The wire carries the UR controller's convention only; every
//! source converts from its own declared model on the way in.

use serde::{Deserialize, Serialize};

use super::Joints;

/// A joint-angle convention a model can be written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointConvention {
    /// The UR controller's: the DH theta is the reported angle (plus the arm's own small zero
    /// calibration).
    Ur,
    /// The paper's: `theta_DH = q + (0, -90, 0, -90, 0, 0)` deg.
    Paper,
}

impl JointConvention {
    /// All conventions, for messages.
    pub const ALL: [JointConvention; 2] = [JointConvention::Ur, JointConvention::Paper];

    /// Degrees to add to an angle in this convention to get the UR controller's.
    pub(crate) fn to_ur_deg(self) -> Joints {
        match self {
            JointConvention::Ur => [0.0; 6],
            JointConvention::Paper => [0.0, -90.0, 0.0, -90.0, 0.0, 0.0],
        }
    }

    /// The DH zero offsets a nominal model in this convention has (`theta = q + offset`).
    pub(crate) fn nominal_offsets_deg(self) -> Joints {
        self.to_ur_deg()
    }

    /// Lower-case name, as model files write it.
    pub fn name(self) -> &'static str {
        match self {
            JointConvention::Ur => "ur",
            JointConvention::Paper => "paper",
        }
    }
}

/// The conversion of one source's joint angles to the UR controller's convention: a constant
/// shift per joint, `Copy`, so that the hot path applies it without looking anything up.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ToUr {
    shift_deg: Joints,
}

impl ToUr {
    /// No conversion: the source already uses the UR controller's convention.
    pub const IDENTITY: ToUr = ToUr {
        shift_deg: [0.0; 6],
    };

    /// From `from` to the UR convention.
    pub fn from_convention(from: JointConvention) -> Self {
        ToUr {
            shift_deg: from.to_ur_deg(),
        }
    }

    /// The angles in the UR convention.
    #[inline]
    pub fn apply(&self, q: &Joints) -> Joints {
        std::array::from_fn(|i| q[i] + self.shift_deg[i])
    }

    /// The angles back in the source's convention.
    #[inline]
    pub fn invert(&self, q_ur: &Joints) -> Joints {
        std::array::from_fn(|i| q_ur[i] - self.shift_deg[i])
    }
}
