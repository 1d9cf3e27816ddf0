//! One robot inside the daemon: its ports, its engine, its processing-time histogram, and the
//! hot path (drain the subscriber, process, publish events).

use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use jointwatch_ipc::wire::{Status, Verdict};
use jointwatch_ipc::{FaultEvent, IpcError, PoseSample, RobotName, services};

use super::RobotSummary;
use crate::detect::class::JointId;
use crate::detect::engine::{Reject, RobotEngine};

/// Most samples taken off the subscriber before they are processed (all of them on loan at
/// once: the pose service allows as many).
pub const BATCH: usize = jointwatch_ipc::services::qos::POSE_MAX_BORROWED;

/// Sweeps in a row that find a robot's samples without a wake-up before its listener is made
/// anew (doubling after each renewal that does not help, up to [`RENEW_AFTER_MAX`]).
const RENEW_AFTER_SWEEPS: u32 = 10;
/// The longest wait between two renewals, in sweeps.
const RENEW_AFTER_MAX: u32 = 640;

/// Log at most one rejection line per robot per this many ns.
const REJECT_LOG_EVERY_NS: u64 = 1_000_000_000;

/// A robot's fault-event publisher with its wake-up notifier.
struct FaultOut {
    publisher: Publisher<ipc::Service, FaultEvent, ()>,
    notifier: Notifier<ipc::Service>,
}

impl FaultOut {
    fn publish(&mut self, robot: &RobotName, e: &FaultEvent) {
        match self.publisher.loan_uninit() {
            Ok(s) => {
                if s.write_payload(*e).send().is_err() {
                    tracing::warn!(robot = %robot, "fault event could not be sent");
                }
                let _ = self.notifier.notify();
            }
            Err(err) => {
                tracing::warn!(robot = %robot, "fault event could not be loaned: {err:?}")
            }
        }
    }
}

/// A robot's verdict publisher with its wake-up notifier and its decimation.
struct VerdictOut {
    publisher: Publisher<ipc::Service, Verdict, ()>,
    notifier: Notifier<ipc::Service>,
    /// Publish one verdict every this many inferences.
    every: u64,
    /// The inference count at which the next one is due.
    next_at: u64,
}

impl VerdictOut {
    /// Publishes the engine's verdict if one is due after `inferences`.
    #[inline]
    fn maybe_publish(&mut self, engine: &mut RobotEngine, now: u64) {
        let inferences = engine.counters().inferences;
        if inferences < self.next_at {
            return;
        }
        self.next_at = (inferences / self.every + 1) * self.every;
        let Some(v) = engine.verdict(now) else { return };
        if let Ok(s) = self.publisher.loan_uninit()
            && s.write_payload(v).send().is_ok()
        {
            let _ = self.notifier.notify();
        }
    }
}

pub(super) struct RobotPorts {
    name: RobotName,
    pose: services::Channel<ipc::Service, PoseSample>,
    subscriber: Subscriber<ipc::Service, PoseSample, ()>,
    /// Woken when the producer notifies.
    pub(super) listener: Listener<ipc::Service>,
    /// A wake-up came since the last sweep.
    woken: bool,
    /// Sweeps in a row that found samples no wake-up announced.
    unwoken_sweeps: u32,
    /// Such sweeps after which the listener is made anew.
    renew_after: u32,
    /// Samples found by a sweep that no wake-up announced.
    unwoken_samples: u64,
    /// Listeners made anew because wake-ups stopped while samples arrived.
    listener_renewed: u64,
    /// Subscribers made anew because a producer was up and nothing arrived.
    resubscribed: u64,
    /// Heartbeats in a row with a producer up and the robot silent.
    deaf_beats: u64,
    faults: FaultOut,
    verdicts: Option<VerdictOut>,
    status_pub: Publisher<ipc::Service, Status, ()>,
    status_notify: Notifier<ipc::Service>,
    pub(super) engine: RobotEngine,
    hist: Histogram<u64>,
    last_sample_ns: u64,
    status_seq: u64,
    last_reject_log_ns: u64,
    unlogged_rejects: u64,
    receive_errors: u64,
    model_name: [u8; 32],
    /// The heartbeat period, as each heartbeat announces it.
    status_interval_ms: u32,
}

