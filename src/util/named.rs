//! Enumerations whose every variant has one fixed name, the same on the command line, in
//! configuration files and in reports. The command line lists and parses them through this
//! trait, so the library's types need nothing of the argument parser.

/// A small enumeration with a name per variant.
pub trait Named: Copy + 'static {
    /// Every variant, in the order help texts list them.
    const ALL: &'static [Self];

    fn name(self) -> &'static str;

    /// The variant of a name.
    fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|v| v.name() == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Two {
        A,
        B,
    }

    impl Named for Two {
        const ALL: &'static [Self] = &[Two::A, Two::B];
        fn name(self) -> &'static str {
            match self {
                Two::A => "a",
                Two::B => "b-b",
            }
        }
    }

    #[test]
    fn names_parse_back_and_nothing_else_does() {
        for v in Two::ALL {
            assert_eq!(Two::from_name(v.name()), Some(*v));
        }
        assert_eq!(Two::from_name("B"), None);
    }
}
