//! One robot inside the daemon: its input ([`pose_in`]), its engine, its outputs
//! ([`outputs`]), its producer's session ([`session`]), its processing-time histogram, and the
//! hot path (drain the subscriber, process, publish events).

mod outputs;
mod pose_in;
mod session;

use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use jointwatch_ipc::wire::RobotState;
use jointwatch_ipc::{FaultEvent, IpcError, PoseSample, RobotName};

use super::RobotSummary;
use jointwatch_detect::class::JointId;
use jointwatch_detect::engine::{Reject, RobotEngine};
use outputs::{FaultOut, StatusOut, VerdictOut};
use pose_in::PoseIn;
use session::{End, SessionPorts};

/// Most samples taken off the subscriber before they are processed (all of them on loan at
/// once: the pose service allows as many).
pub const BATCH: usize = jointwatch_ipc::services::qos::POSE_MAX_BORROWED;

/// Log at most one rejection line per robot per this many ns.
const REJECT_LOG_EVERY_NS: u64 = 1_000_000_000;

/// Rejections logged at most once a second, with the count since the last line.
#[derive(Debug, Default)]
struct RejectLog {
    last_log_ns: u64,
    unlogged: u64,
}

impl RejectLog {
    fn note(&mut self, robot: &RobotName, r: Reject, now: u64) {
        self.unlogged += 1;
        if now.saturating_sub(self.last_log_ns) >= REJECT_LOG_EVERY_NS {
            tracing::warn!(robot = %robot, reason = r.name(), "rejected {} sample(s) since the last report", self.unlogged);
            self.unlogged = 0;
            self.last_log_ns = now;
        }
    }
}

/// One robot in the daemon: its input, its engine, its outputs, its processing-time histogram.
pub(super) struct RobotPorts {
    name: RobotName,
    pub(super) input: PoseIn,
    pub(super) engine: RobotEngine,
    faults: FaultOut,
    verdicts: Option<VerdictOut>,
    status: StatusOut,
    session: SessionPorts,
    hist: Histogram<u64>,
    rejects: RejectLog,
}

impl RobotPorts {
    pub(super) fn open(
        node: &Node<ipc::Service>,
        name: &RobotName,
        engine: RobotEngine,
        status_interval_ms: u64,
        verdict_every: u64,
    ) -> Result<Self, IpcError> {
        let taken = || served(name);
        // The outputs first, the pose subscriber last: a robot whose pose service has the
        // daemon's subscriber is fully served (what producers and tests wait for).
        let faults = FaultOut::open(node, name, taken)?;
        let verdicts = match verdict_every {
            0 => None,
            every => Some(VerdictOut::open(node, name, every, taken)?),
        };
        let status = StatusOut::open(node, name, &engine, status_interval_ms, taken)?;
        let session = SessionPorts::open(node, name)?;
        Ok(RobotPorts {
            session,
            input: PoseIn::open(node, name)?,
            faults,
            verdicts,
            status,
            engine,
            hist: Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid histogram bounds"),
            rejects: RejectLog::default(),
            name: name.clone(),
        })
    }

    /// Drains after a wake-up, and consumes the wake-up.
    #[inline]
    pub(super) fn on_wakeup(&mut self, clock: fn() -> u64, budget: &mut u64) {
        // Drain first, so that consuming the wake-up (a syscall) is off the latency path; then
        // drain again for a sample whose notification the consumption may have swallowed.
        self.drain(clock, budget);
        self.input.woke();
        self.drain(clock, budget);
        self.end_session(clock, budget);
    }

    /// A sweep: drains whether or not a wake-up came. A producer's notifier can stay
    /// unconnected to this listener (iceoryx2 connects it once, when the listener list
    /// changes, and gives up silently if that fails): its samples would then wait for a sweep.
    /// When sweeps keep finding samples no wake-up announced, returns a new listener to
    /// replace this one with. Not on the hot path.
    pub(super) fn sweep(
        &mut self,
        clock: fn() -> u64,
        budget: &mut u64,
    ) -> Option<Listener<ipc::Service>> {
        let found = self.drain(clock, budget);
        self.end_session(clock, budget);
        self.input.after_sweep(found)
    }

    /// Takes a producer's end of session, the samples queued before it first, and answers it.
    /// Off the latency path: after the samples of a wake-up, and each sweep.
    pub(super) fn end_session(&mut self, clock: fn() -> u64, budget: &mut u64) {
        let Some(end) = self.session.take_end() else {
            return;
        };
        self.drain(clock, budget);
        match end {
            End::New(count) => {
                let (event, lost) = self.engine.end_session(count, clock());
                self.publish(&event);
                log_event(&self.name, &event);
                self.session.answer(count, lost);
            }
            End::Repeated => self.session.answer_again(),
        }
    }

