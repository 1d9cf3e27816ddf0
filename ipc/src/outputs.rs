//! One robot's outputs as a consumer reads them: its fault events, its status heartbeats and
//! whether the daemon still beats, and its verdicts where asked for. `jointwatch watch`, the
//! recorder, the MQTT bridge and `examples/line_controller.rs` all read a robot through this,
//! so that the drain order, the wake-up handling and the silence rule are written once.
//!
//! The ports are attached to the consumer's own WaitSet (beside whatever else it waits on);
//! on each wake-up [`RobotOutputs::take`] drains what woke and hands every output to a
//! callback. Each tick of the consumer's interval looks at every queue too: a wake-up that
//! iceoryx2 never connected (it gives up silently when its one attempt fails) then costs a
//! tick, not an event.

use core::cell::Cell;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSet, WaitSetAttachmentId, WaitSetGuard, WaitSetRunResult};

use crate::domain::RobotName;
use crate::error::IpcError;
use crate::heartbeat::{HeartbeatMonitor, Liveness};
use crate::services;
use crate::wire::{FaultEvent, Status, Verdict};

/// One thing a robot's daemon said, or that it went silent or came back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Output {
    /// A fault event.
    Event(FaultEvent),
    /// A status heartbeat.
    Status(Status),
    /// The daemon's heartbeats stopped, or came back (before the heartbeat that ended it).
    Liveness(Liveness),
    /// A verdict (only when opened with verdicts).
    Verdict(Verdict),
}

type Port<T> = (Subscriber<ipc::Service, T, ()>, Listener<ipc::Service>);

/// A robot's fault, status and (optionally) verdict subscribers with their listeners.
pub struct RobotOutputs {
    robot: RobotName,
    faults: Port<FaultEvent>,
    status: Port<Status>,
    verdicts: Option<Port<Verdict>>,
    heartbeats: Cell<HeartbeatMonitor>,
}

/// The WaitSet attachments of one [`RobotOutputs`].
pub struct Attached<'w> {
    faults: WaitSetGuard<'w, 'w, ipc::Service>,
    status: WaitSetGuard<'w, 'w, ipc::Service>,
    verdicts: Option<WaitSetGuard<'w, 'w, ipc::Service>>,
}

/// How often [`RobotOutputs::follow`] looks at every queue and at the heartbeats.
pub const FOLLOW_TICK: core::time::Duration = core::time::Duration::from_millis(100);

/// What a [`RobotOutputs::follow`] callback wants next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Hand on the next output.
    Continue,
    /// Return [`Followed::Stopped`] (outputs still queued stay queued).
    Stop,
}

/// Why [`RobotOutputs::follow`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Followed {
    /// The callback said stop.
    Stopped,
    /// The deadline passed.
    Deadline,
    /// SIGINT or SIGTERM.
    Terminated,
}

fn waitset_error(e: impl core::fmt::Debug) -> IpcError {
    waitset_failed("attach to the waitset", e)
}

fn waitset_failed(action: &'static str, e: impl core::fmt::Debug) -> IpcError {
    IpcError::Iceoryx {
        action,
        name: "a robot's outputs".into(),
        source: format!("{e:?}").into(),
    }
}

impl RobotOutputs {
    /// Subscribes to `robot`'s outputs on `node` (the verdicts too with `verdicts`); the
    /// daemon's silence counts from now.
    pub fn open(
        node: &Node<ipc::Service>,
        robot: &RobotName,
        verdicts: bool,
    ) -> Result<Self, IpcError> {
        let faults = services::fault(node, robot)?;
        let status = services::status(node, robot)?;
        let verdicts = match verdicts {
            true => {
                let v = services::verdict(node, robot)?;
                Some((v.subscriber()?, v.listener()?))
            }
            false => None,
        };
        Ok(RobotOutputs {
            robot: robot.clone(),
            faults: (faults.subscriber()?, faults.listener()?),
            status: (status.subscriber()?, status.listener()?),
            verdicts,
            heartbeats: Cell::new(HeartbeatMonitor::new(crate::time::monotonic_ns())),
        })
    }

