//! The offset of a raised fault, refined: the evidence of the raised joint accumulated from its
//! estimated onset on, published once a second of it is in ([`ESTIMATE_AFTER_NS`]).

use crate::class::JointId;
use crate::residual::Projection;

/// Sensor time after a raise when the refined offset estimate is published, ns.
pub const ESTIMATE_AFTER_NS: u64 = 1_000_000_000;

#[derive(Debug, Clone, Copy)]
struct Evidence {
    joint: JointId,
    /// Sum of `J_j^T W r` since the onset.
    s: f64,
    /// Sum of `J_j^T W J_j` since the onset.
    i: f64,
    since_ns: u64,
    published: bool,
}

/// The refinement of the fault raised last, if any.
#[derive(Debug, Clone, Copy, Default)]
pub struct OffsetRefiner {
    current: Option<Evidence>,
}

impl OffsetRefiner {
    /// Nothing raised.
    pub fn new() -> Self {
        Self::default()
    }

    /// A fault on `joint` raised at `since_ns` with the onset's evidence `(s, i)`; its first
    /// estimate `s / i`, or `None` (and no refinement) when the evidence is empty.
    pub fn start(&mut self, joint: JointId, s: f64, i: f64, since_ns: u64) -> Option<f64> {
        self.current = (i > 0.0).then_some(Evidence {
            joint,
            s,
            i,
            since_ns,
            published: false,
        });
        self.current.map(|e| e.s / e.i)
    }

    /// The raised fault cleared or moved: nothing to refine.
    pub fn stop(&mut self) {
        self.current = None;
    }

    /// One more sample's projections at sensor time `t_ns`; the joint and its refined offset
    /// once a second of evidence is in (once per raise).
    #[inline]
    pub fn add(&mut self, sample: &Projection, t_ns: u64) -> Option<(JointId, f64)> {
        let e = self.current.as_mut()?;
        let j = e.joint.index();
        e.s += sample.s[j];
        e.i += sample.i[j];
        if e.published || t_ns.saturating_sub(e.since_ns) < ESTIMATE_AFTER_NS || e.i <= 0.0 {
            return None;
        }
        e.published = true;
        Some((e.joint, e.s / e.i))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_estimate_comes_once_after_a_second_of_evidence() {
        let j = JointId::new(3).unwrap();
        let mut r = OffsetRefiner::new();
        let mut p = Projection::default();
        p.s[2] = 0.5;
        p.i[2] = 1.0;
        assert_eq!(r.add(&p, 0), None, "nothing raised");
        assert_eq!(r.start(j, 0.0, 0.0, 0), None, "no evidence, no refinement");
        assert_eq!(r.add(&p, 2_000_000_000), None);
        assert_eq!(r.start(j, 1.0, 2.0, 1_000), Some(0.5));
        assert_eq!(r.add(&p, 500_000_000), None, "half a second in");
        // (1 + 0.5 + 0.5) / (2 + 1 + 1)
        assert_eq!(r.add(&p, 1_000_001_000), Some((j, 0.5)));
        assert_eq!(r.add(&p, 1_500_000_000), None, "published once");
        r.stop();
        assert_eq!(r.add(&p, 3_000_000_000), None);
    }
}
