//! The UR controller as the live producer reads it: its data packages put on CLOCK_MONOTONIC
//! and into the [`JointTrack`] the poses are paired from, and its connection made again when it
//! drops or stalls, with a doubling back-off, in a thread of its own so that the poses keep
//! flowing (flagged) however long the controller takes to answer.

use std::time::Duration;

use crossbeam::channel::Receiver;
use jointwatch_feed::joint_track::{JointReading, JointTrack};
use jointwatch_ipc::time::monotonic_ns;

use super::clock::ClockMap;
use crate::rtde::{RtdeClient, RtdeCounts, RtdeError, SignalRequest};
use crate::source::{Source, SourceError};

/// How long each step of a reconnection may take.
const RECONNECT_TIMEOUT: Duration = Duration::from_secs(2);
/// Reconnection back-off, ns: from the first to the last.
const BACKOFF_NS: (u64, u64) = (250_000_000, 4_000_000_000);

/// The controller's connection and how to make it again.
pub struct Controller {
    /// The address (`host[:port]`).
    pub addr: String,
    /// The output frequency asked for, Hz.
    pub frequency_hz: f64,
    /// The connection, when up.
    pub client: Option<RtdeClient>,
    /// How to stand in for signals the controller lacks (kept for reconnections).
    pub request: SignalRequest,
    /// The stall limit, where not the client's default (kept for reconnections).
    pub stall_after: Option<Duration>,
}

/// What the link did over a run.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct LinkCounts {
    /// Packages received and skipped, over every connection.
    pub rtde: RtdeCounts,
    /// Streams that stalled with their connection open.
    pub stalls: u64,
    /// Connections made again.
    pub reconnects: u64,
    /// The controller's clock against CLOCK_MONOTONIC, ppm.
    pub drift_ppm: f64,
}

/// A controller being read, and its reconnection.
pub(crate) struct ControllerLink<'a> {
    controller: &'a mut Controller,
    clock: ClockMap,
    backoff_ns: u64,
    retry_at_ns: u64,
    connecting: Option<Receiver<Result<RtdeClient, RtdeError>>>,
    /// Earlier connections' counts.
    before: RtdeCounts,
    stalls: u64,
    reconnects: u64,
}

impl<'a> ControllerLink<'a> {
    pub fn new(controller: &'a mut Controller) -> Self {
        ControllerLink {
            controller,
            clock: ClockMap::default(),
            backoff_ns: BACKOFF_NS.0,
            retry_at_ns: 0,
            connecting: None,
            before: RtdeCounts::default(),
            stalls: 0,
            reconnects: 0,
        }
    }

    /// The connection's socket, when up (to wait on).
    pub fn raw_fd(&self) -> Option<i32> {
        self.controller.client.as_ref().map(RtdeClient::raw_fd)
    }

    /// Reads what has arrived into `joints`, or moves the reconnection on.
    pub fn poll(&mut self, joints: &mut JointTrack) {
        let Some(c) = self.controller.client.as_mut() else {
            self.reconnect();
            return;
        };
        let decoder = c.signal_decoder();
        let clock = &mut self.clock;
        let polled = c.poll_readings(&mut |st, t| {
            clock.add(st.timestamp_s, t);
            if let Some(at) = clock.to_monotonic(st.timestamp_s) {
                joints.push(JointReading {
                    t_ns: at,
                    q_deg: st.q_rad.map(f64::to_degrees),
                    running: st.is_running(),
                    signals: decoder.signals(st),
                });
            }
        });
        if let Err(e) = polled {
            if matches!(e, SourceError::Rtde(RtdeError::Stalled { .. })) {
                self.stalls += 1;
            }
            tracing::warn!("{e}; reconnecting");
            self.before = add_counts(self.before, c.counts());
            self.controller.client = None;
            // The controller's clock may have started again.
            joints.clear();
            self.retry_at_ns = monotonic_ns() + self.backoff_ns;
        }
    }

    /// Takes a finished connection attempt, or starts one when the back-off has passed.
    fn reconnect(&mut self) {
        let Some(attempt) = self.connecting.as_ref() else {
            if monotonic_ns() >= self.retry_at_ns {
                self.connecting = Some(self.attempt());
            }
            return;
        };
        match attempt.try_recv() {
            Ok(Ok(mut c)) => {
                if let Some(d) = self.controller.stall_after {
                    c.set_stall_after(d);
                }
                tracing::info!(controller = %self.controller.addr, "RTDE connected again");
                self.reconnects += 1;
                self.backoff_ns = BACKOFF_NS.0;
                self.controller.client = Some(c);
                self.connecting = None;
            }
            Ok(Err(e)) => {
                tracing::warn!("{e}; next try in {} ms", self.backoff_ns / 1_000_000);
                self.retry_at_ns = monotonic_ns() + self.backoff_ns;
                self.backoff_ns = (self.backoff_ns * 2).min(BACKOFF_NS.1);
                self.connecting = None;
            }
            Err(_) => {}
        }
    }

    /// A connection attempt in a thread of its own.
    fn attempt(&self) -> Receiver<Result<RtdeClient, RtdeError>> {
        let (tx, rx) = crossbeam::channel::bounded(1);
        let c = &self.controller;
        let (addr, hz, request) = (c.addr.clone(), c.frequency_hz, c.request);
        std::thread::spawn(move || {
            let _ = tx.send(RtdeClient::connect_with(
                &addr,
                hz,
                RECONNECT_TIMEOUT,
                request,
            ));
        });
        rx
    }

    /// Pauses the stream and says what the link did.
    pub fn finish(self) -> LinkCounts {
        let client = self.controller.client.as_mut();
        let now = client.as_ref().map(|c| c.counts()).unwrap_or_default();
        if let Some(c) = client {
            c.pause();
        }
        LinkCounts {
            rtde: add_counts(self.before, now),
            stalls: self.stalls,
            reconnects: self.reconnects,
            drift_ppm: self.clock.drift_ppm(),
        }
    }
}

fn add_counts(a: RtdeCounts, b: RtdeCounts) -> RtdeCounts {
    RtdeCounts {
        bytes: a.bytes + b.bytes,
        data: a.data + b.data,
        texts: a.texts + b.texts,
        other_recipe: a.other_recipe + b.other_recipe,
        bad_length: a.bad_length + b.bad_length,
        unexpected: a.unexpected + b.unexpected,
    }
}
