//! The per-robot processing the daemon runs on every sample, and `diagnose` runs on a recorded
//! feed: check, count losses, pair the pose with the joints at its instant, window, features,
//! network, decision, event. Nothing here allocates after construction.
//!
//! [`RobotEngine`] runs the step and holds its named parts: the sample check ([`sample`]), the
//! sequence and its losses ([`sequence`]), whether the producer is heard ([`liveness`]), the
//! pose-joint pairing ([`align`]), the residual window ([`residual_state`]) with the slow
//! change tracked beside it ([`nuisance`], and what the temperatures say of it: [`thermal`]),
//! the model ([`model`]), debounce and hysteresis ([`decision`]), the refined offset of a
//! raised fault ([`refine`]) and the numbered messages out ([`messages`]).

pub mod align;
pub mod decision;
pub mod health;
pub mod liveness;
pub mod messages;
pub mod model;
pub mod nuisance;
pub(crate) mod other_joints;
pub(crate) mod raised_drift;
pub mod refine;
pub mod residual_state;
pub mod sample;
pub mod sequence;
pub mod sequential;
pub mod thermal;

use std::sync::Arc;

use jointwatch_ipc::wire::{RobotState, Verdict};
use jointwatch_ipc::{EventKind, FaultEvent, PoseSample, flags};
use serde::Serialize;

pub use align::StreamAligner;
pub use decision::{Decider, DecisionConfig, Transition};
pub use liveness::Liveness;
pub use messages::{Messages, Opinion};
pub use model::{Inference, InferenceModel, ModelLoadError};
pub use refine::{ESTIMATE_AFTER_NS, OffsetRefiner};
pub use residual_state::{ResidualSetupError, ResidualState};
pub use sample::{Measurement, Reject};
pub use sequence::{Continuity, SOURCE_CONFLICT_NS, SequenceTracker};

use crate::class::{Class, JointId};
use jointwatch_util::named::Named;

/// Which detector decides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Detector {
    /// The model's network (the default). With residual models its fault decision is gated by
    /// the GLRT's chi-square threshold: the network says which joint, the threshold (set for the
    /// false-alarm target) says whether; a classifier trained on finite data cannot promise a
    /// false-alarm rate of one per eight hours by itself.
    Network,
    /// The network alone, ungated (for studies: what the network does without the threshold).
    NetworkUngated,
    /// The model-based reference: a windowed GLRT on the residuals (residual models only).
    Glrt,
    /// The sequential test alone: per-joint CUSUMs over a grid of offset sizes, raised the
    /// sample its evidence passes the threshold for the wanted false alarms per eight hours
    /// and its joint is isolated (a `Suspect` event until then), cleared and reassigned by
    /// sequential tests too, no debounce (residual models only; [`sequential`]).
    Sequential,
    /// The network on the sequential test's statistics (the default): the test says whether
    /// (its evidence past the threshold for the wanted false alarms per eight hours, a joint
    /// isolated by the margin, a `Suspect` event until then), the network says which, from the
    /// GLRT scores of the samples since the onset the test found; cleared and reassigned by
    /// the sequential tests, no debounce. A pose model (the paper's network) has no residual
    /// statistics: there the network decides alone, as [`Detector::Network`].
    #[default]
    #[serde(rename = "network-sequential")]
    NetworkSequential,
}

impl Named for Detector {
    const ALL: &'static [Self] = &[
        Detector::Network,
        Detector::NetworkUngated,
        Detector::Glrt,
        Detector::Sequential,
        Detector::NetworkSequential,
    ];

    fn name(self) -> &'static str {
        match self {
            Detector::Network => "network",
            Detector::NetworkUngated => "network-ungated",
            Detector::Glrt => "glrt",
            Detector::Sequential => "sequential",
            Detector::NetworkSequential => "network-sequential",
        }
    }
}

/// Counters of one robot since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct Counters {
    /// Samples received.
    pub samples_in: u64,
    /// Samples rejected, all reasons.
    pub rejected: u64,
    /// Rejections by [`Reject`] kind, in [`Reject::ALL`] order.
    pub rejected_by: [u64; 7],
    /// Samples lost: gaps in sequence numbers, counted from each session's 0 (a daemon started
    /// under a running producer counts what that session sent before as lost) to its final
    /// count (or to its last sample received, for a session that ended without one).
    pub lost: u64,
    /// Times the producer restarted (sequence numbers went back).
    pub restarts: u64,
    /// Producer sessions that ended with their final count (a session `End`): the
    /// samples of theirs never received are in `lost`.
    #[serde(default)]
    pub sessions_ended: u64,
    /// Inferences run.
    pub inferences: u64,
    /// Fault events made.
    pub events_out: u64,
    /// Verdicts made (when they are asked for).
    #[serde(default)]
    pub verdicts_out: u64,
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

