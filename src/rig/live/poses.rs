//! The camera's side of the live producer: each NatNet frame of the rigid body put on
//! CLOCK_MONOTONIC at its mid-exposure, and held in a fixed queue until the controller's joints
//! at that instant are known (or it has waited long enough). A full queue drops its oldest
//! pose, counted; the first frame after a restart of Motive is marked.

use jointwatch_util::ring::Ring;

use super::clock::ClockMap;
use super::silence::Silence;
use crate::natnet::BodyFrame;
use crate::natnet::client::NatNetClient;
use crate::source::Source;

/// Poses that can wait at once (20 ms of a 1 kHz camera).
const WAITING: usize = 32;

/// A pose waiting for its joints.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Waiting {
    pub frame: BodyFrame,
    /// When it arrived, ns.
    pub arrival_ns: u64,
    /// Its mid-exposure, ns: the instant its joints are read at.
    pub instant_ns: u64,
    /// The first frame after Motive restarted.
    pub restarted: bool,
}

/// The frames waiting, oldest first.
pub(crate) struct PoseQueue {
    waiting: Ring<Waiting, WAITING>,
    clock: ClockMap,
    clock_hz: f64,
    /// The number of the last frame the client handed out.
    last_handed: Option<i32>,
    overflowed: u64,
    quiet: Silence,
}

impl PoseQueue {
    pub fn new(natnet: &NatNetClient, now_ns: u64) -> Self {
        PoseQueue {
            waiting: Ring::default(),
            clock: ClockMap::default(),
            clock_hz: natnet.info().clock_hz.max(1) as f64,
            last_handed: None,
            overflowed: 0,
            quiet: Silence::new("the NatNet server (no frame of the rigid body)", now_ns),
        }
    }

    /// Queues the frames that have arrived; logs a server gone quiet.
    pub fn poll(&mut self, natnet: &mut NatNetClient, now_ns: u64) {
        let before = natnet.received();
        // NatNet's poll cannot fail: it counts what it skips.
        let _ = natnet.poll_readings(&mut |f, t| self.take(f, t));
        if natnet.received() > before {
            self.quiet.heard(now_ns);
        } else {
            self.quiet.check(now_ns);
        }
    }

    fn take(&mut self, f: &BodyFrame, arrival_ns: u64) {
        let hz = self.clock_hz;
        self.clock.add(f.transmit_ticks as f64 / hz, arrival_ns);
        let instant_ns = self
            .clock
            .to_monotonic(f.mid_exposure_ticks as f64 / hz)
            .unwrap_or(arrival_ns);
        // The client hands frames in order of their numbers, except the first after a
        // restart of Motive.
        let restarted = self.last_handed.is_some_and(|l| f.frame_number <= l);
        self.last_handed = Some(f.frame_number);
        if self.waiting.is_full() {
            // No room: the oldest waiter is dropped, and counted (a restart it marked passes
            // to the next).
            let dropped = self.waiting.pop_oldest().is_some_and(|w| w.restarted);
            self.overflowed += 1;
            if let Some(next) = self.waiting.oldest_mut() {
                next.restarted |= dropped;
            }
        }
        self.waiting.push(Waiting {
            frame: *f,
            arrival_ns,
            instant_ns,
            restarted,
        });
    }

    /// The oldest pose waiting.
    pub fn oldest(&self) -> Option<Waiting> {
        self.waiting.oldest().copied()
    }

    /// Takes the oldest pose out.
    pub fn pop(&mut self) {
        self.waiting.pop_oldest();
    }

    /// Poses dropped from a full queue.
    pub fn overflowed(&self) -> u64 {
        self.overflowed
    }

    /// Motive's clock against CLOCK_MONOTONIC, ppm.
    pub fn drift_ppm(&self) -> f64 {
        self.clock.drift_ppm()
    }
}
