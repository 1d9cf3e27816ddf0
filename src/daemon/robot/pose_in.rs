//! A robot's input side in the daemon: its pose subscriber and wake-up listener, and the
//! repairs of connections iceoryx2 did not make (a listener whose wake-ups stopped, a
//! subscriber that hears nothing from a running producer), with their counts.

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use jointwatch_ipc::{IpcError, PoseSample, RobotName, services};

use crate::ConnectionRepairs;

/// Sweeps in a row that find a robot's samples without a wake-up before its listener is made
/// anew (doubling after each renewal that does not help, up to [`RENEW_AFTER_MAX`]).
const RENEW_AFTER_SWEEPS: u32 = 10;
/// The longest wait between two renewals, in sweeps.
const RENEW_AFTER_MAX: u32 = 640;

/// The pose service's ports of one robot.
pub(crate) struct PoseIn {
    name: RobotName,
    pose: services::Channel<ipc::Service, PoseSample>,
    pub(super) subscriber: Subscriber<ipc::Service, PoseSample, ()>,
    /// Woken when the producer notifies.
    pub(crate) listener: Listener<ipc::Service>,
    /// A wake-up came since the last sweep.
    woken: bool,
    /// Sweeps in a row that found samples no wake-up announced.
    unwoken_sweeps: u32,
    /// Such sweeps after which the listener is made anew.
    renew_after: u32,
    /// Heartbeats in a row with a producer up and the robot silent.
    deaf_beats: u64,
    /// Receive errors so far.
    pub(super) receive_errors: u64,
    repairs: ConnectionRepairs,
}

impl PoseIn {
    pub(super) fn open(node: &Node<ipc::Service>, name: &RobotName) -> Result<Self, IpcError> {
        let pose = services::pose(node, name)?;
        Ok(PoseIn {
            name: name.clone(),
            subscriber: pose.subscriber()?,
            listener: pose.listener()?,
            pose,
            woken: false,
            unwoken_sweeps: 0,
            renew_after: RENEW_AFTER_SWEEPS,
            deaf_beats: 0,
            receive_errors: 0,
            repairs: ConnectionRepairs::default(),
        })
    }

    /// What was repaired so far.
    pub(super) fn repairs(&self) -> ConnectionRepairs {
        self.repairs
    }

    /// A wake-up came: consumes it.
    #[inline]
    pub(super) fn woke(&mut self) {
        self.woken = true;
        let _ = self.listener.try_wait(|_| {});
    }

    /// After a sweep that drained `found` samples: when sweeps keep finding samples no
    /// wake-up announced, a new listener to replace this one with (a changed listener list
    /// makes the producer's notifier connect anew).
    pub(super) fn after_sweep(&mut self, found: usize) -> Option<Listener<ipc::Service>> {
        if std::mem::take(&mut self.woken) {
            self.unwoken_sweeps = 0;
            self.renew_after = RENEW_AFTER_SWEEPS;
            return None;
        }
        if found == 0 {
            return None;
        }
        self.repairs.unwoken_samples += found as u64;
        self.unwoken_sweeps += 1;
        if self.unwoken_sweeps < self.renew_after {
            return None;
        }
        self.unwoken_sweeps = 0;
        self.renew_after = (self.renew_after * 2).min(RENEW_AFTER_MAX);
        match self.pose.listener() {
            Ok(l) => {
                self.repairs.listener_renewed += 1;
                tracing::warn!(
                    robot = %self.name,
                    "samples arrive without wake-ups ({} so far): listening anew ({} times so far)",
                    self.repairs.unwoken_samples,
                    self.repairs.listener_renewed
                );
                Some(l)
            }
            Err(e) => {
                tracing::warn!(robot = %self.name, "cannot listen anew: {e}");
                None
            }
        }
    }

    /// Once a heartbeat, while the robot is `silent` (stale, or it has never sent): if its pose
    /// service has a producer's publisher, the subscriber is made anew (a new one connects to
    /// every publisher there is), after two heartbeats and then every 30. A link's publisher
    /// (`bridge zenoh`) is always there and says nothing of a producer behind it.
    pub(super) fn reconnect_if_deaf(&mut self, silent: bool) {
        if !silent || !self.pose.has_owner() {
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
                self.repairs.resubscribed += 1;
                tracing::warn!(
                    robot = %self.name,
                    "a producer is up but no sample arrives: subscribed anew ({} times so far)",
                    self.repairs.resubscribed
                );
            }
            Err(e) => tracing::warn!(robot = %self.name, "cannot subscribe anew: {e}"),
        }
    }
}
