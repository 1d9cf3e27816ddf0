//! The producer side of the pipeline: numbering, time-stamping, publishing and notifying pose
//! samples, paced in real time (or faster), from the emulator or from a recorded feed.

use std::io::BufRead;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::{
    DomainConfig, IpcError, PoseSample, RobotName, SessionControl, SessionKind, flags, services,
};
use serde::Serialize;

use crate::emulator::{Emulator, OrientationSource};
use crate::emulator::{row_from_frame, sample_from_frame};
use crate::served::{self, Served};
use jointwatch_feed::wire::{Stamps, sample_from_row};
use jointwatch_feed::{FeedReader, RowSink};
use jointwatch_util::table::TableError;

/// How fast to publish.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// At the samples' own times divided by this factor (1.0 = real time).
    Speed(f64),
    /// As fast as possible.
    MaxRate,
}

/// Errors of a producer run.
#[derive(Debug, thiserror::Error)]
pub enum ProducerError {
    /// IPC set-up failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// Publishing failed.
    #[error("publishing on {service}: {source:?}")]
    Send {
        service: String,
        /// iceoryx2's error (its variant name is what the message shows).
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// The feed could not be read.
    #[error(transparent)]
    Feed(#[from] TableError),
    /// Recording failed.
    #[error("recording")]
    Record(#[from] std::io::Error),
    /// The source's joint convention cannot be converted to the wire's.
    #[error(transparent)]
    Convention(#[from] jointwatch_kin::ModelError),
    /// The feed declares a model whose joints cannot be converted to the wire's convention.
    #[error(transparent)]
    FeedModel(#[from] jointwatch_feed::FeedModelError),
}

/// Why a producer ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProducerEnd {
    /// The feed was replayed to its end.
    #[default]
    Done,
    /// The emulation ran for its `--duration`.
    Duration,
    /// SIGINT or SIGTERM.
    Signal,
}

impl ProducerEnd {
    /// Its name, as the summary gives it.
    pub fn name(self) -> &'static str {
        match self {
            ProducerEnd::Done => "done",
            ProducerEnd::Duration => "duration",
            ProducerEnd::Signal => "signal",
        }
    }
}

/// The version of [`ProducerSummary`]'s fields (`docs/events.md`): within one, fields may be
/// added, never removed or retyped.
pub const PRODUCER_SUMMARY_SCHEMA: &str = "jointwatch.producer-summary.v1";

/// What a run sent, printed when it ends.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize)]
pub struct ProducerSummary {
    /// [`PRODUCER_SUMMARY_SCHEMA`].
    #[serde(default)]
    pub schema: String,
    /// Robot name.
    pub robot: String,
    /// Samples published.
    pub samples: u64,
    /// Feed rows skipped as bad (replay).
    pub bad_rows: u64,
    /// Wall time, s.
    pub seconds: f64,
    /// Mean publish rate, Hz.
    pub rate_hz: f64,
    /// Sensor time span covered, s.
    pub sensor_span_s: f64,
    /// Why it ended.
    pub ended_by: ProducerEnd,
    /// Whether the daemon confirmed the final count (every sample counted as received or lost
    /// on its side): `confirmed`, `no_daemon` (nobody subscribed), or `unconfirmed` (no
    /// confirmation within `DRAIN_DEADLINE`; samples still queued may be uncounted).
    pub delivery: Delivery,
}

/// A recording is handed to the OS at least this often (ns), so that a killed producer loses
/// at most a second of it.
const RECORD_FLUSH_NS: u64 = 1_000_000_000;

/// How long a producer waits at its end for the daemon to confirm its final count.
pub(crate) const DRAIN_DEADLINE: Duration = Duration::from_secs(2);
/// How often the final count goes again while the daemon has not answered.
const END_RESEND: Duration = Duration::from_millis(200);

/// What became of a session's final count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Delivery {
    /// The daemon confirmed it.
    Confirmed,
    /// No subscriber: nobody to count.
    #[default]
    NoDaemon,
    /// Sent, not confirmed in time.
    Unconfirmed,
}

/// A robot's pose publisher with its wake-up notifier.
pub struct PosePublisher {
    node: Node<ipc::Service>,
    publisher: Publisher<ipc::Service, PoseSample, ()>,
    pose: services::Channel<ipc::Service, PoseSample>,
    /// The session service: the final count out, the daemon's answer in.
    session: Publisher<ipc::Service, SessionControl, ()>,
    answers: Subscriber<ipc::Service, SessionControl, ()>,
    answer_wakeup: Listener<ipc::Service>,
    notifier: Notifier<ipc::Service>,
    service: String,
    robot_id: u32,
    seq: u64,
}

impl PosePublisher {
    /// Opens robot `robot`'s pose channel in `domain`.
    pub fn new(domain: &DomainConfig, robot: &RobotName) -> Result<Self, IpcError> {
        let node = domain.node::<ipc::Service>(&format!("jointwatch-producer-{robot}"))?;
        let ch = services::pose(&node, robot)?;
        let publisher = ch.exclusive_publisher(&node, || {
            format!(
                "robot {robot} is already produced by another process: one producer per robot (stop that one, or publish under another robot name)"
            )
        })?;
        let notifier = ch.notifier()?;
        let session = services::session(&node, robot)?;
        let (answers, answer_wakeup) = (session.subscriber()?, session.listener()?);
        let session = session.shared_publisher()?;
        Ok(PosePublisher {
            service: ch.name().to_string(),
            node,
            publisher,
            pose: ch,
            session,
            answers,
            answer_wakeup,
            notifier,
            robot_id: robot.id(),
            seq: 0,
        })
    }

    /// The robot's numeric id.
    pub fn robot_id(&self) -> u32 {
        self.robot_id
    }

    /// The node (for signal-aware waiting).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Publishes one sample built by `make(seq, publish_time_ns)`, then notifies.
    pub fn send(&mut self, make: impl FnOnce(u64, u64) -> PoseSample) -> Result<(), ProducerError> {
        let sample = make(self.seq, monotonic_ns());
        self.publish(sample)?;
        self.notify()?;
        self.seq += 1;
        Ok(())
    }

    /// Publishes one sample without notifying (batching publishers call [`Self::notify`] once
    /// per batch).
    pub fn send_quiet(
        &mut self,
        make: impl FnOnce(u64, u64) -> PoseSample,
    ) -> Result<(), ProducerError> {
        let sample = make(self.seq, monotonic_ns());
        self.publish(sample)?;
        self.seq += 1;
        Ok(())
    }

    /// Loans, writes and sends one sample (no notification, no numbering).
    fn publish(&self, sample: PoseSample) -> Result<(), ProducerError> {
        let loaned = self
            .publisher
            .loan_uninit()
            .map_err(|e| self.send_error(e))?;
        loaned
            .write_payload(sample)
            .send()
            .map_err(|e| self.send_error(e))?;
        Ok(())
    }

    /// Wakes the subscribers.
    pub fn notify(&self) -> Result<(), ProducerError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| self.send_error(e))
    }

