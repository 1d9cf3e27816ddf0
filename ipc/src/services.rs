//! The per-robot services, their names and QoS: one place, used by producer, daemon and
//! controllers alike (opening a service with other settings than it was created with fails).
//!
//! For robot `R`:
//! - `jointwatch/R/pose`: [`PoseSample`]s, producer to daemon (publish-subscribe), plus an event
//!   service of the same name the producer notifies after each send;
//! - `jointwatch/R/fault`: [`FaultEvent`]s, daemon to controllers, plus its event service;
//! - `jointwatch/R/status`: [`Status`] heartbeats, daemon to controllers, plus its event service;
//! - `jointwatch/R/verdict`: [`Verdict`]s, the daemon's decision on every k-th sample when it is
//!   configured to publish them (`verdict_every`), plus its event service;
//! - `jointwatch/R/session`: [`SessionControl`]s both ways, a producer's end of session and the
//!   daemon's answer, plus its event service (which wakes the producer waiting for the answer;
//!   the producer wakes the daemon through the pose service's, behind its last sample).
//!
//! Publishers never block: safe overflow is on (a full subscriber buffer loses its oldest
//! sample), so sequence numbers are how a consumer counts losses.
//!
//! Each data service has one owner (the robot's producer, or its daemon), whose publisher is
//! named [`OWNER_PORT`]; a second owner is refused. Beside it, a service admits
//! [`qos::LINK_PUBLISHERS`] unnamed publishers: an iceoryx2 link (`jointwatch bridge zenoh`)
//! holds one on every service it carries, to publish what arrives from the other host.

use iceoryx2::port::port_name::PortName;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::domain::RobotName;
use crate::error::IpcError;
use crate::wire::{FaultEvent, PoseSample, SessionControl, Status, Verdict};

/// Buffer sizes and limits.
pub mod qos {
    /// Pose samples a subscriber can hold: one second at 250 Hz.
    pub const POSE_BUFFER: usize = 256;
    /// Pose subscribers (daemon, recorder, benches).
    pub const POSE_MAX_SUBSCRIBERS: usize = 8;
    /// Pose samples a subscriber may hold on loan at once (the daemon takes a batch of this
    /// many before it copies them out and hands them back).
    pub const POSE_MAX_BORROWED: usize = 16;
    /// Publishers iceoryx2 links may hold on each service beside its owner: jointwatch's
    /// tunnel (`bridge zenoh`, one per domain) and one more link or gateway.
    pub const LINK_PUBLISHERS: usize = 2;
    /// Publishers of every data service: its owner (a producer or the daemon; a second owner
    /// is refused, a dead one's place is freed by cleanup when the next one starts) and the
    /// links.
    pub const MAX_PUBLISHERS: usize = 1 + LINK_PUBLISHERS;
    /// Fault events a subscriber can hold.
    pub const FAULT_BUFFER: usize = 64;
    /// Fault-event subscribers (line controllers, watchers, benches).
    pub const FAULT_MAX_SUBSCRIBERS: usize = 16;
    /// Status heartbeats a subscriber can hold; the newest is also kept as history for late
    /// joiners.
    pub const STATUS_BUFFER: usize = 8;
    /// Status subscribers.
    pub const STATUS_MAX_SUBSCRIBERS: usize = 16;
    /// Verdicts a subscriber can hold.
    pub const VERDICT_BUFFER: usize = 256;
    /// Verdict subscribers (plotters, recorders, benches).
    pub const VERDICT_MAX_SUBSCRIBERS: usize = 8;
    /// Session messages a subscriber can hold.
    pub const SESSION_BUFFER: usize = 8;
    /// Session subscribers (the producer, the daemon, a recorder, links).
    pub const SESSION_MAX_SUBSCRIBERS: usize = 8;
    /// Publishers of the session service: a producer, the daemon and the links.
    pub const SESSION_MAX_PUBLISHERS: usize = 2 + LINK_PUBLISHERS;
    /// Listeners per event service.
    pub const EVENT_MAX_LISTENERS: usize = 16;
    /// Notifiers per event service.
    pub const EVENT_MAX_NOTIFIERS: usize = 4;
    /// Nodes that may open one service.
    pub const MAX_NODES: usize = 24;
}

/// The port name of a data service's owner publisher (see [`Channel::exclusive_publisher`]).
pub const OWNER_PORT: &str = "jointwatch-owner";

/// Name of the pose service (and of its event service).
pub fn pose_name(robot: &RobotName) -> String {
    format!("jointwatch/{robot}/pose")
}

/// Name of the fault-event service (and of its event service).
pub fn fault_name(robot: &RobotName) -> String {
    format!("jointwatch/{robot}/fault")
}

/// Name of the status service (and of its event service).
pub fn status_name(robot: &RobotName) -> String {
    format!("jointwatch/{robot}/status")
}

