//! The sequential detector's decision ([`super::Detector::Sequential`]): the sample's
//! projections into the per-joint CUSUMs ([`crate::detect::residual::sequential`]), and a
//! joint named the sample its evidence passes the threshold set for
//! [`FALSE_ALARMS_PER_8H`] at the stream's own rate. Once a fault is raised the windowed
//! reference follows it (cleared, moved), until the sequential test takes over again.

use crate::detect::class::{Class, JointId};
use crate::detect::residual::Projection;
use crate::detect::residual::sequential::{
    FALSE_ALARMS_PER_8H, SequentialTest, StreamRate, threshold_nats,
};

/// The test and the rate its threshold is set at.
#[derive(Debug, Clone, Copy, Default)]
pub struct SequentialDecision {
    test: SequentialTest,
    rate: StreamRate,
}

impl SequentialDecision {
    /// Takes a sample's projections at its sensor time. With no fault raised: the joint whose
    /// evidence passed the threshold, or healthy. With one raised, the onset is decided and
    /// the evidence spent: the windowed reference (`reference`) says whether it persists,
    /// clears or moves, and the test starts afresh once it has cleared.
    #[inline]
    pub fn decide(
        &mut self,
        p: &Projection,
        sensor_time_ns: u64,
        raised: bool,
        reference: Option<Class>,
    ) -> Class {
        self.rate.observe(sensor_time_ns);
        if raised {
            self.test.reset();
            return reference.unwrap_or(Class::Healthy);
        }
        // Like the window, the test starts once the stream has run a while (its rate known):
        // a stream's first samples (an aligner, a tracker settling) are no evidence.
        if !self.rate.is_known() {
            return Class::Healthy;
        }
        let h = threshold_nats(FALSE_ALARMS_PER_8H, self.rate.hz());
        let (joint, nats) = self.test.update(p, f64::INFINITY).best();
        if nats > h {
            JointId::from_index(joint).map_or(Class::Healthy, Class::Joint)
        } else {
            Class::Healthy
        }
    }

    /// Forgets the evidence (not the rate).
    pub fn reset(&mut self) {
        self.test.reset();
    }
}