/// The last inference: on which measurement, what it found, what it decided.
struct LastStep {
    measurement: Measurement,
    inference: Inference,
    class: Class,
}

/// One robot's state in the engine.
pub struct RobotEngine {
    robot_id: u32,
    model: Arc<InferenceModel>,
    detector: Detector,
    /// The CPU has AVX2 and FMA (detected when the engine is built).
    avx2_fma: bool,
    /// The residual window (residual models).
    window: Option<ResidualState>,
    /// Pairs poses with the joints at their instant (residual models).
    align: Option<StreamAligner>,
    sequence: SequenceTracker,
    liveness: Liveness,
    decider: Decider,
    /// The sequential test's state (used by [`Detector::Sequential`] and
    /// [`Detector::NetworkSequential`]).
    sequential: sequential::SequentialDecision,
    /// The level past which a joint's estimated offset is a drift, deg.
    drift_warn_deg: f64,
    refiner: OffsetRefiner,
    /// The raised joint's offset followed for growth past the drift warning level.
    raised_drift: raised_drift::RaisedDrift,
    messages: Messages,
    /// The newest accepted measurement (what a `SensorBack` event points at, and what the
    /// next sample's time is checked against).
    latest: Option<Measurement>,
    last_step: Option<LastStep>,
    /// The counts the engine keeps itself (the sequence's are in `sequence`).
    counts: Counters,
}

impl RobotEngine {
    /// An engine for robot `robot_id` with a model and decision settings.
    pub fn new(robot_id: u32, model: Arc<InferenceModel>, decision: DecisionConfig) -> Self {
        Self::with_baseline(robot_id, model, decision, None, Detector::Network)
            .expect("no baseline, network detector")
    }

    /// An engine whose residual features (if the model has them) use a commissioned baseline
    /// (its arm, noise and stream delay), deciding with `detector`.
    pub fn with_baseline(
        robot_id: u32,
        model: Arc<InferenceModel>,
        decision: DecisionConfig,
        baseline: Option<&crate::baseline::Baseline>,
        detector: Detector,
    ) -> Result<Self, EngineSetupError> {
        let mut window = model.new_state(baseline)?;
        // A commissioned cell's links grow as the arm warms and its registrations creep:
        // tracked, not raised.
        if let (Some(w), Some(_)) = (window.as_mut(), baseline) {
            w.track_nuisance(nuisance::WINDOWS);
        }
        // A pose model (the paper's network) has no residual statistics to be fed: by default
        // its network decides alone.
        let detector = match detector {
            Detector::NetworkSequential if window.is_none() => Detector::Network,
            d => d,
        };
        let sequential = matches!(detector, Detector::Sequential | Detector::NetworkSequential);
        if (sequential || detector == Detector::Glrt) && window.is_none() {
            return Err(EngineSetupError::NoReference(model.name.clone()));
        }
        if baseline.is_some() && window.is_none() {
            return Err(EngineSetupError::BaselineUnused(model.name.clone()));
        }
        Ok(RobotEngine {
            robot_id,
            model,
            detector,
            avx2_fma: jointwatch_util::cpu::has_avx2_fma(),
            align: window
                .is_some()
                .then(|| StreamAligner::new(baseline.map_or(0.0, |b| b.stream_delay_ms))),
            window,
            sequence: SequenceTracker::new(),
            liveness: Liveness::new(),
            // The sequential test's statistic carries its own evidence: no debounce.
            decider: Decider::new(if sequential {
                DecisionConfig {
                    raise_after: 1,
                    switch_after: 1,
                    clear_after: 1,
                    ..decision
                }
            } else {
                decision
            }),
            sequential: sequential::SequentialDecision::new(decision.false_alarm_per_8h)
                .with_wander(baseline.and_then(|b| b.wander)),
            drift_warn_deg: decision.drift_warn_deg,
            refiner: OffsetRefiner::new(),
            raised_drift: raised_drift::RaisedDrift::default(),
            messages: Messages::new(robot_id),
            latest: None,
            last_step: None,
            counts: Counters::default(),
        })
    }

    /// Every joint's estimated offset from its commissioned zero, once the motion has told
    /// the six apart (residual models; [`health`]).
    pub fn joint_health(&self) -> Option<health::HealthEstimate> {
        self.window.as_ref()?.health()
    }

