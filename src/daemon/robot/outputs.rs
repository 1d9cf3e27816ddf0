//! What a robot's side of the daemon publishes: fault events, verdicts (every k-th, when
//! asked for) and status heartbeats, each with the notifier that wakes its subscribers.
//! Publishers never block: a full subscriber loses its oldest message.

use hdrhistogram::Histogram;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use jointwatch_ipc::wire::{Status, Verdict};
use jointwatch_ipc::{FaultEvent, IpcError, RobotName, services};

use jointwatch_detect::class::JointId;
use jointwatch_detect::engine::RobotEngine;
use jointwatch_detect::engine::health::HealthEstimate;

/// A robot's fault-event publisher with its wake-up notifier.
pub(super) struct FaultOut {
    publisher: Publisher<ipc::Service, FaultEvent, ()>,
    notifier: Notifier<ipc::Service>,
}

impl FaultOut {
    pub(super) fn publish(&mut self, robot: &RobotName, e: &FaultEvent) {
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
pub(super) struct VerdictOut {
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
    pub(super) fn maybe_publish(&mut self, engine: &mut RobotEngine, now: u64) {
        let inferences = engine.inferences();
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

impl FaultOut {
    pub(super) fn open(
        node: &Node<ipc::Service>,
        name: &RobotName,
        taken: impl FnOnce() -> String,
    ) -> Result<Self, IpcError> {
        let fault = services::fault(node, name)?;
        Ok(FaultOut {
            publisher: fault.exclusive_publisher(node, taken)?,
            notifier: fault.notifier()?,
        })
    }
}

impl VerdictOut {
    /// Verdicts every `every` inferences.
    pub(super) fn open(
        node: &Node<ipc::Service>,
        name: &RobotName,
        every: u64,
        taken: impl FnOnce() -> String,
    ) -> Result<Self, IpcError> {
        let channel = services::verdict(node, name)?;
        Ok(VerdictOut {
            publisher: channel.exclusive_publisher(node, taken)?,
            notifier: channel.notifier()?,
            every,
            next_at: every,
        })
    }
}

/// A robot's status heartbeats.
pub(super) struct StatusOut {
    publisher: Publisher<ipc::Service, Status, ()>,
    notifier: Notifier<ipc::Service>,
    seq: u64,
    /// The heartbeat period, as each heartbeat announces it.
    interval_ms: u32,
    model_name: [u8; 32],
}

impl StatusOut {
    pub(super) fn open(
        node: &Node<ipc::Service>,
        name: &RobotName,
        engine: &RobotEngine,
        interval_ms: u64,
        taken: impl FnOnce() -> String,
    ) -> Result<Self, IpcError> {
        let status = services::status(node, name)?;
        let model = engine.model();
        let mut model_name = [0u8; 32];
        let n = model.name.len().min(32);
        model_name[..n].copy_from_slice(&model.name.as_bytes()[..n]);
        Ok(StatusOut {
            publisher: status.exclusive_publisher(node, taken)?,
            notifier: status.notifier()?,
            seq: 0,
            interval_ms: u32::try_from(interval_ms).unwrap_or(u32::MAX),
            model_name,
        })
    }

    /// One heartbeat: the engine's counts and state, the processing-time percentiles.
    pub(super) fn publish(
        &mut self,
        robot_id: u32,
        engine: &RobotEngine,
        hist: &Histogram<u64>,
        now: u64,
    ) {
        let c = engine.counters();
        let health = engine.joint_health().unwrap_or(HealthEstimate::UNKNOWN);
        let status = Status {
            robot_id,
            state: engine.state() as u32,
            seq: self.seq,
            time_ns: now,
            samples_in: c.samples_in,
            rejected: c.rejected,
            lost: c.lost,
            events_out: c.events_out,
            joint: engine.raised_joint().map_or(0, JointId::wire),
            interval_ms: self.interval_ms,
            processing_ns: [
                hist.value_at_quantile(0.5),
                hist.value_at_quantile(0.9),
                hist.value_at_quantile(0.99),
                hist.max(),
            ],
            model_name: self.model_name,
            model_sha256: engine.model().sha256,
            joint_offset_deg: health.offset_deg,
            joint_offset_se_deg: health.se_deg,
        };
        self.seq += 1;
        if let Ok(s) = self.publisher.loan_uninit() {
            let _ = s.write_payload(status).send();
            let _ = self.notifier.notify();
        }
    }
}