/// Name of the verdict service (and of its event service).
pub fn verdict_name(robot: &RobotName) -> String {
    format!("jointwatch/{robot}/verdict")
}

/// Name of the session service (and of its event service).
pub fn session_name(robot: &RobotName) -> String {
    format!("jointwatch/{robot}/session")
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| IpcError::iceoryx("name service", name, e))
}

/// A publish-subscribe service and the event service that wakes its subscribers.
pub struct Channel<S: iceoryx2::service::Service, T: core::fmt::Debug + ZeroCopySend + 'static> {
    /// The data service.
    pub data: publish_subscribe::PortFactory<S, T, ()>,
    /// The wake-up service of the same name.
    pub wakeup: event::PortFactory<S>,
    name: String,
}

impl<S: iceoryx2::service::Service, T: core::fmt::Debug + ZeroCopySend + 'static> Channel<S, T> {
    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The service's owner publisher (named [`OWNER_PORT`]), which never blocks on a full
    /// subscriber (pose, fault and status services take one owner each). When another owner
    /// holds the place, dead processes' ports are cleaned up and it is tried once more; an owner
    /// a live process holds is [`IpcError::Taken`], with `taken` saying who and what to do.
    ///
    /// Two owners starting at the same moment may both be refused, never both admitted: each
    /// registers its publisher before it looks for another.
    pub fn exclusive_publisher(
        &self,
        node: &Node<S>,
        taken: impl FnOnce() -> String,
    ) -> Result<Publisher<S, T, ()>, IpcError> {
        use iceoryx2::port::publisher::PublisherCreateError;
        let owner = PortName::new(OWNER_PORT).expect("OWNER_PORT is a valid port name");
        let err = |e| IpcError::iceoryx("create publisher on", &self.name, e);
        for attempt in 0..2 {
            let created = self
                .data
                .publisher_builder()
                .name(&owner)
                .backpressure_strategy(
                    iceoryx2::port::backpressure_strategy::BackpressureStrategy::DiscardData,
                )
                .create();
            match created {
                Ok(p) if !self.has_other_owner(p.id()) => return Ok(p),
                Ok(p) => drop(p),
                Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => {}
                Err(e) => return Err(err(e)),
            }
            if attempt == 0 {
                // Perhaps a killed process's port: cleanup removes it if so.
                let _ = node.try_cleanup_dead_nodes();
            }
        }
        Err(IpcError::Taken {
            service: self.name.clone(),
            what: taken(),
        })
    }

    /// Whether an owner publisher other than `mine` is registered on the service.
    fn has_other_owner(&self, mine: iceoryx2::identifiers::UniquePublisherId) -> bool {
        self.find_owner(|id| id != mine)
    }

    /// Whether the service has an owner publisher (a producer, or the daemon), as opposed to
    /// none or only links' publishers. It may be a dead process's until cleanup.
    pub fn has_owner(&self) -> bool {
        self.find_owner(|_| true)
    }

    fn find_owner(&self, admit: impl Fn(iceoryx2::identifiers::UniquePublisherId) -> bool) -> bool {
        let mut found = false;
        self.data.dynamic_config().list_publishers(|p| {
            if p.publisher_name.as_str() == OWNER_PORT && admit(p.publisher_id) {
                found = true;
                CallbackProgression::Stop
            } else {
                CallbackProgression::Continue
            }
        });
        found
    }

    /// A publisher that is no owner (the session service takes one from the producer and one
    /// from the daemon); like the owner's, it never blocks on a full subscriber.
    pub fn shared_publisher(&self) -> Result<Publisher<S, T, ()>, IpcError> {
        self.data
            .publisher_builder()
            .backpressure_strategy(
                iceoryx2::port::backpressure_strategy::BackpressureStrategy::DiscardData,
            )
            .create()
            .map_err(|e| IpcError::iceoryx("create publisher on", &self.name, e))
    }

    /// A subscriber.
    pub fn subscriber(&self) -> Result<iceoryx2::port::subscriber::Subscriber<S, T, ()>, IpcError> {
        self.data
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("create subscriber on", &self.name, e))
    }

    /// A notifier for the wake-up service.
    pub fn notifier(&self) -> Result<iceoryx2::port::notifier::Notifier<S>, IpcError> {
        self.wakeup
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("create notifier on", &self.name, e))
    }

    /// A listener for the wake-up service (attach it to a WaitSet).
    pub fn listener(&self) -> Result<iceoryx2::port::listener::Listener<S>, IpcError> {
        self.wakeup
            .listener_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("create listener on", &self.name, e))
    }
}