    #[cold]
    fn send_error(&self, e: impl std::error::Error + Send + Sync + 'static) -> ProducerError {
        ProducerError::Send {
            service: self.service.clone(),
            source: Box::new(e),
        }
    }

    /// Samples published so far.
    pub fn sent(&self) -> u64 {
        self.seq
    }

    /// Ends the session: sends the final count on the session service (behind the last
    /// sample, then wakes the daemon through the pose service) and waits up to `deadline` for
    /// the daemon's answer, so that samples still queued when this process exits (iceoryx2
    /// discards them) are counted as lost, not nowhere. The count goes again every
    /// `END_RESEND` (200 ms) while no answer came. Returns at once when nobody subscribes.
    pub fn finish(&mut self, deadline: Duration) -> Result<Delivery, ProducerError> {
        if self.pose.data.dynamic_config().number_of_subscribers() == 0 {
            return Ok(Delivery::NoDaemon);
        }
        let until = std::time::Instant::now() + deadline;
        loop {
            self.send_end()?;
            let resend = std::time::Instant::now() + END_RESEND;
            while std::time::Instant::now() < resend.min(until) {
                if self.answered() {
                    return Ok(Delivery::Confirmed);
                }
                let left = resend
                    .min(until)
                    .saturating_duration_since(std::time::Instant::now());
                let _ = self
                    .answer_wakeup
                    .timed_wait(|_| {}, left.min(Duration::from_millis(20)));
            }
            if self.answered() {
                return Ok(Delivery::Confirmed);
            }
            if std::time::Instant::now() >= until {
                return Ok(Delivery::Unconfirmed);
            }
        }
    }

    /// Sends the session's end with its count, and wakes the daemon.
    fn send_end(&self) -> Result<(), ProducerError> {
        let end = SessionControl {
            robot_id: self.robot_id,
            kind: SessionKind::End as u32,
            count: self.seq,
            lost: 0,
            time_ns: monotonic_ns(),
        };
        let loaned = self.session.loan_uninit().map_err(|e| self.send_error(e))?;
        loaned
            .write_payload(end)
            .send()
            .map_err(|e| self.send_error(e))?;
        self.notify()
    }