    /// The robot.
    pub fn robot(&self) -> &RobotName {
        &self.robot
    }

    /// Attaches the listeners to `waitset`.
    pub fn attach<'w>(
        &'w self,
        waitset: &'w WaitSet<ipc::Service>,
    ) -> Result<Attached<'w>, IpcError> {
        let verdicts = match &self.verdicts {
            Some((_, l)) => Some(waitset.attach_notification(l).map_err(waitset_error)?),
            None => None,
        };
        Ok(Attached {
            faults: waitset
                .attach_notification(&self.faults.1)
                .map_err(waitset_error)?,
            status: waitset
                .attach_notification(&self.status.1)
                .map_err(waitset_error)?,
            verdicts,
        })
    }

    /// Drains what woke `id` (every queue when `ticked`, the consumer's interval) and hands
    /// each output to `f`: the events, then the statuses (a `Back` before the heartbeat that
    /// ended a silence), then the verdicts, then, on a tick, a silence found at `now_ns`.
    pub fn take(
        &self,
        id: &WaitSetAttachmentId<ipc::Service>,
        attached: &Attached<'_>,
        ticked: bool,
        now_ns: u64,
        f: impl FnMut(Output),
    ) {
        let verdicts = attached
            .verdicts
            .as_ref()
            .is_some_and(|g| id.has_event_from(g));
        let woke = Woke {
            faults: ticked || id.has_event_from(&attached.faults),
            status: ticked || id.has_event_from(&attached.status),
            verdicts: ticked || verdicts,
            check: ticked,
        };
        self.drain(woke, now_ns, f);
    }

    /// The consumer's whole loop, for one that waits on nothing else: a WaitSet of its own,
    /// each output handed to `f` as it comes, every queue and the heartbeats looked at each
    /// [`FOLLOW_TICK`], until `f` says [`Flow::Stop`], `deadline_ns` (CLOCK_MONOTONIC) passes
    /// or SIGINT or SIGTERM arrives. Any other signal that interrupts the wait (SIGCONT after
    /// a stop, a debugger's attach) is waited through. `jointwatch watch` and
    /// `examples/line_controller.rs` are this loop.
    pub fn follow(
        &self,
        deadline_ns: Option<u64>,
        mut f: impl FnMut(Output) -> Flow,
    ) -> Result<Followed, IpcError> {
        let waitset = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| waitset_failed("create a waitset for", e))?;
        let attached = self.attach(&waitset)?;
        let tick = waitset
            .attach_interval(FOLLOW_TICK)
            .map_err(waitset_error)?;
        let mut ended = None;
        loop {
            let run = waitset
                .wait_and_process_once(|id| {
                    let ticked = id.has_event_from(&tick);
                    let now = crate::time::monotonic_ns();
                    self.take(&id, &attached, ticked, now, |o| {
                        if ended.is_none() && f(o) == Flow::Stop {
                            ended = Some(Followed::Stopped);
                        }
                    });
                    if ended.is_none() && ticked && deadline_ns.is_some_and(|d| now >= d) {
                        ended = Some(Followed::Deadline);
                    }
                    match ended {
                        Some(_) => CallbackProgression::Stop,
                        None => CallbackProgression::Continue,
                    }
                })
                .map_err(|e| waitset_failed("wait on", e))?;
            if let Some(e) = ended {
                return Ok(e);
            }
            if run == WaitSetRunResult::TerminationRequest {
                return Ok(Followed::Terminated);
            }
        }
    }

    /// Drains every queue and checks the heartbeats at `now_ns`, as on a tick (a consumer's
    /// last look before it ends).
    pub fn take_all(&self, now_ns: u64, f: impl FnMut(Output)) {
        let all = Woke {
            faults: true,
            status: true,
            verdicts: true,
            check: true,
        };
        self.drain(all, now_ns, f);
    }

    fn drain(&self, woke: Woke, now_ns: u64, mut f: impl FnMut(Output)) {
        if woke.faults {
            // Consume the wake-up, then drain every queued event: otherwise the WaitSet wakes
            // at once again.
            let _ = self.faults.1.try_wait(|_| {});
            while let Ok(Some(s)) = self.faults.0.receive() {
                f(Output::Event(*s));
            }
        }
        if woke.status {
            let _ = self.status.1.try_wait(|_| {});
            while let Ok(Some(s)) = self.status.0.receive() {
                if let Some(change) = self.heartbeat(|h| h.heartbeat(&s, now_ns)) {
                    f(Output::Liveness(change));
                }
                f(Output::Status(*s));
            }
        }
        if let Some((sub, lis)) = &self.verdicts
            && woke.verdicts
        {
            let _ = lis.try_wait(|_| {});
            while let Ok(Some(v)) = sub.receive() {
                f(Output::Verdict(*v));
            }
        }
        if woke.check
            && let Some(change) = self.heartbeat(|h| h.check(now_ns))
        {
            f(Output::Liveness(change));
        }
    }

    /// Applies `step` to the heartbeat monitor.
    fn heartbeat(
        &self,
        step: impl FnOnce(&mut HeartbeatMonitor) -> Option<Liveness>,
    ) -> Option<Liveness> {
        let mut h = self.heartbeats.get();
        let change = step(&mut h);
        self.heartbeats.set(h);
        change
    }
}

