//! The latency baseline: a raw iceoryx2 relay with no jointwatch work in it. It receives pose
//! samples and, for every k-th one, publishes a fault-event-sized message carrying the sample's
//! times, waking in the same mode as the daemon. Two hops through it (producer to relay to
//! subscriber) are what the daemon's end-to-end latency is compared with. In event mode it waits
//! as the daemon does (epoll on the listener's descriptor), so that the comparison isolates
//! jointwatch's own work.

use std::time::Duration;

use iceoryx2::prelude::*;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::wire::NO_SECOND_OPINION;
use jointwatch_ipc::{DomainConfig, EventKind, FaultEvent, PoseSample, RobotName, services};
use serde::{Deserialize, Serialize};

use super::BenchError;
use crate::daemon::WaitMode;
use crate::daemon::reactor::{Reactor, Woken};

/// What a relay run did.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct RelaySummary {
    /// Samples received.
    pub samples: u64,
    /// Messages published.
    pub events: u64,
}

fn message(kind: EventKind, seq: u64, robot_id: u32, s: Option<&PoseSample>) -> FaultEvent {
    FaultEvent {
        robot_id,
        kind: kind as u32,
        event_seq: seq,
        joint: 0,
        second_opinion_joint: NO_SECOND_OPINION,
        offset_deg: f64::NAN,
        scores: [f64::NAN; 7],
        trigger_seq: s.map_or(0, |s| s.seq),
        trigger_sensor_time_ns: s.map_or(0, |s| s.sensor_time_ns),
        trigger_publish_time_ns: s.map_or(0, |s| s.publish_time_ns),
        decision_time_ns: monotonic_ns(),
    }
}

/// Relays robot `robot`'s samples until `samples` have arrived (or a signal).
pub fn run(
    domain: &DomainConfig,
    robot: &RobotName,
    mode: WaitMode,
    every: u64,
    samples: u64,
) -> Result<RelaySummary, BenchError> {
    let node = domain.node::<ipc::Service>("jointwatch-bench-relay")?;
    let pose = services::pose(&node, robot)?;
    let fault = services::fault(&node, robot)?;
    let (sub, listener) = (pose.subscriber()?, pose.listener()?);
    let (publisher, notifier) = (fault.publisher()?, fault.notifier()?);
    let every = every.max(1);
    let mut sum = RelaySummary {
        samples: 0,
        events: 0,
    };
    let publish = |e: FaultEvent| {
        if let Ok(s) = publisher.loan_uninit() {
            let _ = s.write_payload(e).send();
            let _ = notifier.notify();
        }
    };
    publish(message(EventKind::DaemonStarted, 0, robot.id(), None));
    let drain = |sum: &mut RelaySummary| {
        while let Ok(Some(s)) = sub.receive() {
            sum.samples += 1;
            if sum.samples % every == 0 {
                sum.events += 1;
                publish(message(
                    EventKind::BenchTick,
                    sum.events,
                    robot.id(),
                    Some(&s),
                ));
            }
        }
    };
    let mut reactor = Reactor::new().map_err(|e| BenchError::Child {
        what: "relay".into(),
        detail: format!("epoll: {e}"),
    })?;
    // SAFETY: the listener outlives the reactor's use of its descriptor (both live for this
    // call).
    let fd = unsafe { listener.file_descriptor().native_handle() };
    reactor.add(fd, 0).map_err(|e| BenchError::Child {
        what: "relay".into(),
        detail: format!("epoll: {e}"),
    })?;
    let mut spins = 0u64;
    while sum.samples < samples {
        match mode {
            WaitMode::Spin => {
                drain(&mut sum);
                spins = spins.wrapping_add(1);
                if spins % 1024 == 0 && node.wait(Duration::ZERO).is_err() {
                    break;
                }
                std::hint::spin_loop();
            }
            WaitMode::Event => match reactor.wait(100) {
                Ok(Woken::Ready(_)) => {
                    // The daemon's order: drain, consume the wake-up, drain again.
                    drain(&mut sum);
                    let _ = listener.try_wait(|_| {});
                    drain(&mut sum);
                }
                Ok(Woken::Timeout | Woken::Interrupted) => {
                    if node.wait(Duration::ZERO).is_err() {
                        break;
                    }
                }
                Err(_) => break,
            },
        }
    }
    Ok(sum)
}
