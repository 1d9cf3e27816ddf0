//! The per-robot processing the daemon runs on every sample, and `diagnose` runs on a recorded
//! feed: check, count losses, pair the pose with the joints at its instant, window, features,
//! network, decision, event. Nothing here allocates after construction.

pub mod align;
pub mod decision;
pub mod model;
pub mod residual_state;
pub mod sample;

use std::sync::Arc;

use jointwatch_ipc::wire::RobotState;
use jointwatch_ipc::{EventKind, FaultEvent, PoseSample, flags};
use serde::Serialize;

pub use align::StreamAligner;
pub use decision::{Decider, DecisionConfig, Transition};
pub use model::{Inference, InferenceModel, ModelLoadError};
pub use residual_state::{ResidualSetupError, ResidualState};
pub use sample::{Measurement, Reject};

/// Two restarts of a robot's producer closer than this are two sources interleaving, ns.
pub const SOURCE_CONFLICT_NS: u64 = 1_000_000_000;

/// Sensor time after a raise when the refined offset estimate is published, ns.
pub const ESTIMATE_AFTER_NS: u64 = 1_000_000_000;

/// The offset of a raised fault, accumulated from its estimated onset on.
#[derive(Debug, Clone, Copy)]
struct Refine {
    joint: u8,
    s: f64,
    i: f64,
    since_ns: u64,
    emitted: bool,
}

/// Which detector decides.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Detector {
    /// The model's network (the default). With residual models its fault decision is gated by
    /// the GLRT's chi-square threshold: the network says which joint, the threshold (set for the
    /// false-alarm target) says whether; a classifier trained on finite data cannot promise a
    /// false-alarm rate of one per eight hours by itself.
    #[default]
    Network,
    /// The network alone, ungated (for studies: what the network does without the threshold).
    NetworkUngated,
    /// The model-based reference: a windowed GLRT on the residuals (residual models only).
    Glrt,
}

/// Counters of one robot since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct Counters {
    /// Samples received.
    pub samples_in: u64,
    /// Samples rejected, all reasons.
    pub rejected: u64,
    /// Rejections by [`Reject`] kind, in [`Reject::ALL`] order.
    pub rejected_by: [u64; 6],
    /// Samples lost: gaps in sequence numbers, counted from each session's 0 (a daemon started
    /// under a running producer counts what that session sent before as lost) to its final
    /// count (or to its last sample received, for a session that ended without one).
    pub lost: u64,
    /// Times the producer restarted (sequence numbers went back).
    pub restarts: u64,
    /// Producer sessions that ended with their final count (a `SESSION_END` marker): the
    /// samples of theirs never received are in `lost`.
    #[serde(default)]
    pub sessions_ended: u64,
    /// Inferences run.
    pub inferences: u64,
    /// Fault events made.
    pub events_out: u64,
    /// Accepted samples whose pose found no joints at its instant (the start of a stream, a
    /// gap in the joints over 50 ms): counted, not used.
    #[serde(default)]
    pub unpaired: u64,
}

/// Why an engine cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum EngineSetupError {
    /// The residual state could not be set up.
    #[error(transparent)]
    Residual(#[from] ResidualSetupError),
    /// The GLRT needs residual features.
    #[error("model '{0}' has no residual features, so it has no GLRT reference detector")]
    NoReference(String),
    /// A baseline only makes sense for residual features.
    #[error("model '{0}' works on raw poses; a commissioned baseline does not apply to it")]
    BaselineUnused(String),
}

/// One robot's state in the engine.
pub struct RobotEngine {
    robot_id: u32,
    model: Arc<InferenceModel>,
    /// The newest accepted measurement (what a `SensorBack` event points at).
    latest: Option<Measurement>,
    decider: Decider,
    expected_seq: Option<u64>,
    last_sensor_ns: Option<u64>,
    counters: Counters,
    event_seq: u64,
    bench_every: u64,
    stale: bool,
    last_inference: Option<Inference>,
    refine: Option<Refine>,
    last_class: u8,
    state: Option<ResidualState>,
    /// Pairs poses with the joints at their instant (residual models).
    align: Option<StreamAligner>,
    /// When the producer last restarted, and whether two sources interleave.
    last_restart_ns: Option<u64>,
    source_conflict: bool,
    detector: Detector,
    /// The CPU has AVX2 and FMA (detected when the engine is built).
    avx2_fma: bool,
}