    /// Whether the daemon's answer to this session's end has come.
    fn answered(&self) -> bool {
        let mut answered = false;
        while let Ok(Some(m)) = self.answers.receive() {
            answered |= m.kind() == Some(SessionKind::Ended)
                && m.robot_id == self.robot_id
                && m.count == self.seq;
        }
        answered
    }

    /// Sleeps until `deadline_ns` (CLOCK_MONOTONIC); false when a termination signal arrived.
    pub(crate) fn wait_until(&self, deadline_ns: u64) -> bool {
        sleep_until(&self.node, deadline_ns)
    }
}

/// Where an emulation's samples go: a [`PosePublisher`], or nowhere when the emulator only
/// serves its protocols (a live producer then publishes what it reads of them).
pub trait SampleSink {
    /// Publishes one sample built by `make(seq, publish_time_ns)`.
    fn send(&mut self, make: impl FnOnce(u64, u64) -> PoseSample) -> Result<(), ProducerError>;
    /// Sleeps until `deadline_ns`; false when a termination signal arrived.
    fn wait_until(&self, deadline_ns: u64) -> bool;
    /// Samples published.
    fn sent(&self) -> u64;
    /// The robot's id.
    fn robot_id(&self) -> u32;
    /// Ends the session.
    fn finish(&mut self, deadline: Duration) -> Result<Delivery, ProducerError>;
}

impl SampleSink for PosePublisher {
    fn send(&mut self, make: impl FnOnce(u64, u64) -> PoseSample) -> Result<(), ProducerError> {
        PosePublisher::send(self, make)
    }
    fn wait_until(&self, deadline_ns: u64) -> bool {
        PosePublisher::wait_until(self, deadline_ns)
    }
    fn sent(&self) -> u64 {
        PosePublisher::sent(self)
    }
    fn robot_id(&self) -> u32 {
        PosePublisher::robot_id(self)
    }
    fn finish(&mut self, deadline: Duration) -> Result<Delivery, ProducerError> {
        PosePublisher::finish(self, deadline)
    }
}

/// No publisher: the emulation only serves its protocols. Keeps a node for signal-aware
/// waiting.
pub struct NoSink {
    node: Node<ipc::Service>,
    robot_id: u32,
}

impl NoSink {
    /// A node in `domain` named after the robot's emulator.
    pub fn new(domain: &DomainConfig, robot: &RobotName) -> Result<Self, IpcError> {
        Ok(NoSink {
            node: domain.node::<ipc::Service>(&format!("jointwatch-emulator-{robot}"))?,
            robot_id: robot.id(),
        })
    }
}

impl SampleSink for NoSink {
    fn send(&mut self, _: impl FnOnce(u64, u64) -> PoseSample) -> Result<(), ProducerError> {
        Ok(())
    }
    fn wait_until(&self, deadline_ns: u64) -> bool {
        sleep_until(&self.node, deadline_ns)
    }
    fn sent(&self) -> u64 {
        0
    }
    fn robot_id(&self) -> u32 {
        self.robot_id
    }
    fn finish(&mut self, _: Duration) -> Result<Delivery, ProducerError> {
        Ok(Delivery::NoDaemon)
    }
}

/// Sleeps until `deadline_ns` (CLOCK_MONOTONIC); false when a termination signal arrived.
pub(crate) fn sleep_until(node: &Node<ipc::Service>, deadline_ns: u64) -> bool {
    loop {
        let now = monotonic_ns();
        let d = Duration::from_nanos(deadline_ns.saturating_sub(now));
        if !jointwatch_ipc::signal::sleep_unless_terminated(node, d) {
            return false;
        }
        // A signal other than a termination request may have cut the sleep short.
        if monotonic_ns() >= deadline_ns {
            return true;
        }
    }
}