    /// Counters so far.
    pub fn counters(&self) -> Counters {
        Counters {
            lost: self.sequence.lost(),
            restarts: self.sequence.restarts(),
            sessions_ended: self.sequence.sessions_ended(),
            events_out: self.messages.events_made(),
            verdicts_out: self.messages.verdicts_made(),
            ..self.counts
        }
    }

    /// Inferences run so far (the one count the hot path reads).
    #[inline]
    pub fn inferences(&self) -> u64 {
        self.counts.inferences
    }

    pub fn model(&self) -> &InferenceModel {
        &self.model
    }

    /// The robot's state as the status heartbeat reports it.
    pub fn state(&self) -> RobotState {
        if self.liveness.is_stale() {
            RobotState::Stale
        } else if self.counts.samples_in == 0 {
            RobotState::Waiting
        } else if self.decider.raised().is_some() {
            RobotState::Faulty
        } else {
            RobotState::Healthy
        }
    }

    /// The per-sample decision of the last inference.
    pub fn last_decision(&self) -> Class {
        self.last_step.as_ref().map_or(Class::Healthy, |s| s.class)
    }

    /// The last inference's own projections on the joints' Jacobian columns (residual
    /// models): what every residual test of this sample starts from.
    pub fn last_projection(&self) -> Option<crate::residual::Projection> {
        self.window.as_ref()?;
        self.last_step.as_ref().map(|s| s.inference.sample)
    }

    /// The slow change that is not a fault tracked so far (the links' growth, the
    /// registrations' creep; zero as commissioned), where a commissioned baseline is in use.
    pub fn tracked_nuisance(&self) -> Option<nuisance::Nuisance> {
        self.window.as_ref().and_then(|w| w.nuisance())
    }

    /// What a restarted engine would need to go on tracking from here (see
    /// [`Self::resume_tracking`]), where a commissioned baseline is in use.
    pub fn tracked_state(&self) -> Option<nuisance::TrackedState> {
        self.window.as_ref().and_then(|w| w.tracked_state())
    }

    /// The links' growth per K of the joints' mean temperature this engine has fitted, once
    /// the temperatures have spread enough to fix it.
    pub fn growth_per_k(&self) -> Option<f64> {
        self.window.as_ref().and_then(|w| w.growth_per_k())
    }

    /// Goes on tracking from a state an earlier engine on the same commissioning saved
    /// (`nuisance::TrackedState::is_plausible` checked by the caller), before the first
    /// sample.
    pub fn resume_tracking(&mut self, saved: &nuisance::TrackedState) {
        if let Some(w) = self.window.as_mut() {
            w.resume_nuisance(saved);
        }
    }

    /// The joint currently raised.
    pub fn raised_joint(&self) -> Option<JointId> {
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
        self.counts.samples_in += 1;
        // Every sample on this robot's service takes a sequence number, even one that is
        // rejected (a foreign robot id included): otherwise it would count as lost.
        if self.sequence.take(s.seq) == Continuity::Restarted {
            // A new producer: its first samples must not be compared with the old one's.
            self.forget_producer();
            if self.sequence.conflict_begins(now_ns) {
                emit(self.event(EventKind::SourceConflict, None, now_ns));
            }
        }
        if s.flags & flags::SOURCE_RESTARTED != 0 {
            self.source_restarted(now_ns, emit);
        }
        if s.flags & flags::NOT_MEASURABLE != 0 {
            return Err(self.reject(Reject::NotMeasurable));
        }
        let last_sensor_ns = self.latest.map(|m| m.sensor_time_ns);
        let m = match sample::check(s, self.robot_id, last_sensor_ns) {
            Ok(m) => m,
            Err(r) => return Err(self.reject(r)),
        };
        if self.window.is_some() && m.joints.is_none() {
            return Err(self.reject(Reject::NoJoints));
        }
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
        self.counts.unpaired = self.align.as_ref().map_or(0, StreamAligner::unpaired);
        Ok(())
    }

    #[cold]
    fn reject(&mut self, r: Reject) -> Reject {
        self.counts.rejected += 1;
        self.counts.rejected_by[r.index()] += 1;
        r
    }