/// Opens (or creates) the wake-up event service beside the data service `name`, with the QoS
/// every jointwatch process uses (an iceoryx2 link listens on it to forward publications at
/// once).
pub fn wakeup<S: iceoryx2::service::Service>(
    node: &Node<S>,
    name: &str,
) -> Result<event::PortFactory<S>, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_listeners(qos::EVENT_MAX_LISTENERS)
        .max_notifiers(qos::EVENT_MAX_NOTIFIERS)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx("open event service", name, e))
}

/// Opens (or creates) the pose channel of a robot.
pub fn pose<S: iceoryx2::service::Service>(
    node: &Node<S>,
    robot: &RobotName,
) -> Result<Channel<S, PoseSample>, IpcError> {
    let name = pose_name(robot);
    let data = node
        .service_builder(&service_name(&name)?)
        .publish_subscribe::<PoseSample>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(qos::POSE_BUFFER)
        .subscriber_max_borrowed_samples(qos::POSE_MAX_BORROWED)
        .history_size(0)
        .max_subscribers(qos::POSE_MAX_SUBSCRIBERS)
        .max_publishers(qos::MAX_PUBLISHERS)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx("open service", &name, e))?;
    Ok(Channel {
        data,
        wakeup: wakeup(node, &name)?,
        name,
    })
}

/// Opens (or creates) the session channel of a robot.
pub fn session<S: iceoryx2::service::Service>(
    node: &Node<S>,
    robot: &RobotName,
) -> Result<Channel<S, SessionControl>, IpcError> {
    channel(
        node,
        session_name(robot),
        qos::SESSION_BUFFER,
        0,
        qos::SESSION_MAX_SUBSCRIBERS,
        qos::SESSION_MAX_PUBLISHERS,
    )
}

/// A channel with safe overflow, `buffer` samples per subscriber, the newest `history` kept
/// for late joiners.
fn channel<S: iceoryx2::service::Service, T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<S>,
    name: String,
    buffer: usize,
    history: usize,
    subscribers: usize,
    publishers: usize,
) -> Result<Channel<S, T>, IpcError> {
    let data = node
        .service_builder(&service_name(&name)?)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(buffer)
        .history_size(history)
        .max_subscribers(subscribers)
        .max_publishers(publishers)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx("open service", &name, e))?;
    Ok(Channel {
        data,
        wakeup: wakeup(node, &name)?,
        name,
    })
}

/// Opens (or creates) the fault-event channel of a robot.
pub fn fault<S: iceoryx2::service::Service>(
    node: &Node<S>,
    robot: &RobotName,
) -> Result<Channel<S, FaultEvent>, IpcError> {
    channel(
        node,
        fault_name(robot),
        qos::FAULT_BUFFER,
        0,
        qos::FAULT_MAX_SUBSCRIBERS,
        qos::MAX_PUBLISHERS,
    )
}

/// Opens (or creates) the status channel of a robot.
pub fn status<S: iceoryx2::service::Service>(
    node: &Node<S>,
    robot: &RobotName,
) -> Result<Channel<S, Status>, IpcError> {
    channel(
        node,
        status_name(robot),
        qos::STATUS_BUFFER,
        1,
        qos::STATUS_MAX_SUBSCRIBERS,
        qos::MAX_PUBLISHERS,
    )
}

/// Opens (or creates) the verdict channel of a robot.
pub fn verdict<S: iceoryx2::service::Service>(
    node: &Node<S>,
    robot: &RobotName,
) -> Result<Channel<S, Verdict>, IpcError> {
    channel(
        node,
        verdict_name(robot),
        qos::VERDICT_BUFFER,
        0,
        qos::VERDICT_MAX_SUBSCRIBERS,
        qos::MAX_PUBLISHERS,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DomainConfig;

    #[test]
    fn a_links_publisher_is_no_owner_and_a_second_owner_is_refused() {
        let domain = DomainConfig::new(&format!("jwipc_owner_{}", std::process::id()));
        {
            let node = domain.node::<ipc::Service>("owner-test").unwrap();
            let robot = RobotName::new("r1").unwrap();
            let pose = pose(&node, &robot).unwrap();
            assert!(!pose.has_owner());
            // What an iceoryx2 link holds on every service it carries: an unnamed publisher.
            let _link = pose.data.publisher_builder().create().unwrap();
            assert!(!pose.has_owner());
            let owner = pose.exclusive_publisher(&node, || "first".into()).unwrap();
            assert!(pose.has_owner());
            let second = pose.exclusive_publisher(&node, || "held by the first".into());
            match second {
                Err(IpcError::Taken { what, .. }) => assert_eq!(what, "held by the first"),
                other => panic!("a second owner was not refused: {:?}", other.map(|_| ())),
            }
            drop(owner);
            assert!(!pose.has_owner());
            pose.exclusive_publisher(&node, || "none left".into())
                .expect("the place is free again");
        }
        domain.remove_leftovers();
    }
}