/// Runs the emulator for `duration_s` (forever when `None`), publishing each frame to `out`;
/// with `record`, also writes every frame (with ground truth) as a feed; `served` sends the
/// emulated sensors' and controller's own protocols as the frames come, on the clock that
/// started at its epoch.
pub fn run_emulation(
    emulator: &mut Emulator,
    out: &mut impl SampleSink,
    pacing: Pacing,
    duration_s: Option<f64>,
    mut record: Option<&mut dyn RowSink>,
    served: &mut Served,
) -> Result<ProducerSummary, ProducerError> {
    let start = served.epoch_ns;
    // A served frame leaves when Motive would send it: its transmit stamp's time.
    let lag_s = if served.natnet.is_some() {
        served::NATNET_TRANSMIT_S
    } else {
        0.0
    };
    let robot_id = out.robot_id();
    let orientation = match emulator.config().orientation {
        OrientationSource::Optical => flags::ORIENTATION_OPTICAL,
        OrientationSource::Imu => flags::ORIENTATION_IMU,
    };
    let to_ur = emulator.config().model.to_ur()?;
    let mut ended_by = ProducerEnd::Duration;
    let mut last_t = 0.0;
    let mut last_flush_ns = start;
    loop {
        let f = emulator.next_frame();
        if duration_s.is_some_and(|d| f.t_s >= d) {
            break;
        }
        let stamps = match pacing {
            Pacing::Speed(x) => {
                let due = start + ((f.t_s.max(0.0) + lag_s) / x * 1e9) as u64;
                if !out.wait_until(due) {
                    ended_by = ProducerEnd::Signal;
                    break;
                }
                Stamps::of(start, x, f.t_s, f.joints_t_s, 0.0)
            }
            Pacing::MaxRate => {
                if out.sent() % 4096 == 0 && !out.wait_until(0) {
                    ended_by = ProducerEnd::Signal;
                    break;
                }
                Stamps::of(monotonic_ns(), 1.0, f.t_s, f.joints_t_s, f.t_s)
            }
        };
        out.send(|seq, now| {
            sample_from_frame(&f, robot_id, seq, stamps, now, orientation, &to_ur)
        })?;
        served.send(emulator, &f);
        if let Some(w) = record.as_deref_mut() {
            let written = w.write_row(&row_from_frame(&f)).and_then(|()| {
                let now = monotonic_ns();
                if now.saturating_sub(last_flush_ns) >= RECORD_FLUSH_NS {
                    last_flush_ns = now;
                    w.flush()?;
                }
                Ok(())
            });
            if let Err(e) = written {
                // The samples sent so far are still accounted for on the daemon's side.
                let _ = out.finish(DRAIN_DEADLINE);
                return Err(ProducerError::Record(std::io::Error::new(
                    e.kind(),
                    format!("after {} samples: {e}", out.sent()),
                )));
            }
        }
        last_t = f.t_s;
    }
    let mut s = summary(out.sent(), start, 0, last_t, ended_by);
    s.delivery = out.finish(DRAIN_DEADLINE)?;
    Ok(s)
}

/// Replays a feed; rows are paced by their `t_s` (relative to the first row).
pub fn run_replay<R: BufRead>(
    feed: &mut FeedReader<R>,
    out: &mut PosePublisher,
    pacing: Pacing,
) -> Result<ProducerSummary, ProducerError> {
    let start = monotonic_ns();
    let robot_id = out.robot_id();
    let to_ur = feed.to_ur()?;
    let mut t0: Option<f64> = None;
    let mut last_t = 0.0;
    let mut ended_by = ProducerEnd::Done;
    while let Some(next) = feed.next_row() {
        let row = match next {
            Ok(r) => r,
            Err(TableError::Row(e)) => {
                tracing::warn!("skipping bad row: {e}");
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        let first = *t0.get_or_insert(row.t_s);
        let rel = row.t_s - first;
        let speed = match pacing {
            Pacing::Speed(x) => {
                let due = start + (rel / x * 1e9) as u64;
                if !out.wait_until(due) {
                    ended_by = ProducerEnd::Signal;
                    break;
                }
                x
            }
            Pacing::MaxRate => {
                if out.sent() % 4096 == 0 && !out.wait_until(0) {
                    ended_by = ProducerEnd::Signal;
                    break;
                }
                1.0
            }
        };
        let stamps = Stamps::of(start, speed, row.t_s, row.joints_t_s, first);
        out.send(|seq, now| sample_from_row(&row, robot_id, seq, stamps, now, &to_ur))?;
        last_t = rel;
    }
    let mut s = summary(out.sent(), start, feed.bad_rows() as u64, last_t, ended_by);
    s.delivery = out.finish(DRAIN_DEADLINE)?;
    Ok(s)
}

fn summary(
    sent: u64,
    start: u64,
    bad_rows: u64,
    span: f64,
    ended_by: ProducerEnd,
) -> ProducerSummary {
    let seconds = (monotonic_ns() - start) as f64 / 1e9;
    ProducerSummary {
        schema: PRODUCER_SUMMARY_SCHEMA.into(),
        robot: String::new(),
        samples: sent,
        bad_rows,
        seconds,
        rate_hz: if seconds > 0.0 {
            sent as f64 / seconds
        } else {
            0.0
        },
        sensor_span_s: span,
        ended_by,
        delivery: Delivery::NoDaemon,
    }
}