    /// iceoryx2 sometimes leaves a running subscriber unconnected to a publisher that started
    /// after it (eclipse-iceoryx/iceoryx2#129): a restarted producer then publishes and the
    /// daemon hears nothing, for good. Called once a heartbeat. Not on the hot path.
    /// A robot stale only because its producer flags the cell as not measurable still hears
    /// it: that is no deafness, and a new subscriber would only risk a sample in the swap.
    pub(super) fn reconnect_if_deaf(&mut self) {
        let heard = self.engine.heard_since_beat();
        let silent =
            matches!(self.engine.state(), RobotState::Stale | RobotState::Waiting) && !heard;
        self.input.reconnect_if_deaf(silent);
    }

    pub(super) fn announce_start(&mut self, now: u64) {
        let e = self.engine.started_event(now);
        self.publish(&e);
        tracing::info!(robot = %self.name, model = %self.engine.model().name, "serving");
    }

    /// The hot path: every queued sample through the engine; events out. No allocation.
    ///
    /// Samples are taken off the subscriber in batches of up to [`BATCH`] (all on loan, then
    /// copied out and handed back in a row), then processed one after the other: the receive
    /// path and the engine each run back to back, warm in the caches, instead of alternating.
    /// With one sample queued (a robot at its nominal rate) a batch is that one sample. At most
    /// `budget` samples are taken (what is left of the run's sample limit), and counted off it.
    #[inline]
    pub(super) fn drain(&mut self, clock: fn() -> u64, budget: &mut u64) -> usize {
        let mut total = 0;
        let mut batch = [PoseSample::default(); BATCH];
        let mut on_loan: [Option<Sample<ipc::Service, PoseSample, ()>>; BATCH] = Default::default();
        loop {
            // The whole batch is taken first, each sample's cache lines prefetched as it comes
            // (the producer's core wrote them), then copied out and handed back in a row: the
            // queue the hand-backs go through stays in this core's cache for the burst instead
            // of moving between the cores with every sample. The pose service lets a
            // subscriber hold a batch on loan.
            let mut n = 0;
            while n < BATCH && (n as u64) < *budget {
                match self.input.subscriber.receive() {
                    Ok(Some(s)) => {
                        prefetch(s.payload());
                        on_loan[n] = Some(s);
                        n += 1;
                    }
                    Ok(None) => break,
                    Err(e) => {
                        self.input.receive_errors += 1;
                        if self.input.receive_errors.is_power_of_two() {
                            tracing::warn!(robot = %self.name, "receive failed ({} times): {e:?}", self.input.receive_errors);
                        }
                        break;
                    }
                }
            }
            for (copy, held) in batch.iter_mut().zip(&mut on_loan[..n]) {
                if let Some(s) = held.take() {
                    *copy = *s.payload();
                }
            }
            if n == 0 {
                break;
            }
            total += n;
            *budget -= n as u64;
            self.session.sample_arrived();
            // One clock read per sample, plus one per batch: each read ends one sample's
            // processing (engine and any event out, not the receive) and starts the next's.
            let mut t0 = clock();
            for sample in &batch[..n] {
                // A sample that says the cell cannot be measured is no sign of life: a cell
                // that stays so goes stale.
                let measurable = sample.flags & jointwatch_ipc::flags::NOT_MEASURABLE == 0;
                if let Some(back) = self.engine.mark_alive(t0, measurable) {
                    tracing::info!(robot = %self.name, "samples are back");
                    self.publish(&back);
                }
                let (faults, name) = (&mut self.faults, &self.name);
                let done = self.engine.process(sample, t0, &mut |event| {
                    faults.publish(name, &event);
                    log_event(name, &event);
                });
                match done {
                    Ok(()) => {
                        if let Some(v) = self.verdicts.as_mut() {
                            v.maybe_publish(&mut self.engine, t0);
                        }
                    }
                    Err(r) => self.rejects.note(&self.name, r, t0),
                }
                let t1 = clock();
                let _ = self.hist.record(t1.saturating_sub(t0).max(1));
                t0 = t1;
            }
            if n < BATCH {
                break;
            }
        }
        total
    }