    /// One measurement (paired with its joints) through the model and the decision; the
    /// event it leads to, if any.
    #[inline(always)]
    // Long (136 lines): the inlined per-sample path: one inference through the nuisance gate,
    // other-joint moves, the detector's decision and the decider's transition, in order
    fn step(&mut self, m: &Measurement, now_ns: u64) -> Option<FaultEvent> {
        let m = *m;
        let mut inf = self.model.infer(&m, self.window.as_mut())?;
        self.counts.inferences += 1;
        if let Some(w) = self.window.as_mut() {
            // The nuisance follows the arm beside a raised fault, and waits while one is
            // suspected ([`nuisance`]).
            let gate = match (self.decider.raised(), inf.reference) {
                (Some(j), _) => nuisance::NuisanceGate::Raised(j.index()),
                (None, Some(Class::Healthy)) => nuisance::NuisanceGate::Healthy,
                (None, _) => nuisance::NuisanceGate::Hold,
            };
            w.settle_nuisance(gate);
        }
        // Two or more joints off: once another is named beside the raised one, none replaces
        // another, and the fault clears once the named offsets no longer explain the samples
        // ([`other_joints`]).
        // The raised joint itself is dropped once the joints named beside it explain the
        // samples without it (a `Reassigned` event to the first of them, with its offset
        // fitted beside theirs: its own window's estimate takes theirs in).
        let mut moved = None;
        if let Some(w) = self.window.as_mut() {
            moved = w.other_joints().take_moved();
            if let Some((joint, deg)) = moved {
                self.sequential.move_raised(joint, deg);
            }
            if let Some(gone) = w.other_joints().named() {
                self.sequential.hold_raised_joint(gone);
            }
        }
        // The network runs only when the decision needs it (gated: only past the threshold).
        let class = match self.detector {
            Detector::Network => match inf.reference {
                Some(Class::Healthy) => Class::Healthy,
                _ => crate::score::decide(&self.model.outputs(&mut inf)),
            },
            Detector::NetworkUngated => crate::score::decide(&self.model.outputs(&mut inf)),
            Detector::Glrt => inf.reference.unwrap_or(Class::Healthy),
            Detector::Sequential => {
                self.sequential
                    .decide(&inf.sample, m.sensor_time_ns, self.decider.raised())
            }
            Detector::NetworkSequential => {
                let (model, sample) = (&self.model, inf.sample);
                let decided = &mut inf;
                self.sequential.decide_naming(
                    &sample,
                    m.sensor_time_ns,
                    self.decider.raised(),
                    |run, _, h| {
                        let (x, y) = model.on_sequential_run(run, h)?;
                        (decided.input, decided.outputs) = (x, Some(y));
                        crate::score::decide(&y).joint()
                    },
                )
            }
        };
        let sample = inf.sample;
        self.last_step = Some(LastStep {
            measurement: m,
            inference: inf,
            class,
        });
        match self.decider.step(class) {
            Some(t @ (Transition::Raised(j) | Transition::Reassigned(j))) => {
                self.refiner.stop();
                self.raised_drift.start(j, m.sensor_time_ns);
                self.follow_other_joints(t);
                let offset = self.window.as_ref().and_then(|w| {
                    let (s, i, _) = w.onset_estimate(j.index());
                    self.refiner.start(j, s, i, m.sensor_time_ns)
                });
                let offset = moved
                    .filter(|&(to, _)| to == j)
                    .map(|(_, deg)| deg)
                    .or(offset);
                let kind = if matches!(t, Transition::Raised(_)) {
                    EventKind::Raised
                } else {
                    EventKind::Reassigned
                };
                Some(self.event_on(kind, Some(j), &m, now_ns, offset))
            }
            Some(Transition::Cleared(j)) => {
                self.refiner.stop();
                self.raised_drift.stop();
                if let Some(w) = self.window.as_mut() {
                    w.other_joints().stop();
                }
                Some(self.event_on(EventKind::Cleared, Some(j), &m, now_ns, None))
            }
            None => {
                if let Some(s) = self.sequential.take_suspicion() {
                    return Some(self.suspect_event(&m, now_ns, s));
                }
                let raised = self.decider.raised();
                let warn = self.drift_warn_deg;
                self.raised_drift.take(&sample, m.sensor_time_ns, warn);
                let t_ns = m.sensor_time_ns;
                let other = self
                    .window
                    .as_mut()
                    .and_then(|w| w.other_joints().take_drift(t_ns));
                if let Some(d) = other
                    .or_else(|| self.raised_drift.take_drift())
                    .or_else(|| {
                        self.window
                            .as_mut()
                            .and_then(|w| w.take_drift(warn, raised))
                    })
                {
                    let offset = Some(d.offset_deg);
                    return Some(self.event_on(
                        EventKind::Drift,
                        Some(d.joint),
                        &m,
                        now_ns,
                        offset,
                    ));
                }
                // With other joints named, each joint's refined offset is the one fitted
                // beside theirs: one joint's own fit takes in the others'.
                let others = self.window.as_mut().map(|w| w.other_joints());
                let (j, offset) = match self.refiner.add(&sample, t_ns) {
                    Some((j, own)) => {
                        // The test that the offset has gone now weighs it against the
                        // refined offset, not the one at the raise.
                        self.sequential.refine_raised(own);
                        (j, others.and_then(|o| o.offset_of(j)).unwrap_or(own))
                    }
                    None => others?.take_estimate(t_ns, ESTIMATE_AFTER_NS)?,
                };
                Some(self.event_on(EventKind::Estimate, Some(j), &m, now_ns, Some(offset)))
            }
        }
    }

