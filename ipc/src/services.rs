//! The per-robot services, their names and QoS: one place, used by producer, daemon and
//! controllers alike (opening a service with other settings than it was created with fails).
//!
//! For robot `R`:
//! - `jointwatch/R/pose`: [`PoseSample`]s, producer to daemon (publish-subscribe), plus an event
//!   service of the same name the producer notifies after each send;
//! - `jointwatch/R/fault`: [`FaultEvent`]s, daemon to controllers, plus its event service;
//! - `jointwatch/R/status`: [`Status`] heartbeats, daemon to controllers, plus its event service;
//! - `jointwatch/R/verdict`: [`Verdict`]s, the daemon's decision on every k-th sample when it is
//!   configured to publish them (`verdict_every`), plus its event service.
//!
//! Publishers never block: safe overflow is on (a full subscriber buffer loses its oldest
//! sample), so sequence numbers are how a consumer counts losses.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::domain::{IpcError, RobotName};
use crate::wire::{FaultEvent, PoseSample, Status, Verdict};

/// Buffer sizes and limits.
pub mod qos {
    /// Pose samples a subscriber can hold: one second at 250 Hz.
    pub const POSE_BUFFER: usize = 256;
    /// Pose subscribers (daemon, recorder, benches).
    pub const POSE_MAX_SUBSCRIBERS: usize = 8;
    /// Pose samples a subscriber may hold on loan at once (the daemon takes a batch of this
    /// many before it copies them out and hands them back).
    pub const POSE_MAX_BORROWED: usize = 16;
    /// Pose publishers: one producer per robot (a second one is refused; a dead one's place
    /// is freed by cleanup when the next one starts).
    pub const POSE_MAX_PUBLISHERS: usize = 1;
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
    /// Listeners per event service.
    pub const EVENT_MAX_LISTENERS: usize = 16;
    /// Notifiers per event service.
    pub const EVENT_MAX_NOTIFIERS: usize = 4;
    /// Nodes that may open one service.
    pub const MAX_NODES: usize = 24;
}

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

    /// The service's one publisher, which never blocks on a full subscriber (pose, fault and
    /// status services take one each). When the
    /// place is held, dead processes' ports are cleaned up and it is tried once more; a place
    /// a live process holds is [`IpcError::Taken`], with `taken` saying who and what to do.
    pub fn exclusive_publisher(
        &self,
        node: &Node<S>,
        taken: impl FnOnce() -> String,
    ) -> Result<Publisher<S, T, ()>, IpcError> {
        use iceoryx2::port::publisher::PublisherCreateError;
        let create = || {
            self.data
                .publisher_builder()
                .backpressure_strategy(
                    iceoryx2::port::backpressure_strategy::BackpressureStrategy::DiscardData,
                )
                .create()
        };
        let err = |e| IpcError::iceoryx("create publisher on", &self.name, e);
        match create() {
            Ok(p) => return Ok(p),
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => {}
            Err(e) => return Err(err(e)),
        }
        // Perhaps a killed process's port: cleanup removes it if so.
        let _ = node.try_cleanup_dead_nodes();
        match create() {
            Ok(p) => Ok(p),
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => Err(IpcError::Taken {
                service: self.name.clone(),
                what: taken(),
            }),
            Err(e) => Err(err(e)),
        }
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

fn wakeup<S: iceoryx2::service::Service>(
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
        .max_publishers(qos::POSE_MAX_PUBLISHERS)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx("open service", &name, e))?;
    Ok(Channel {
        data,
        wakeup: wakeup(node, &name)?,
        name,
    })
}

/// A daemon output channel: one publisher, safe overflow, `buffer` samples per subscriber,
/// the newest `history` kept for late joiners.
fn daemon_output<S: iceoryx2::service::Service, T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<S>,
    name: String,
    buffer: usize,
    history: usize,
    subscribers: usize,
) -> Result<Channel<S, T>, IpcError> {
    let data = node
        .service_builder(&service_name(&name)?)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(buffer)
        .history_size(history)
        .max_subscribers(subscribers)
        .max_publishers(1)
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
    daemon_output(
        node,
        fault_name(robot),
        qos::FAULT_BUFFER,
        0,
        qos::FAULT_MAX_SUBSCRIBERS,
    )
}

/// Opens (or creates) the status channel of a robot.
pub fn status<S: iceoryx2::service::Service>(
    node: &Node<S>,
    robot: &RobotName,
) -> Result<Channel<S, Status>, IpcError> {
    daemon_output(
        node,
        status_name(robot),
        qos::STATUS_BUFFER,
        1,
        qos::STATUS_MAX_SUBSCRIBERS,
    )
}

/// Opens (or creates) the verdict channel of a robot.
pub fn verdict<S: iceoryx2::service::Service>(
    node: &Node<S>,
    robot: &RobotName,
) -> Result<Channel<S, Verdict>, IpcError> {
    daemon_output(
        node,
        verdict_name(robot),
        qos::VERDICT_BUFFER,
        0,
        qos::VERDICT_MAX_SUBSCRIBERS,
    )
}