impl RobotEngine {
    /// An engine for robot `robot_id` with a model and decision settings. `bench_every` > 0
    /// makes every k-th accepted sample produce a `BenchTick` event (latency benchmarks).
    pub fn new(
        robot_id: u32,
        model: Arc<InferenceModel>,
        decision: DecisionConfig,
        bench_every: u64,
    ) -> Self {
        Self::with_baseline(
            robot_id,
            model,
            decision,
            bench_every,
            None,
            Detector::Network,
        )
        .expect("no baseline, network detector")
    }

    /// An engine whose residual features (if the model has them) use a commissioned baseline
    /// (its arm, noise and stream delay), deciding with `detector`.
    pub fn with_baseline(
        robot_id: u32,
        model: Arc<InferenceModel>,
        decision: DecisionConfig,
        bench_every: u64,
        baseline: Option<&crate::detect::baseline::Baseline>,
        detector: Detector,
    ) -> Result<Self, EngineSetupError> {
        let state = model.new_state(baseline)?;
        if detector == Detector::Glrt && state.is_none() {
            return Err(EngineSetupError::NoReference(model.name.clone()));
        }
        if baseline.is_some() && state.is_none() {
            return Err(EngineSetupError::BaselineUnused(model.name.clone()));
        }
        Ok(RobotEngine {
            robot_id,
            model,
            latest: None,
            decider: Decider::new(decision),
            // Sessions number from 0: what a session sent before its first sample here is lost.
            expected_seq: Some(0),
            last_sensor_ns: None,
            counters: Counters::default(),
            event_seq: 0,
            bench_every,
            stale: false,
            last_inference: None,
            refine: None,
            last_class: 0,
            last_restart_ns: None,
            source_conflict: false,
            align: state
                .is_some()
                .then(|| StreamAligner::new(baseline.map_or(0.0, |b| b.stream_delay_ms))),
            state,
            detector,
            avx2_fma: crate::util::cpu::has_avx2_fma(),
        })
    }

    /// Counters so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The model.
    pub fn model(&self) -> &InferenceModel {
        &self.model
    }

    /// The robot's state as the status heartbeat reports it.
    pub fn state(&self) -> RobotState {
        if self.stale {
            RobotState::Stale
        } else if self.counters.samples_in == 0 {
            RobotState::Waiting
        } else if self.decider.raised() != 0 {
            RobotState::Faulty
        } else {
            RobotState::Healthy
        }
    }

    /// The per-sample decision of the last inference (0 healthy, 1..6 a joint).
    pub fn last_decision(&self) -> u8 {
        self.last_class
    }

    /// The joint currently raised (0 = none).
    pub fn raised_joint(&self) -> u8 {
        self.decider.raised()
    }

    /// Processes one received sample at time `now_ns`; the events it leads to go to `emit`
    /// (usually none; with a stream delay a sample can release a pose that waited, and a gap
    /// in the stream several). On x86-64 CPUs with AVX2 and FMA (detected when the engine is
    /// built) it runs a copy of the step compiled for them: the same operations in wider
    /// registers (no fused multiply-adds are introduced, so the results are the same bit for
    /// bit as the baseline copy's).
    #[inline]
    pub fn process<F: FnMut(FaultEvent)>(
        &mut self,
        s: &PoseSample,
        now_ns: u64,
        emit: &mut F,
    ) -> Result<(), Reject> {
        #[cfg(target_arch = "x86_64")]
        if self.avx2_fma {
            // SAFETY: `avx2_fma` is private and only ever set from `cpu::has_avx2_fma()`.
            return unsafe { self.process_avx2_fma(s, now_ns, emit) };
        }
        self.process_with(s, now_ns, emit)
    }