    /// A fault raised or reassigned: under the sequential detectors other joints off beside
    /// it are searched for ([`other_joints`]), at the sequential test's threshold and margin.
    fn follow_other_joints(&mut self, t: Transition) {
        let sequential = matches!(
            self.detector,
            Detector::Sequential | Detector::NetworkSequential
        );
        let (h, warn) = (self.sequential.threshold_nats(), self.drift_warn_deg);
        let Some(s) = self.window.as_mut().map(|w| w.other_joints()) else {
            return;
        };
        match t {
            Transition::Raised(j) if sequential => s.start(
                j,
                h,
                crate::residual::sequential::isolation_margin_nats(
                    crate::residual::sequential::WRONG_ISOLATION,
                ),
                warn,
            ),
            Transition::Reassigned(j) => s.reassign(j),
            _ => {}
        }
    }

    /// The verdict on the last sample inferred on, decided at `now_ns` (`None` before the
    /// first inference). Runs the network now if the decision did not need it.
    pub fn verdict(&mut self, now_ns: u64) -> Option<Verdict> {
        let opinion = self.opinion()?;
        let raised = self.decider.raised();
        let last = self.last_step.as_ref()?;
        Some(
            self.messages
                .verdict(&last.measurement, last.class, raised, &opinion, now_ns),
        )
    }

    /// What the last inference thinks (the network's outputs computed now if the decision did
    /// not need them).
    fn opinion(&mut self) -> Option<Opinion> {
        let last = self.last_step.as_mut()?;
        let outputs = self.model.outputs(&mut last.inference);
        Some(Opinion::new(
            &outputs,
            last.inference.offsets_deg,
            last.inference.reference,
        ))
    }

    /// A producer's final count (its [`jointwatch_ipc::SessionKind::End`], taken once every
    /// sample queued before it is processed): the samples it sent after the last one received
    /// are lost, and the next session starts from sequence number 0 (not a restart). Returns
    /// the `SessionEnded` event (its `trigger_seq` the count) and the samples lost since the
    /// last session ended.
    #[cold]
    pub fn end_session(&mut self, count: u64, now_ns: u64) -> (FaultEvent, u64) {
        let lost = self.sequence.end_session(count);
        self.forget_producer();
        let mut ev = self.event(EventKind::SessionEnded, self.decider.raised(), now_ns);
        ev.trigger_seq = count;
        (ev, lost)
    }

    /// The pose source restarted ([`flags::SOURCE_RESTARTED`]): what came before is forgotten,
    /// and the break is reported as a stale period (back with the next measurable sample).
    #[cold]
    fn source_restarted<F: FnMut(FaultEvent)>(&mut self, now_ns: u64, emit: &mut F) {
        self.forget_producer();
        if let Some(e) = self.mark_stale(now_ns) {
            emit(e);
        }
    }

    /// What must not be compared across two producers' samples.
    fn forget_producer(&mut self) {
        self.latest = None;
        if let Some(w) = self.window.as_mut() {
            w.clear();
        }
        if let Some(a) = self.align.as_mut() {
            a.clear();
        }
        self.sequential.reset();
        self.raised_drift.stop();
    }

    /// Marks the producer silent; returns the `SensorStale` event the first time.
    pub fn mark_stale(&mut self, now_ns: u64) -> Option<FaultEvent> {
        self.liveness
            .go_stale(self.counts.samples_in > 0)
            .then(|| self.event(EventKind::SensorStale, self.decider.raised(), now_ns))
    }

    /// Marks the producer stale when nothing has shown it alive for `stale_ns`; returns the
    /// `SensorStale` event the first time.
    pub fn check_stale(&mut self, now_ns: u64, stale_ns: u64) -> Option<FaultEvent> {
        if self.liveness.is_due(now_ns, stale_ns) {
            self.mark_stale(now_ns)
        } else {
            None
        }
    }