impl RobotPorts {
    pub(super) fn open(
        node: &Node<ipc::Service>,
        name: &RobotName,
        engine: RobotEngine,
        status_interval_ms: u64,
        verdict_every: u64,
    ) -> Result<Self, IpcError> {
        let model = engine.model();
        let pose = services::pose(node, name)?;
        let fault = services::fault(node, name)?;
        let status = services::status(node, name)?;
        let mut model_name = [0u8; 32];
        let n = model.name.len().min(32);
        model_name[..n].copy_from_slice(&model.name.as_bytes()[..n]);
        Ok(RobotPorts {
            subscriber: pose.subscriber()?,
            listener: pose.listener()?,
            woken: false,
            unwoken_sweeps: 0,
            renew_after: RENEW_AFTER_SWEEPS,
            unwoken_samples: 0,
            listener_renewed: 0,
            resubscribed: 0,
            deaf_beats: 0,
            faults: FaultOut {
                publisher: fault.exclusive_publisher(node, || served(name))?,
                notifier: fault.notifier()?,
            },
            verdicts: match verdict_every {
                0 => None,
                every => {
                    let channel = services::verdict(node, name)?;
                    Some(VerdictOut {
                        publisher: channel.exclusive_publisher(node, || served(name))?,
                        notifier: channel.notifier()?,
                        every,
                        next_at: every,
                    })
                }
            },
            status_pub: status.exclusive_publisher(node, || served(name))?,
            status_notify: status.notifier()?,
            engine,
            hist: Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid histogram bounds"),
            last_sample_ns: 0,
            status_seq: 0,
            last_reject_log_ns: 0,
            unlogged_rejects: 0,
            receive_errors: 0,
            model_name,
            status_interval_ms: u32::try_from(status_interval_ms).unwrap_or(u32::MAX),
            name: name.clone(),
            pose,
        })
    }

    /// Drains after a wake-up, and consumes the wake-up.
    #[inline]
    pub(super) fn on_wakeup(&mut self, clock: fn() -> u64, budget: &mut u64) {
        self.woken = true;
        // Drain first, so that consuming the wake-up (a syscall) is off the latency path; then
        // drain again for a sample whose notification the consumption may have swallowed.
        self.drain(clock, budget);
        let _ = self.listener.try_wait(|_| {});
        self.drain(clock, budget);
    }

    /// A sweep: drains whether or not a wake-up came. A producer's notifier can stay
    /// unconnected to this listener (iceoryx2 connects it once, when the listener list
    /// changes, and gives up silently if that fails): its samples would then wait for a sweep.
    /// When sweeps keep finding samples no wake-up announced, returns a new listener to
    /// replace this one with (a changed listener list makes the producer's notifier connect
    /// anew). Not on the hot path.
    pub(super) fn sweep(
        &mut self,
        clock: fn() -> u64,
        budget: &mut u64,
    ) -> Option<Listener<ipc::Service>> {
        let found = self.drain(clock, budget);
        if std::mem::take(&mut self.woken) {
            self.unwoken_sweeps = 0;
            self.renew_after = RENEW_AFTER_SWEEPS;
            return None;
        }
        if found == 0 {
            return None;
        }
        self.unwoken_samples += found as u64;
        self.unwoken_sweeps += 1;
        if self.unwoken_sweeps < self.renew_after {
            return None;
        }
        self.unwoken_sweeps = 0;
        self.renew_after = (self.renew_after * 2).min(RENEW_AFTER_MAX);
        match self.pose.listener() {
            Ok(l) => {
                self.listener_renewed += 1;
                tracing::warn!(
                    robot = %self.name,
                    "samples arrive without wake-ups ({} so far): listening anew ({} times so far)",
                    self.unwoken_samples,
                    self.listener_renewed
                );
                Some(l)
            }
            Err(e) => {
                tracing::warn!(robot = %self.name, "cannot listen anew: {e}");
                None
            }
        }
    }

