//! The benches' baseline: a raw iceoryx2 relay with no jointwatch work in it. For each of its
//! robots it receives pose samples and, for every k-th one, publishes a verdict carrying the
//! sample's times (the daemon's message for it, with nothing decided), waking in the same mode as the daemon and taking the
//! samples as it does (a batch on loan, then handed back in a row). Two hops through
//! it (producer to relay to subscriber) are what the daemon's end-to-end latency is compared
//! with, and its rate with K robots publishing flat out is the daemon's throughput baseline. In
//! event mode it waits as the daemon does (epoll on the listeners' descriptors), so that the
//! comparison isolates jointwatch's own work.

use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::wire::{NO_SECOND_OPINION, Verdict};
use jointwatch_ipc::{DomainConfig, EventKind, FaultEvent, PoseSample, RobotName, services};
use serde::{Deserialize, Serialize};

use super::BenchError;
use jointwatch_daemon::WaitMode;
use jointwatch_daemon::reactor::{Reactor, Woken};

/// Samples taken on loan at once, as the daemon does.
const BATCH: usize = jointwatch_ipc::services::qos::POSE_MAX_BORROWED;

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

/// A verdict on sample `s` that decides nothing (the relay runs no model).
fn verdict(seq: u64, robot_id: u32, s: &PoseSample) -> Verdict {
    Verdict {
        robot_id,
        class: 0,
        raised_joint: 0,
        second_opinion_joint: NO_SECOND_OPINION,
        verdict_seq: seq,
        scores: [f64::NAN; 7],
        offset_deg: f64::NAN,
        sample_seq: s.seq,
        sample_sensor_time_ns: s.sensor_time_ns,
        sample_publish_time_ns: s.publish_time_ns,
        decision_time_ns: monotonic_ns(),
    }
}

/// One robot's ports in the relay.
struct RelayedRobot {
    id: u32,
    sub: iceoryx2::port::subscriber::Subscriber<ipc::Service, PoseSample, ()>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, FaultEvent, ()>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    verdicts: iceoryx2::port::publisher::Publisher<ipc::Service, Verdict, ()>,
    verdict_notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    received: u64,
}

impl RelayedRobot {
    fn publish(&self, e: FaultEvent) -> bool {
        match self.publisher.loan_uninit() {
            Ok(s) => {
                let sent = s.write_payload(e).send().is_ok();
                let _ = self.notifier.notify();
                sent
            }
            Err(_) => false,
        }
    }

    /// Publishes a verdict (the daemon's per-sample message, with nothing decided).
    fn publish_verdict(&self, v: Verdict) -> bool {
        match self.verdicts.loan_uninit() {
            Ok(s) => {
                let sent = s.write_payload(v).send().is_ok();
                let _ = self.verdict_notifier.notify();
                sent
            }
            Err(_) => false,
        }
    }

    /// Every queued sample; a verdict for every `every`-th. Taken as the daemon takes them:
    /// a batch on loan, then handed back in a row.
    fn drain(&mut self, every: u64, sum: &mut RelaySummary) {
        let mut on_loan: [Option<Sample<ipc::Service, PoseSample, ()>>; BATCH] = Default::default();
        loop {
            let mut n = 0;
            while n < BATCH {
                match self.sub.receive() {
                    Ok(Some(s)) => {
                        on_loan[n] = Some(s);
                        n += 1;
                    }
                    _ => break,
                }
            }
            for held in &mut on_loan[..n] {
                let Some(s) = held.take() else { continue };
                self.received += 1;
                sum.samples += 1;
                if self.received % every == 0 {
                    sum.events += 1;
                    self.publish_verdict(verdict(sum.events, self.id, &s));
                }
            }
            if n < BATCH {
                break;
            }
        }
    }
}

fn epoll_err(e: std::io::Error) -> BenchError {
    BenchError::Child {
        what: "relay".into(),
        detail: format!("epoll: {e}"),
    }
}

/// Relays the robots' samples until `samples` have arrived over all of them (or a signal).
// Long (84 lines): opens the ports and the reactor, then one loop owns them and the summary,
// in spin or event mode, waiting as the daemon does
pub fn run(
    domain: &DomainConfig,
    robots: &[RobotName],
    mode: WaitMode,
    every: u64,
    samples: u64,
) -> Result<RelaySummary, BenchError> {
    let node = domain.node::<ipc::Service>("jointwatch-bench-relay")?;
    let mut ports = Vec::with_capacity(robots.len());
    for robot in robots {
        let pose = services::pose(&node, robot)?;
        let fault = services::fault(&node, robot)?;
        let verdict = services::verdict(&node, robot)?;
        ports.push(RelayedRobot {
            id: robot.id(),
            sub: pose.subscriber()?,
            listener: pose.listener()?,
            publisher: fault.exclusive_publisher(&node, || {
                format!("robot {robot}'s fault service is already published")
            })?,
            notifier: fault.notifier()?,
            verdicts: verdict.exclusive_publisher(&node, || {
                format!("robot {robot}'s verdict service is already published")
            })?,
            verdict_notifier: verdict.notifier()?,
            received: 0,
        });
    }
    let every = every.max(1);
    let mut sum = RelaySummary {
        samples: 0,
        events: 0,
    };
    for p in &ports {
        p.publish(message(EventKind::DaemonStarted, 0, p.id, None));
    }
    let mut reactor = Reactor::new().map_err(epoll_err)?;
    for (i, p) in ports.iter().enumerate() {
        // SAFETY: the listener outlives the reactor's use of its descriptor (both live for
        // this call).
        let fd = unsafe { p.listener.file_descriptor().native_handle() };
        reactor.add(fd, i as u64).map_err(epoll_err)?;
    }
    let mut spins = 0u64;
    let mut ready = Vec::with_capacity(robots.len());
    while sum.samples < samples {
        match mode {
            WaitMode::Spin => {
                for p in &mut ports {
                    p.drain(every, &mut sum);
                }
                spins = spins.wrapping_add(1);
                if spins % 1024 == 0 && jointwatch_ipc::signal::termination_requested(&node) {
                    break;
                }
                std::hint::spin_loop();
            }
            WaitMode::Event => match reactor.wait(100) {
                Ok(Woken::Ready(events)) => {
                    ready.clear();
                    ready.extend(events.iter().map(|e| e.u64 as usize));
                    // The daemon's order: drain, consume the wake-up, drain again.
                    for &i in &ready {
                        let p = &mut ports[i];
                        p.drain(every, &mut sum);
                        let _ = p.listener.try_wait(|_| {});
                        p.drain(every, &mut sum);
                    }
                }
                Ok(Woken::Timeout | Woken::Interrupted) => {
                    // As the daemon: a missed wake-up costs at most the timeout.
                    for p in &mut ports {
                        p.drain(every, &mut sum);
                    }
                    if jointwatch_ipc::signal::termination_requested(&node) {
                        break;
                    }
                }
                Err(_) => break,
            },
        }
    }
    Ok(sum)
}