/// Which queues a wake-up drains.
#[derive(Clone, Copy)]
struct Woke {
    faults: bool,
    status: bool,
    verdicts: bool,
    check: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DomainConfig;
    use crate::wire::EventKind;

    /// What a daemon publishes reaches the consumer in order, events before statuses, and a
    /// daemon whose heartbeat stops is reported silent once, then back with its next one.
    #[test]
    fn events_statuses_and_the_daemons_silence_are_handed_out_in_order() {
        let domain = DomainConfig::new(&format!("jwipc_outputs_{}", std::process::id()));
        {
            let node = domain.node::<ipc::Service>("outputs-test").unwrap();
            let robot = RobotName::new("r1").unwrap();
            let faults = services::fault(&node, &robot).unwrap();
            let status = services::status(&node, &robot).unwrap();
            let fault_out = faults
                .exclusive_publisher(&node, || "taken".into())
                .unwrap();
            let status_out = status
                .exclusive_publisher(&node, || "taken".into())
                .unwrap();
            let outputs = RobotOutputs::open(&node, &robot, false).unwrap();
            assert_eq!(outputs.robot(), &robot);
            let t0 = crate::time::monotonic_ns();
            for seq in 0..2 {
                let e = FaultEvent {
                    kind: EventKind::Raised as u32,
                    event_seq: seq,
                    joint: 3,
                    ..FaultEvent::default()
                };
                fault_out.send_copy(e).unwrap();
            }
            let beat = Status {
                seq: 7,
                time_ns: t0,
                interval_ms: 10,
                ..Status::default()
            };
            status_out.send_copy(beat).unwrap();
            let mut got = Vec::new();
            outputs.take_all(t0, |o| got.push(o));
            let seqs: Vec<String> = got
                .iter()
                .map(|o| match o {
                    Output::Event(e) => format!("event {}", e.event_seq),
                    Output::Status(s) => format!("status {}", s.seq),
                    other => format!("{other:?}"),
                })
                .collect();
            assert_eq!(seqs, ["event 0", "event 1", "status 7"]);
            // Three periods (30 ms) without a heartbeat: silent, once.
            let later = t0 + 40_000_000;
            let mut got = Vec::new();
            outputs.take_all(later, |o| got.push(o));
            outputs.take_all(later + 1, |o| got.push(o));
            assert!(
                matches!(
                    got[..],
                    [Output::Liveness(Liveness::Silent { heard: true, .. })]
                ),
                "{got:?}"
            );
            // The next heartbeat ends it, and comes with its Back.
            status_out
                .send_copy(Status {
                    seq: 8,
                    time_ns: later + 2,
                    ..beat
                })
                .unwrap();
            let mut got = Vec::new();
            outputs.take_all(later + 3, |o| got.push(o));
            assert!(
                matches!(got[..], [Output::Liveness(Liveness::Back), Output::Status(s)] if s.seq == 8),
                "{got:?}"
            );
        }
        domain.remove_leftovers();
    }
}