    /// When the producer turns stale if nothing comes (None when it is, or never sent).
    pub fn stale_deadline(&self, stale_ns: u64) -> Option<u64> {
        self.liveness.deadline(stale_ns)
    }

    /// Whether any sample (flagged or not) arrived since the last call: a robot that is stale
    /// or waiting and hears nothing at all may have a subscriber iceoryx2 left unconnected.
    pub fn heard_since_beat(&mut self) -> bool {
        self.liveness.take_heard_since_beat()
    }

    /// A sample arrived (before it is processed): a measurable one is a sign of life. Returns
    /// the `SensorBack` event after a stale period.
    #[inline]
    pub fn mark_alive(&mut self, now_ns: u64, measurable: bool) -> Option<FaultEvent> {
        if !self.liveness.heard(now_ns, measurable) {
            return None;
        }
        self.back_event(now_ns)
    }

    #[cold]
    fn back_event(&mut self, now_ns: u64) -> Option<FaultEvent> {
        let opinion = self.opinion();
        let (raised, latest) = (self.decider.raised(), self.latest);
        Some(self.messages.event(
            EventKind::SensorBack,
            raised,
            latest.as_ref(),
            now_ns,
            opinion.as_ref(),
            None,
        ))
    }

    /// The `DaemonStarted` event.
    pub fn started_event(&mut self, now_ns: u64) -> FaultEvent {
        self.event(EventKind::DaemonStarted, None, now_ns)
    }

    /// An event no sample triggered.
    fn event(&mut self, kind: EventKind, joint: Option<JointId>, now_ns: u64) -> FaultEvent {
        let opinion = self.opinion();
        self.messages
            .event(kind, joint, None, now_ns, opinion.as_ref(), None)
    }

    /// An event sample `m` triggered.
    #[inline]
    /// The `Suspect` event of a suspicion: no joint, the threshold and each joint's evidence
    /// in place of the scores.
    #[cold]
    fn suspect_event(
        &mut self,
        m: &Measurement,
        now_ns: u64,
        s: sequential::Suspicion,
    ) -> FaultEvent {
        let mut e = self.event_on(EventKind::Suspect, None, m, now_ns, None);
        e.scores = [
            s.threshold_nats,
            s.nats[0],
            s.nats[1],
            s.nats[2],
            s.nats[3],
            s.nats[4],
            s.nats[5],
        ];
        e.offset_deg = f64::NAN;
        e
    }