    /// iceoryx2 sometimes leaves a running subscriber unconnected to a publisher that started
    /// after it (eclipse-iceoryx/iceoryx2#129): a restarted producer then publishes and the
    /// daemon hears nothing, for good. Called once a heartbeat: while the robot is stale (or
    /// has never sent) and its pose service has a publisher, the subscriber is made anew (a
    /// new one connects to every publisher there is), after two heartbeats and then every 30.
    /// Not on the hot path.
    pub(super) fn reconnect_if_deaf(&mut self) {
        let silent = matches!(
            self.engine.state(),
            jointwatch_ipc::wire::RobotState::Stale | jointwatch_ipc::wire::RobotState::Waiting
        );
        if !silent || self.pose.data.dynamic_config().number_of_publishers() == 0 {
            self.deaf_beats = 0;
            return;
        }
        self.deaf_beats += 1;
        // Two heartbeats of silence first (a producer that has just started), then every 30
        // (a producer that is up but stopped, SIGSTOP, stays so).
        if self.deaf_beats != 2 && self.deaf_beats % 30 != 2 {
            return;
        }
        match self.pose.subscriber() {
            Ok(s) => {
                self.subscriber = s;
                self.resubscribed += 1;
                tracing::warn!(
                    robot = %self.name,
                    "a producer is up but no sample arrives: subscribed anew ({} times so far)",
                    self.resubscribed
                );
            }
            Err(e) => tracing::warn!(robot = %self.name, "cannot subscribe anew: {e}"),
        }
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
                match self.subscriber.receive() {
                    Ok(Some(s)) => {
                        prefetch(s.payload());
                        on_loan[n] = Some(s);
                        n += 1;
                    }
                    Ok(None) => break,
                    Err(e) => {
                        self.receive_errors += 1;
                        if self.receive_errors.is_power_of_two() {
                            tracing::warn!(robot = %self.name, "receive failed ({} times): {e:?}", self.receive_errors);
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
            // One clock read per sample, plus one per batch: each read ends one sample's
            // processing (engine and any event out, not the receive) and starts the next's.
            let mut t0 = clock();
            for sample in &batch[..n] {
                if let Some(back) = self.engine.mark_alive(t0) {
                    tracing::info!(robot = %self.name, "samples are back");
                    self.publish(&back);
                }
                self.last_sample_ns = t0;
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
                    Err(r) => self.note_reject(r, t0),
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

    fn note_reject(&mut self, r: Reject, now: u64) {
        self.unlogged_rejects += 1;
        if now.saturating_sub(self.last_reject_log_ns) >= REJECT_LOG_EVERY_NS {
            tracing::warn!(robot = %self.name, reason = r.name(), "rejected {} sample(s) since the last report", self.unlogged_rejects);
            self.unlogged_rejects = 0;
            self.last_reject_log_ns = now;
        }
    }

    /// Marks the robot stale when its producer has been silent for `stale_ns`; true when it
    /// just became stale.
    pub(super) fn check_stale(&mut self, now: u64, stale_ns: u64) -> bool {
        if now.saturating_sub(self.last_sample_ns) >= stale_ns
            && let Some(e) = self.engine.mark_stale(now)
        {
            tracing::warn!(robot = %self.name, "no sample for {} ms: sensor stale", stale_ns / 1_000_000);
            self.publish(&e);
            return true;
        }
        false
    }

    /// When the robot would turn stale if nothing arrives (None when it already is, or has
    /// never sent anything).
    pub(super) fn stale_deadline(&self, stale_ns: u64) -> Option<u64> {
        (self.engine.state() != jointwatch_ipc::wire::RobotState::Stale && self.last_sample_ns > 0)
            .then_some(self.last_sample_ns + stale_ns)
    }

    fn publish(&mut self, e: &FaultEvent) {
        self.faults.publish(&self.name, e);
    }

    pub(super) fn publish_status(&mut self, now: u64) {
        let c = self.engine.counters();
        let h = &self.hist;
        let status = Status {
            robot_id: self.name.id(),
            state: self.engine.state() as u32,
            seq: self.status_seq,
            time_ns: now,
            samples_in: c.samples_in,
            rejected: c.rejected,
            lost: c.lost,
            events_out: c.events_out,
            joint: self.engine.raised_joint().map_or(0, JointId::wire),
            interval_ms: self.status_interval_ms,
            processing_ns: [
                h.value_at_quantile(0.5),
                h.value_at_quantile(0.9),
                h.value_at_quantile(0.99),
                h.max(),
            ],
            model_name: self.model_name,
            model_sha256: self.engine.model().sha256,
        };
        self.status_seq += 1;
        if let Ok(s) = self.status_pub.loan_uninit() {
            let _ = s.write_payload(status).send();
            let _ = self.status_notify.notify();
        }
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
            state: self.engine.state().name().into(),
            processing_ns: [
                h.value_at_quantile(0.5),
                h.value_at_quantile(0.9),
                h.value_at_quantile(0.99),
                h.value_at_quantile(0.999),
                h.max(),
            ],
            connection: super::ConnectionRepairs {
                resubscribed: self.resubscribed,
                listener_renewed: self.listener_renewed,
                unwoken_samples: self.unwoken_samples,
            },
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
        // SAFETY: a prefetch is only a hint; it reads nothing and faults on no address. The
        // three addresses are inside the sample (144 bytes: at most three 64-byte lines).
        unsafe {
            _mm_prefetch::<_MM_HINT_T0>(p);
            _mm_prefetch::<_MM_HINT_T0>(p.add(64));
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
