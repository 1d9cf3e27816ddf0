//! The classes a diagnosis names: the arm is healthy, or one of its six joints is off. On the
//! wire and in feed files a class is its label (0 healthy, 1..6 the joint); inside the
//! detector it is this enum, so that "no joint" cannot be mistaken for a joint.

use std::fmt;

/// One of the arm's six joints, numbered 1..6 as the paper and the UR controller number them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct JointId(u8);

impl JointId {
    /// The six joints, 1 to 6.
    pub const ALL: [JointId; 6] = [
        JointId(1),
        JointId(2),
        JointId(3),
        JointId(4),
        JointId(5),
        JointId(6),
    ];

    /// Joint `number` (1..=6).
    pub fn new(number: u8) -> Option<Self> {
        (1..=6).contains(&number).then_some(JointId(number))
    }

    /// The joint at `index` (0..=5) of a six-vector.
    #[inline]
    pub(crate) fn from_index(index: usize) -> Option<Self> {
        (index < 6).then(|| JointId(index as u8 + 1))
    }

    /// Its number, 1..=6.
    #[inline]
    pub fn number(self) -> u8 {
        self.0
    }

    /// Its index in a six-vector, 0..=5.
    #[inline]
    pub fn index(self) -> usize {
        usize::from(self.0 - 1)
    }

    /// Its number as a wire field holds it.
    #[inline]
    pub fn wire(self) -> u32 {
        u32::from(self.0)
    }
}

impl fmt::Display for JointId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "joint{}", self.0)
    }
}

/// What a diagnosis says of one sample or window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Class {
    /// No joint is off.
    #[default]
    Healthy,
    /// This joint is off.
    Joint(JointId),
}

impl Class {
    /// Its label: 0 healthy, 1..6 the joint.
    #[inline]
    pub fn label(self) -> u8 {
        match self {
            Class::Healthy => 0,
            Class::Joint(j) => j.number(),
        }
    }

    /// Its label as a wire field holds it.
    #[inline]
    pub fn wire(self) -> u32 {
        u32::from(self.label())
    }

    /// The joint, if one is named.
    #[inline]
    pub fn joint(self) -> Option<JointId> {
        match self {
            Class::Healthy => None,
            Class::Joint(j) => Some(j),
        }
    }

    /// The joint's label or 0: the wire's reading of "which joint, if any".
    #[inline]
    pub(crate) fn of_joint(joint: Option<JointId>) -> Self {
        joint.map_or(Class::Healthy, Class::Joint)
    }

    /// Its name as reports print it (`healthy`, `joint1` .. `joint6`).
    pub fn name(self) -> &'static str {
        crate::features::CLASS_NAMES[usize::from(self.label())]
    }
}

impl fmt::Display for Class {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_round_trip_and_nothing_else_is_a_class() {
        let from_label = |label: u8| match label {
            0 => Some(Class::Healthy),
            j => JointId::new(j).map(Class::Joint),
        };
        for label in 0..=6u8 {
            let c = from_label(label).unwrap();
            assert_eq!(c.label(), label);
            assert_eq!(c.wire(), u32::from(label));
            assert_eq!(c.joint().is_some(), label != 0);
        }
        assert_eq!(from_label(7), None);
        assert_eq!(JointId::new(0), None);
        assert_eq!(JointId::from_index(6), None);
        let j = JointId::new(4).unwrap();
        assert_eq!(
            (j.index(), j.number(), j.to_string()),
            (3, 4, "joint4".into())
        );
        assert_eq!(JointId::from_index(3), Some(j));
        assert_eq!(Class::of_joint(Some(j)).name(), "joint4");
        assert_eq!(Class::of_joint(None), Class::Healthy);
        assert_eq!(JointId::ALL.map(JointId::number), [1, 2, 3, 4, 5, 6]);
    }
}