    /// The step compiled for AVX2 + FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn process_avx2_fma<F: FnMut(FaultEvent)>(
        &mut self,
        s: &PoseSample,
        now_ns: u64,
        emit: &mut F,
    ) -> Result<(), Reject> {
        self.process_with(s, now_ns, emit)
    }

    #[inline(always)]
    fn process_with<F: FnMut(FaultEvent)>(
        &mut self,
        s: &PoseSample,
        now_ns: u64,
        emit: &mut F,
    ) -> Result<(), Reject> {
        if s.flags & flags::SESSION_END != 0 && s.robot_id == self.robot_id {
            self.end_session(s, now_ns, emit);
            return Ok(());
        }
        self.counters.samples_in += 1;
        // Every sample on this robot's service takes a sequence number, even one that is
        // rejected (a foreign robot id included): otherwise it would count as lost.
        if self.track_sequence(s.seq)
            && let Some(e) = self.note_restart(now_ns)
        {
            emit(e);
        }
        let m = match sample::check(s, self.robot_id, self.last_sensor_ns) {
            Ok(m) => m,
            Err(r) => {
                self.counters.rejected += 1;
                self.counters.rejected_by[r.index()] += 1;
                return Err(r);
            }
        };
        if self.state.is_some() && m.joints.is_none() {
            self.counters.rejected += 1;
            self.counters.rejected_by[Reject::NoJoints.index()] += 1;
            return Err(Reject::NoJoints);
        }
        self.last_sensor_ns = Some(m.sensor_time_ns);
        self.latest = Some(m);
        let Some(align) = self.align.as_mut() else {
            if let Some(e) = self.step(&m, now_ns) {
                emit(e);
            }
            return Ok(());
        };
        if let Some(m) = align.push_or_pass(m) {
            if let Some(e) = self.step(&m, now_ns) {
                emit(e);
            }
            return Ok(());
        }
        while let Some(paired) = self.align.as_mut().and_then(StreamAligner::pop) {
            if let Some(e) = self.step(&paired, now_ns) {
                emit(e);
            }
        }
        self.counters.unpaired = self.align.as_ref().map_or(0, StreamAligner::unpaired);
        Ok(())
    }

    /// One measurement (paired with its joints) through the model and the decision; the
    /// event it leads to, if any.
    #[inline(always)]
    fn step(&mut self, m: &Measurement, now_ns: u64) -> Option<FaultEvent> {
        let m = *m;
        let mut inf = self.model.infer(&m, self.state.as_mut())?;
        self.counters.inferences += 1;
        // The network runs only when the decision needs it (gated: only past the threshold).
        let class = match self.detector {
            Detector::Network => match inf.reference {
                Some(0) => 0,
                _ => crate::detect::score::decide(&self.model.outputs(&mut inf)),
            },
            Detector::NetworkUngated => crate::detect::score::decide(&self.model.outputs(&mut inf)),
            Detector::Glrt => inf.reference.unwrap_or(0),
        };
        self.last_inference = Some(inf);
        self.last_class = class;
        match self.decider.step(class) {
            Some(Transition::Raised(j)) => {
                let mut offset = None;
                self.refine = None;
                if let Some(st) = &self.state {
                    let (s, i, _) = st.onset_estimate(j as usize - 1);
                    if i > 0.0 {
                        offset = Some(s / i);
                        self.refine = Some(Refine {
                            joint: j,
                            s,
                            i,
                            since_ns: m.sensor_time_ns,
                            emitted: false,
                        });
                    }
                }
                Some(self.event(EventKind::Raised, j, Some(&m), now_ns, offset))
            }
            Some(Transition::Cleared(j)) => {
                self.refine = None;
                Some(self.event(EventKind::Cleared, j, Some(&m), now_ns, None))
            }
            None => self.refined_estimate(&inf, &m, now_ns).or_else(|| {
                (self.bench_every > 0 && self.counters.inferences % self.bench_every == 0).then(
                    || {
                        self.event(
                            EventKind::BenchTick,
                            self.decider.raised(),
                            Some(&m),
                            now_ns,
                            None,
                        )
                    },
                )
            }),
        }
    }

    /// Accumulates the raised joint's evidence; once a second of it is in, the `Estimate`
    /// event with the refined offset.
    fn refined_estimate(
        &mut self,
        inf: &Inference,
        m: &Measurement,
        now_ns: u64,
    ) -> Option<FaultEvent> {
        let r = self.refine.as_mut()?;
        let j = r.joint as usize - 1;
        r.s += inf.sample.s[j];
        r.i += inf.sample.i[j];
        if r.emitted
            || m.sensor_time_ns.saturating_sub(r.since_ns) < ESTIMATE_AFTER_NS
            || r.i <= 0.0
        {
            return None;
        }
        r.emitted = true;
        let (joint, offset) = (r.joint, r.s / r.i);
        Some(self.event(EventKind::Estimate, joint, Some(m), now_ns, Some(offset)))
    }

    /// A producer's final count: the samples it sent after the last one received are lost,
    /// and the next session starts from sequence number 0 (not a restart).
    #[cold]
    fn end_session<F: FnMut(FaultEvent)>(&mut self, s: &PoseSample, now_ns: u64, emit: &mut F) {
        if let Some(e) = self.expected_seq
            && s.seq > e
        {
            self.counters.lost += s.seq - e;
        }
        self.counters.sessions_ended += 1;
        // The next session numbers from 0: what it loses before its first sample arrives is
        // lost too.
        self.expected_seq = Some(0);
        self.forget_producer();
        let mut ev = self.event(
            EventKind::SessionEnded,
            self.decider.raised(),
            None,
            now_ns,
            None,
        );
        ev.trigger_seq = s.seq;
        emit(ev);
    }

    /// What must not be compared across two producers' samples.
    fn forget_producer(&mut self) {
        self.latest = None;
        if let Some(st) = self.state.as_mut() {
            st.clear();
        }
        if let Some(a) = self.align.as_mut() {
            a.clear();
        }
        self.last_sensor_ns = None;
    }

    /// Counts losses and restarts; true when the sequence numbers went back (a new producer).
    fn track_sequence(&mut self, seq: u64) -> bool {
        let mut restarted = false;
        match self.expected_seq {
            Some(e) if seq > e => self.counters.lost += seq - e,
            Some(e) if seq < e => {
                restarted = true;
                // Sequence numbers went back: a new producer. Its first samples must not be
                // compared with the old one's.
                self.counters.restarts += 1;
                self.forget_producer();
            }
            _ => {}
        }
        self.expected_seq = Some(seq + 1);
        restarted
    }

    /// A second restart within [`SOURCE_CONFLICT_NS`] of the one before is no restart but two
    /// sources interleaving on one robot: the `SourceConflict` event, once per episode (a
    /// restart after a quiet stretch starts afresh).
    fn note_restart(&mut self, now_ns: u64) -> Option<FaultEvent> {
        let close = self
            .last_restart_ns
            .is_some_and(|t| now_ns.saturating_sub(t) < SOURCE_CONFLICT_NS);
        self.last_restart_ns = Some(now_ns);
        if !close {
            self.source_conflict = false;
            return None;
        }
        if self.source_conflict {
            return None;
        }
        self.source_conflict = true;
        Some(self.event(
            EventKind::SourceConflict,
            self.decider.raised(),
            None,
            now_ns,
            None,
        ))
    }

    /// Marks the producer silent; returns the `SensorStale` event the first time.
    pub fn mark_stale(&mut self, now_ns: u64) -> Option<FaultEvent> {
        if self.stale || self.counters.samples_in == 0 {
            return None;
        }
        self.stale = true;
        Some(self.event(
            EventKind::SensorStale,
            self.decider.raised(),
            None,
            now_ns,
            None,
        ))
    }

    /// Marks samples as flowing again; returns the `SensorBack` event after a stale period.
    pub fn mark_alive(&mut self, now_ns: u64) -> Option<FaultEvent> {
        if !self.stale {
            return None;
        }
        self.stale = false;
        let latest = self.latest;
        Some(self.event(
            EventKind::SensorBack,
            self.decider.raised(),
            latest.as_ref(),
            now_ns,
            None,
        ))
    }

    /// The `DaemonStarted` event.
    pub fn started_event(&mut self, now_ns: u64) -> FaultEvent {
        self.event(EventKind::DaemonStarted, 0, None, now_ns, None)
    }

    fn event(
        &mut self,
        kind: EventKind,
        joint: u8,
        trigger: Option<&Measurement>,
        now_ns: u64,
        offset_override: Option<f64>,
    ) -> FaultEvent {
        let mut scores = [f64::NAN; 7];
        let mut offset_deg = f64::NAN;
        let mut second_opinion = jointwatch_ipc::wire::NO_SECOND_OPINION;
        if let Some(inf) = &mut self.last_inference {
            // The network's outputs, computed now if the decision did not need them.
            let outputs = self.model.outputs(inf);
            let max = outputs.iter().copied().fold(0.0, f64::max);
            scores[0] = 1.0 - max;
            scores[1..].copy_from_slice(&outputs);
            if (1..=6).contains(&joint) {
                offset_deg = inf.offsets_deg[joint as usize - 1];
            }
            if let Some(r) = inf.reference {
                second_opinion = u32::from(r);
            }
        }
        if let Some(o) = offset_override {
            offset_deg = o;
        }
        let e = FaultEvent {
            robot_id: self.robot_id,
            kind: kind as u32,
            event_seq: self.event_seq,
            joint: u32::from(joint),
            second_opinion_joint: second_opinion,
            offset_deg,
            scores,
            trigger_seq: trigger.map_or(0, |m| m.seq),
            trigger_sensor_time_ns: trigger.map_or(0, |m| m.sensor_time_ns),
            trigger_publish_time_ns: trigger.map_or(0, |m| m.publish_time_ns),
            decision_time_ns: now_ns,
        };
        self.event_seq += 1;
        self.counters.events_out += 1;
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two producers' samples interleaved on one robot: one `SourceConflict` event, not a
    /// silent stream of restarts; a single restart after a quiet stretch raises none.
    #[test]
    fn interleaved_sources_raise_one_conflict_event() {
        let model = Arc::new(crate::detect::registry::load_model("builtin:residual").unwrap());
        let mut e = RobotEngine::new(1, model, DecisionConfig::default(), 0);
        let samples = crate::rig::emulator::healthy_samples(400, 1);
        let mut conflicts = 0;
        let count = |e: &mut RobotEngine, s: &PoseSample, now: u64| {
            let mut n = 0;
            let _ = e.process(s, now, &mut |ev| {
                if ev.kind() == Some(EventKind::SourceConflict) {
                    n += 1;
                }
            });
            n
        };
        // One producer, then a restart 2 s later: no conflict.
        for (k, s) in samples[..100].iter().enumerate() {
            conflicts += count(&mut e, s, k as u64 * 4_000_000);
        }
        let mut restarted = samples[100];
        restarted.seq = 0;
        conflicts += count(&mut e, &restarted, 3_000_000_000);
        assert_eq!((conflicts, e.counters().restarts), (0, 1));
        // Two sources, A at seq 1000.., B at seq 0.., alternating.
        for k in 0..100u64 {
            let mut s = samples[101 + k as usize];
            s.seq = if k % 2 == 0 { 1000 + k } else { k };
            conflicts += count(&mut e, &s, 4_000_000_000 + k * 4_000_000);
        }
        assert_eq!(conflicts, 1, "one event per episode");
        assert!(e.counters().restarts > 40);
    }

    /// A session's final count makes the samples never received lost, at its end and at the
    /// next session's start; the session after a clean end is no restart.
    #[test]
    fn a_final_count_closes_the_session() {
        let model = Arc::new(crate::detect::registry::load_model("builtin:residual").unwrap());
        let mut e = RobotEngine::new(1, model, DecisionConfig::default(), 0);
        let samples = crate::rig::emulator::healthy_samples(300, 1);
        let mut ended = Vec::new();
        // Session 1: seq 0..99 of which 10..19 missing, then 50 more sent but never received.
        for s in samples[..100].iter().filter(|s| !(10..20).contains(&s.seq)) {
            let _ = e.process(s, s.sensor_time_ns, &mut |_| {});
        }
        let end = PoseSample {
            robot_id: 1,
            flags: flags::SESSION_END,
            seq: 150,
            ..PoseSample::default()
        };
        let _ = e.process(&end, 1, &mut |ev| ended.push((ev.kind(), ev.trigger_seq)));
        assert_eq!(ended, [(Some(EventKind::SessionEnded), 150)]);
        assert_eq!((e.counters().samples_in, e.counters().lost), (90, 60));
        // Session 2: its first 5 samples overwritten before the daemon read them.
        for (k, s) in samples[100..200].iter().enumerate().skip(5) {
            let mut s = *s;
            s.seq = k as u64;
            let _ = e.process(&s, s.sensor_time_ns, &mut |_| {});
        }
        let c = e.counters();
        assert_eq!(
            (c.samples_in, c.lost, c.restarts, c.sessions_ended),
            (185, 65, 0, 1)
        );
    }

    /// One sample through an engine: its event, if any (these streams release one each).
    fn step(e: &mut RobotEngine, s: &PoseSample) -> Result<Option<FaultEvent>, Reject> {
        let mut out = None;
        e.process(s, s.sensor_time_ns, &mut |ev| {
            assert!(out.replace(ev).is_none(), "one event per sample here");
        })?;
        Ok(out)
    }

    /// The copy of the step compiled for AVX2 + FMA and the baseline copy give the same
    /// steps, bit for bit (events, scores and offsets), through a fault's raise.
    #[test]
    fn the_avx2_copy_and_the_baseline_copy_agree_exactly() {
        let model = Arc::new(crate::detect::registry::load_model("builtin:residual").unwrap());
        let mut fast = RobotEngine::new(1, model.clone(), DecisionConfig::default(), 7);
        let mut base = RobotEngine::new(1, model, DecisionConfig::default(), 7);
        base.avx2_fma = false;
        let mut events = 0;
        for (k, mut s) in crate::rig::emulator::healthy_samples(600, 1)
            .into_iter()
            .enumerate()
        {
            if k >= 300 {
                // The reported joint 2 is 0.4 deg off the one that made the pose.
                s.joints_deg[1] -= 0.4;
            }
            let (a, b) = (step(&mut fast, &s), step(&mut base, &s));
            if let (Ok(Some(a)), Ok(Some(b))) = (a, b) {
                events += 1;
                // FaultEvent's fields compared as bits (NaN scores included).
                assert_eq!(
                    format!("{:?}", (a.kind, a.joint, a.scores.map(f64::to_bits))),
                    format!("{:?}", (b.kind, b.joint, b.scores.map(f64::to_bits))),
                    "sample {k}"
                );
                assert_eq!(a.offset_deg.to_bits(), b.offset_deg.to_bits(), "sample {k}");
            } else {
                assert_eq!(a, b, "sample {k}");
            }
        }
        assert_eq!(fast.raised_joint(), 2, "the fault is raised");
        assert!(events > 50, "{events} events compared");
    }

    /// The gated engine leaves the network out while the GLRT calls the window healthy and
    /// runs it only for an event's scores: those are the bits the ungated engine, which runs
    /// the network on every sample, reports for the same sample.
    #[test]
    fn scores_computed_on_demand_equal_the_ones_computed_every_sample() {
        let model = Arc::new(crate::detect::registry::load_model("builtin:residual").unwrap());
        let make = |detector| {
            RobotEngine::with_baseline(
                1,
                model.clone(),
                DecisionConfig::default(),
                5,
                None,
                detector,
            )
            .unwrap()
        };
        let (mut lazy, mut eager) = (make(Detector::Network), make(Detector::NetworkUngated));
        let mut compared = 0;
        for (k, mut s) in crate::rig::emulator::healthy_samples(500, 1)
            .into_iter()
            .enumerate()
        {
            if k >= 300 {
                s.joints_deg[4] += 0.3;
            }
            let (a, b) = (step(&mut lazy, &s), step(&mut eager, &s));
            if let (Ok(Some(a)), Ok(Some(b))) = (a, b) {
                assert!(a.scores.iter().all(|x| x.is_finite()), "sample {k}");
                assert_eq!(
                    a.scores.map(f64::to_bits),
                    b.scores.map(f64::to_bits),
                    "sample {k}"
                );
                compared += 1;
            }
        }
        assert!(compared > 60, "{compared} events compared");
        assert_eq!(lazy.raised_joint(), 5, "the fault is raised");
    }
}