    /// Marks the robot stale when its producer has been silent for `stale_ns`; true when it
    /// just became stale.
    pub(super) fn check_stale(&mut self, now: u64, stale_ns: u64) -> bool {
        if let Some(e) = self.engine.check_stale(now, stale_ns) {
            tracing::warn!(robot = %self.name, "no sample for {} ms: sensor stale", stale_ns / 1_000_000);
            self.publish(&e);
            return true;
        }
        false
    }

    /// When the robot would turn stale if nothing arrives (None when it already is, or has
    /// never sent anything).
    pub(super) fn stale_deadline(&self, stale_ns: u64) -> Option<u64> {
        self.engine.stale_deadline(stale_ns)
    }

    fn publish(&mut self, e: &FaultEvent) {
        self.faults.publish(&self.name, e);
    }

    pub(super) fn publish_status(&mut self, now: u64) {
        self.status
            .publish(self.name.id(), &self.engine, &self.hist, now);
    }

    /// Copies the current figures into the metrics board (with each heartbeat).
    pub(super) fn fill_gauges(&self, g: &super::metrics::RobotGauges) {
        use std::sync::atomic::Ordering::Relaxed;
        let c = self.engine.counters();
        g.samples.store(c.samples_in, Relaxed);
        g.rejected.store(c.rejected, Relaxed);
        g.lost.store(c.lost, Relaxed);
        g.events.store(c.events_out, Relaxed);
        g.restarts.store(c.restarts, Relaxed);
        g.raised_joint.store(
            self.engine
                .raised_joint()
                .map_or(0, |j| u64::from(j.number())),
            Relaxed,
        );
        g.stale.store(
            u64::from(self.engine.state() == jointwatch_ipc::wire::RobotState::Stale),
            Relaxed,
        );
        let health = self
            .engine
            .joint_health()
            .unwrap_or(jointwatch_detect::engine::health::HealthEstimate::UNKNOWN);
        for j in 0..6 {
            g.joint_offset_deg[j].store(health.offset_deg[j].to_bits(), Relaxed);
            g.joint_offset_se_deg[j].store(health.se_deg[j].to_bits(), Relaxed);
        }
        let h = &self.hist;
        for (a, v) in g.processing_ns.iter().zip([
            h.value_at_quantile(0.5),
            h.value_at_quantile(0.99),
            h.max(),
        ]) {
            a.store(v, Relaxed);
        }
    }

    pub(super) fn summary(&self) -> RobotSummary {
        let c = self.engine.counters();
        let h = &self.hist;
        RobotSummary {
            robot: self.name.to_string(),
            model: self.engine.model().name.clone(),
            counters: c,
            rejected_by: Reject::ALL
                .iter()
                .map(|r| (r.name().to_string(), c.rejected_by[r.index()]))
                .collect(),
            raised_joint: self.engine.raised_joint().map_or(0, JointId::number),
            state: self.engine.state(),
            processing_ns: [
                h.value_at_quantile(0.5),
                h.value_at_quantile(0.9),
                h.value_at_quantile(0.99),
                h.value_at_quantile(0.999),
                h.max(),
            ],
            connection: self.input.repairs(),
            tracked: self.engine.tracked_state().map(|t| t.nuisance),
            growth_per_k: self.engine.growth_per_k(),
        }
    }
}

fn served(robot: &RobotName) -> String {
    format!("robot {robot} is already served by another daemon (one daemon per robot and domain)")
}

/// Asks for a sample's cache lines ahead of its copy.
#[inline(always)]
fn prefetch(s: &PoseSample) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        let p = (s as *const PoseSample).cast::<i8>();
        // SAFETY: a prefetch is only a hint; it reads nothing and faults on no address. Every
        // address is inside the sample (272 bytes: at most five 64-byte lines).
        unsafe {
            let mut at = 0;
            while at < std::mem::size_of::<PoseSample>() {
                _mm_prefetch::<_MM_HINT_T0>(p.add(at));
                at += 64;
            }
            _mm_prefetch::<_MM_HINT_T0>(p.add(std::mem::size_of::<PoseSample>() - 1));
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = s;
}

fn log_event(robot: &RobotName, e: &FaultEvent) {
    if e.kind() == Some(jointwatch_ipc::EventKind::SourceConflict) {
        tracing::warn!(robot = %robot, trigger_seq = e.trigger_seq, "samples of two sources interleave on this robot (its sequence numbers keep going back): its diagnosis cannot be trusted until one stops");
        return;
    }
    let kind = e.kind().map_or("unknown", |k| k.name());
    tracing::info!(robot = %robot, kind, joint = e.joint, trigger_seq = e.trigger_seq, "fault event");
}