    fn event_on(
        &mut self,
        kind: EventKind,
        joint: Option<JointId>,
        m: &Measurement,
        now_ns: u64,
        offset_deg: Option<f64>,
    ) -> FaultEvent {
        let opinion = self.opinion();
        self.messages
            .event(kind, joint, Some(m), now_ns, opinion.as_ref(), offset_deg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two producers' samples interleaved on one robot: one `SourceConflict` event, not a
    /// silent stream of restarts; a single restart after a quiet stretch raises none.
    #[test]
    fn interleaved_sources_raise_one_conflict_event() {
        let model = Arc::new(crate::registry::load_model("builtin:residual").unwrap());
        let mut e = RobotEngine::new(1, model, DecisionConfig::default());
        let samples = jointwatch_rig::emulator::healthy_samples(400, 1);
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
        let model = Arc::new(crate::registry::load_model("builtin:residual").unwrap());
        let mut e = RobotEngine::new(1, model, DecisionConfig::default());
        let samples = jointwatch_rig::emulator::healthy_samples(300, 1);
        let mut ended = Vec::new();
        // Session 1: seq 0..99 of which 10..19 missing, then 50 more sent but never received.
        for s in samples[..100].iter().filter(|s| !(10..20).contains(&s.seq)) {
            let _ = e.process(s, s.sensor_time_ns, &mut |_| {});
        }
        let (ev, lost) = e.end_session(150, 1);
        ended.push((ev.kind(), ev.trigger_seq));
        assert_eq!((ended[0], lost), ((Some(EventKind::SessionEnded), 150), 60));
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

    /// A sample flagged as the first after the pose source restarted makes the engine forget
    /// what came before and report the break: stale at it, back with the next sample.
    #[test]
    fn a_restarted_source_is_reported_as_a_stale_period() {
        let model = Arc::new(crate::registry::load_model("builtin:residual").unwrap());
        let mut e = RobotEngine::new(1, model, DecisionConfig::default());
        let samples = jointwatch_rig::emulator::healthy_samples(200, 1);
        let mut kinds = Vec::new();
        for s in &samples[..100] {
            let _ = e.process(s, s.sensor_time_ns, &mut |ev| kinds.push(ev.kind()));
        }
        kinds.clear();
        let mut restarted = samples[100];
        restarted.flags |= flags::SOURCE_RESTARTED;
        let _ = e.process(&restarted, restarted.sensor_time_ns, &mut |ev| {
            kinds.push(ev.kind())
        });
        assert_eq!(kinds, [Some(EventKind::SensorStale)]);
        assert_eq!(e.state(), RobotState::Stale);
        let back = e
            .mark_alive(samples[101].sensor_time_ns, true)
            .map(|ev| ev.kind());
        assert_eq!(back, Some(Some(EventKind::SensorBack)));
        // It was a break in the pose stream, not a lost sample or a new producer.
        let c = e.counters();
        assert_eq!((c.lost, c.restarts), (0, 0));
    }

    /// The sequential detector raises an offset on its joint, and sooner than the windowed
    /// reference on the same samples (it needs no window to fill and no debounce).
    #[test]
    fn the_sequential_detector_raises_the_joint_sooner_than_the_window() {
        let model = Arc::new(crate::registry::load_model("builtin:residual").unwrap());
        let make = |d| {
            RobotEngine::with_baseline(1, model.clone(), DecisionConfig::default(), None, d)
                .unwrap()
        };
        let (mut seq, mut glrt) = (make(Detector::Sequential), make(Detector::Glrt));
        let mut raised = [None, None];
        for (k, mut s) in jointwatch_rig::emulator::healthy_samples(600, 1)
            .into_iter()
            .enumerate()
        {
            if k >= 300 {
                s.joints_deg[1] -= 0.2;
            }
            for (n, e) in [&mut seq, &mut glrt].into_iter().enumerate() {
                let _ = e.process(&s, s.sensor_time_ns, &mut |ev| {
                    if ev.kind() == Some(EventKind::Raised) && raised[n].is_none() {
                        raised[n] = Some((k, ev.joint));
                    }
                });
            }
        }
        let (Some((ks, js)), Some((kg, jg))) = (raised[0], raised[1]) else {
            panic!("both raise: {raised:?}");
        };
        assert_eq!((js, jg), (2, 2), "{raised:?}");
        assert!(ks >= 300 && ks < kg, "sequential at {ks}, window at {kg}");
    }

    /// The network on the sequential statistics (the default) raises the offset's joint at the
    /// sample the sequential test isolates it, and its event carries the network's own outputs
    /// on the samples since the onset, naming that joint; a pose model under the default has
    /// no residual statistics and its network decides alone.
    #[test]
    fn the_network_names_the_joint_on_the_sequential_statistics() {
        let model = Arc::new(crate::registry::load_model("builtin:residual").unwrap());
        let make = |d| {
            RobotEngine::with_baseline(1, model.clone(), DecisionConfig::default(), None, d)
                .unwrap()
        };
        assert_eq!(Detector::default(), Detector::NetworkSequential);
        let (mut net, mut seq) = (
            make(Detector::NetworkSequential),
            make(Detector::Sequential),
        );
        let mut raised: [Option<(usize, FaultEvent)>; 2] = [None, None];
        for (k, mut s) in jointwatch_rig::emulator::healthy_samples(600, 1)
            .into_iter()
            .enumerate()
        {
            if k >= 300 {
                s.joints_deg[2] += 0.15;
            }
            for (n, e) in [&mut net, &mut seq].into_iter().enumerate() {
                let _ = e.process(&s, s.sensor_time_ns, &mut |ev| {
                    if ev.kind() == Some(EventKind::Raised) && raised[n].is_none() {
                        raised[n] = Some((k, ev));
                    }
                });
            }
        }
        let (Some((kn, en)), Some((ks, es))) = (raised[0], raised[1]) else {
            panic!("both raise: {raised:?}");
        };
        assert_eq!((kn, en.joint), (ks, es.joint));
        assert_eq!(en.joint, 3, "{en:?}");
        assert!(kn >= 300, "raised at {kn}, before the onset");
        // Healthy, then joints 1..6: the network's own output for joint 3 decided.
        let best = (1..7).max_by(|&a, &b| en.scores[a].total_cmp(&en.scores[b]));
        assert_eq!(best, Some(3), "{:?}", en.scores);
        assert!(en.scores[3] >= 0.5, "{:?}", en.scores);
        let paper = Arc::new(crate::registry::load_model("builtin:paper").unwrap());
        let e = RobotEngine::with_baseline(
            1,
            paper,
            DecisionConfig::default(),
            None,
            Detector::default(),
        );
        assert!(e.is_ok(), "a pose model under the default detector");
    }

    /// One sample through an engine: its event, if any (these streams release one each), and
    /// its verdict.
    fn step(
        e: &mut RobotEngine,
        s: &PoseSample,
    ) -> Result<(Option<FaultEvent>, Option<Verdict>), Reject> {
        let mut out = None;
        e.process(s, s.sensor_time_ns, &mut |ev| {
            assert!(out.replace(ev).is_none(), "one event per sample here");
        })?;
        Ok((out, e.verdict(s.sensor_time_ns)))
    }

    /// The fields of a verdict or event as bits (NaN scores included).
    fn bits(v: &Verdict) -> String {
        format!(
            "{:?}",
            (
                v.class,
                v.raised_joint,
                v.second_opinion_joint,
                v.sample_seq,
                v.scores.map(f64::to_bits),
                v.offset_deg.to_bits()
            )
        )
    }

    /// The copy of the step compiled for AVX2 + FMA and the baseline copy give the same
    /// steps, bit for bit (events, verdicts, scores and offsets), through a fault's raise.
    #[test]
    fn the_avx2_copy_and_the_baseline_copy_agree_exactly() {
        let model = Arc::new(crate::registry::load_model("builtin:residual").unwrap());
        let mut fast = RobotEngine::new(1, model.clone(), DecisionConfig::default());
        let mut base = RobotEngine::new(1, model, DecisionConfig::default());
        base.avx2_fma = false;
        let (mut events, mut verdicts) = (0, 0);
        for (k, mut s) in jointwatch_rig::emulator::healthy_samples(600, 1)
            .into_iter()
            .enumerate()
        {
            if k >= 300 {
                // The reported joint 2 is 0.4 deg off the one that made the pose.
                s.joints_deg[1] -= 0.4;
            }
            let (a, b) = (step(&mut fast, &s), step(&mut base, &s));
            let (Ok((ea, va)), Ok((eb, vb))) = (a, b) else {
                assert_eq!(a, b, "sample {k}");
                continue;
            };
            if let (Some(a), Some(b)) = (ea, eb) {
                events += 1;
                assert_eq!(
                    format!("{:?}", (a.kind, a.joint, a.scores.map(f64::to_bits))),
                    format!("{:?}", (b.kind, b.joint, b.scores.map(f64::to_bits))),
                    "sample {k}"
                );
                assert_eq!(a.offset_deg.to_bits(), b.offset_deg.to_bits(), "sample {k}");
            } else {
                assert_eq!(ea, eb, "sample {k}");
            }
            assert_eq!(va.map(|v| bits(&v)), vb.map(|v| bits(&v)), "sample {k}");
            verdicts += usize::from(va.is_some());
        }
        assert_eq!(
            fast.raised_joint().map(JointId::number),
            Some(2),
            "the fault is raised"
        );
        assert!(
            events >= 2 && verdicts > 500,
            "{events} events, {verdicts} verdicts compared"
        );
    }

    /// The gated engine leaves the network out while the GLRT calls the window healthy and
    /// runs it only for a message's scores: those are the bits the ungated engine, which runs
    /// the network on every sample, reports for the same sample.
    #[test]
    fn scores_computed_on_demand_equal_the_ones_computed_every_sample() {
        let model = Arc::new(crate::registry::load_model("builtin:residual").unwrap());
        let make = |detector| {
            RobotEngine::with_baseline(1, model.clone(), DecisionConfig::default(), None, detector)
                .unwrap()
        };
        let (mut lazy, mut eager) = (make(Detector::Network), make(Detector::NetworkUngated));
        let mut compared = 0;
        for (k, mut s) in jointwatch_rig::emulator::healthy_samples(500, 1)
            .into_iter()
            .enumerate()
        {
            if k >= 300 {
                s.joints_deg[4] += 0.3;
            }
            let (Ok((_, Some(a))), Ok((_, Some(b)))) = (step(&mut lazy, &s), step(&mut eager, &s))
            else {
                continue;
            };
            if k % 5 == 0 {
                assert!(a.scores.iter().all(|x| x.is_finite()), "sample {k}");
                assert_eq!(
                    a.scores.map(f64::to_bits),
                    b.scores.map(f64::to_bits),
                    "sample {k}"
                );
                compared += 1;
            }
        }
        assert!(compared > 60, "{compared} verdicts compared");
        assert_eq!(
            lazy.raised_joint().map(JointId::number),
            Some(5),
            "the fault is raised"
        );
    }
}
