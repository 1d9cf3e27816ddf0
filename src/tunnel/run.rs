//! The tunnel process: one iceoryx2 link over a Zenoh carrier, driven by a WaitSet.
//!
//! The link moves samples only when it is told to (`propagate`), and learns of new services and
//! offers only when it looks (`discover`). The WaitSet wakes it:
//! - on every publication of a carried service here: the producer and the daemon notify each
//!   service's wake-up event service after each send, and the tunnel listens on them;
//! - on what the carrier delivers from the other side: the carrier signals the link's own wake
//!   service (a thread-local iceoryx2 service type the WaitSet cannot hold), which a small
//!   thread forwards to an event service of this process;
//! - every 100 ms, to discover services and offers that came or went, and report the change.

use std::collections::BTreeSet;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use iceoryx2::waitset::WaitSetRunResult;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_backend::AllowList;
use iceoryx2_link_tunnel::Tunnel;
use jointwatch_ipc::{DomainConfig, IpcError, RobotName, services};
use zenoh::Wait;

use super::TunnelError;
use super::session::ZenohSettings;

/// How often the link looks for services and offers that came or went.
pub(crate) const DISCOVERY_INTERVAL: Duration = Duration::from_millis(100);

/// The iceoryx2 node names the tunnel runs as (visible in `iox2 node list`): this one holds the
/// carried services and the WaitSet's listeners; `-link` is the link's, `-wake` the wake-up
/// thread's.
pub(crate) const NODE_NAME: &str = "jointwatch-bridge-zenoh";

/// What the tunnel carries and how it reaches the others.
#[derive(Debug, Clone)]
pub struct TunnelConfig {
    /// The local iceoryx2 domain.
    pub domain: DomainConfig,
    /// The robots whose `jointwatch/<robot>/*` services are carried, both ways.
    pub robots: Vec<RobotName>,
    /// The Zenoh session.
    pub zenoh: ZenohSettings,
}

/// The allow list of a tunnel for `robots`: each robot's services, nothing else.
pub(crate) fn service_patterns(robots: &[RobotName]) -> Vec<String> {
    robots.iter().map(|r| format!("jointwatch/{r}/*")).collect()
}

/// A change the tunnel reports as it runs.
#[derive(Debug)]
pub enum TunnelEvent<'a> {
    /// The Zenoh session is open and the link set up.
    Started {
        /// This session's Zenoh id.
        zenoh_id: &'a str,
        /// The allow list.
        patterns: &'a [String],
    },
    /// A Zenoh peer (another tunnel) connected or went away.
    Peer {
        zenoh_id: &'a str,
        /// Whether it is connected now.
        connected: bool,
    },
    /// A service began or stopped being bridged.
    Bridged {
        /// The service name.
        service: &'a str,
        /// `publish-subscribe` or `event`.
        pattern: &'static str,
        /// Whether it is bridged now.
        bridged: bool,
    },
}

/// What the tunnel did, reported when it stops.
#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct TunnelSummary {
    /// Discovery cycles run.
    pub discovery_cycles: u64,
    /// Wake-ups that propagated (local publications, carrier deliveries, ticks).
    pub propagations: u64,
    /// Discovery cycles that failed (logged by iceoryx2 with the reason).
    pub discovery_failures: u64,
    /// Propagations in which a bridge failed (logged by iceoryx2 with the reason).
    pub propagation_failures: u64,
    /// The most services bridged at once.
    pub most_bridged: usize,
}

/// One kind of link step that can fail: each failure is counted, the first of a run logged
/// (iceoryx2 logs the reason for each bridge once itself).
struct Failures {
    step: &'static str,
    failing: bool,
}

impl Failures {
    fn new(step: &'static str) -> Self {
        Failures {
            step,
            failing: false,
        }
    }

    /// 1 if `result` failed, else 0.
    fn note<E: std::fmt::Display>(&mut self, result: Result<(), E>) -> u64 {
        match result {
            Ok(()) => {
                self.failing = false;
                0
            }
            Err(e) => {
                if !self.failing {
                    tracing::warn!("iceoryx2 link {} failed: {e}", self.step);
                }
                self.failing = true;
                1
            }
        }
    }
}

fn waitset_error(e: impl std::fmt::Debug) -> TunnelError {
    TunnelError::WaitSet(format!("{e:?}"))
}

fn pattern_name(p: &MessagingPattern) -> Option<&'static str> {
    match p {
        MessagingPattern::PublishSubscribe(_) => Some("publish-subscribe"),
        MessagingPattern::Event(_) => Some("event"),
        _ => None,
    }
}

/// Runs the tunnel until SIGINT or SIGTERM. `report` hears of the start, of peers and of
/// bridged services as they change.
// Long (145 lines): the session, held services, listeners, wake thread and waitset guards it opens
// must all outlive the one wait loop at its end; the cycle closure shares their state
pub fn run(
    cfg: &TunnelConfig,
    mut report: impl FnMut(TunnelEvent<'_>),
) -> Result<TunnelSummary, TunnelError> {
    let session =
        zenoh::open(cfg.zenoh.zenoh_config()?)
            .wait()
            .map_err(|e| TunnelError::Zenoh {
                what: "opening the session".into(),
                why: super::session::without_location(&e.to_string()),
            })?;
    let zenoh_id = session.zid().to_string();

    refuse_a_second_tunnel(&cfg.domain)?;
    let holder = cfg.domain.node::<ipc::Service>(NODE_NAME)?;
    let node = cfg
        .domain
        .node::<ipc::Service>(&format!("{NODE_NAME}-link"))?;
    let config = node.config().clone();
    let carrier = ZenohCarrier::open(session.clone())
        .map_err(|e| TunnelError::Link(format!("zenoh carrier: {e}")))?;
    let patterns = service_patterns(&cfg.robots);
    let allow = AllowList::new(&patterns);
    let mut link = Link::new(node, Tunnel::new(carrier, &config))
        .with_filter(move |name: &ServiceName| allow.admits(name.as_str()));

    // The carried services, held open by a node of their own from the start with jointwatch's
    // QoS: the link sees each as a local service, present on both sides, and exports it. (A
    // service only a remote offers, the link mirrors with iceoryx2's default QoS, which
    // jointwatch's processes cannot open; and a service that turns from mirrored to local when
    // its first local user comes is bridged anew, losing what is sent meanwhile.) Their
    // wake-ups: a local publication is forwarded at once.
    let mut carried = Vec::new();
    let mut local_wakeups = Vec::new();
    for r in &cfg.robots {
        let node = &holder;
        let (pose, fault) = (services::pose(node, r)?, services::fault(node, r)?);
        let (status, verdict) = (services::status(node, r)?, services::verdict(node, r)?);
        let session = services::session(node, r)?;
        local_wakeups.extend([
            pose.listener()?,
            fault.listener()?,
            status.listener()?,
            verdict.listener()?,
            session.listener()?,
        ]);
        carried.push((pose, fault, status, verdict, session));
    }

    // The carrier's deliveries, forwarded by a thread to an event service of this process.
    let arrivals_name = format!("jointwatch-bridge-zenoh/{}/arrivals", std::process::id());
    let arrivals_service = ServiceName::new(&arrivals_name)
        .map_err(|e| IpcError::iceoryx("name service", &arrivals_name, e))?;
    let arrivals = holder
        .service_builder(&arrivals_service)
        .event()
        .open_or_create()
        .map_err(|e| IpcError::iceoryx("open event service", &arrivals_name, e))?;
    let arrivals_listener = arrivals
        .listener_builder()
        .create()
        .map_err(|e| IpcError::iceoryx("create listener on", &arrivals_name, e))?;
    let carrier_wake = link
        .listener()
        .map_err(|e| TunnelError::Link(format!("wake listener: {e}")))?;
    let stop = Arc::new(AtomicBool::new(false));
    let forwarder = {
        let (stop, domain) = (stop.clone(), cfg.domain.clone());
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let handle = std::thread::Builder::new()
            .name("zenoh-wake".into())
            .spawn(move || forward_wakes(carrier_wake, &domain, &arrivals_name, &stop, ready_tx))
            .map_err(|e| TunnelError::WaitSet(format!("wake-up thread: {e}")))?;
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(e),
            Err(_) => return Err(TunnelError::WaitSet("wake-up thread ended".into())),
        }
        handle
    };

    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(waitset_error)?;
    let mut guards = Vec::new();
    for l in &local_wakeups {
        guards.push(waitset.attach_notification(l).map_err(waitset_error)?);
    }
    let _arrivals_guard = waitset
        .attach_notification(&arrivals_listener)
        .map_err(waitset_error)?;
    let tick = waitset
        .attach_interval(DISCOVERY_INTERVAL)
        .map_err(waitset_error)?;

    report(TunnelEvent::Started {
        zenoh_id: &zenoh_id,
        patterns: &patterns,
    });
    tracing::info!(
        "zenoh session {zenoh_id}: carrying {} in domain {}",
        patterns.join(", "),
        cfg.domain.domain
    );

    let mut summary = TunnelSummary::default();
    let mut bridged: BTreeSet<(String, &'static str)> = BTreeSet::new();
    let mut peers: BTreeSet<String> = BTreeSet::new();
    let mut discovery = Failures::new("discovery");
    let mut propagation = Failures::new("propagation");
    let mut cycle = |link: &mut Link<_, _>, discover: bool, summary: &mut TunnelSummary| {
        if discover {
            summary.discovery_cycles += 1;
            summary.discovery_failures += discovery.note(link.discover());
            report_changes(
                link,
                &config,
                &session,
                &mut bridged,
                &mut peers,
                &mut report,
            );
            summary.most_bridged = summary.most_bridged.max(bridged.len());
        }
        summary.propagations += 1;
        summary.propagation_failures += propagation.note(link.propagate());
    };
    cycle(&mut link, true, &mut summary);
    let result = loop {
        let r = waitset.wait_and_process_once(|id| {
            for l in &local_wakeups {
                let _ = l.try_wait(|_| {});
            }
            let _ = arrivals_listener.try_wait(|_| {});
            cycle(&mut link, id.has_event_from(&tick), &mut summary);
            CallbackProgression::Continue
        });
        match r {
            Ok(WaitSetRunResult::TerminationRequest) => break Ok(()),
            Ok(_) => {}
            Err(e) => break Err(waitset_error(e)),
        }
    };
    stop.store(true, Ordering::Relaxed);
    let _ = forwarder.join();
    result.map(|()| summary)
}

/// A second tunnel in one domain would send every local sample to the other hosts twice, and
/// deliver theirs here twice: it is refused, naming the first one's process.
fn refuse_a_second_tunnel(domain: &DomainConfig) -> Result<(), TunnelError> {
    use iceoryx2::node::{NodeState, NodeView};
    let config = domain.iceoryx_config()?;
    let mut running = None;
    let _ = Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Alive(view) = &state
            && view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == NODE_NAME)
        {
            running = Some(view.id().pid::<ipc::Service>().map(|p| p.value()));
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    match running {
        None => Ok(()),
        Some(pid) => Err(TunnelError::Ipc(IpcError::Taken {
            service: NODE_NAME.into(),
            what: format!(
                "another bridge zenoh{} already carries domain {}: a second would deliver every \
                 sample twice; stop it first",
                pid.map_or(String::new(), |p| format!(" (pid {p})")),
                domain.domain
            ),
        })),
    }
}

/// Tells `report` which peers and bridged services came or went since the last look.
fn report_changes<B: iceoryx2_link_backend::Backend<ipc::Service>>(
    link: &Link<ipc::Service, B>,
    config: &iceoryx2::config::Config,
    session: &zenoh::Session,
    bridged: &mut BTreeSet<(String, &'static str)>,
    peers: &mut BTreeSet<String>,
    report: &mut impl FnMut(TunnelEvent<'_>),
) {
    let now: BTreeSet<String> = session
        .info()
        .peers_zid()
        .wait()
        .map(|z| z.to_string())
        .collect();
    for z in now.difference(peers) {
        tracing::info!("zenoh peer {z} connected");
        report(TunnelEvent::Peer {
            zenoh_id: z,
            connected: true,
        });
    }
    for z in peers.difference(&now) {
        tracing::info!("zenoh peer {z} went away");
        report(TunnelEvent::Peer {
            zenoh_id: z,
            connected: false,
        });
    }
    *peers = now;

    let mut now = BTreeSet::new();
    let listed = ipc::Service::list(config, |d| {
        let s = &d.static_details;
        if let Some(pattern) = pattern_name(s.messaging_pattern())
            && link.bridges().contains(s.service_hash())
        {
            now.insert((s.name().to_string(), pattern));
        }
        CallbackProgression::Continue
    });
    if listed.is_err() {
        // A service being removed while listed; the next look sees the settled state.
        return;
    }
    for (service, pattern) in now.difference(bridged) {
        tracing::info!("bridging {service} ({pattern})");
        report(TunnelEvent::Bridged {
            service,
            pattern,
            bridged: true,
        });
    }
    for (service, pattern) in bridged.difference(&now) {
        tracing::info!("no longer bridging {service} ({pattern})");
        report(TunnelEvent::Bridged {
            service,
            pattern,
            bridged: false,
        });
    }
    *bridged = now;
}

/// The wake-up thread: waits on the link's wake service (which the carrier signals on every
/// delivery and offer change) and notifies the main WaitSet through `arrivals_name`.
fn forward_wakes(
    carrier_wake: iceoryx2::port::listener::Listener<iceoryx2_link_backend::WakeService>,
    domain: &DomainConfig,
    arrivals_name: &str,
    stop: &AtomicBool,
    ready: std::sync::mpsc::Sender<Result<(), TunnelError>>,
) {
    let setup = || -> Result<_, TunnelError> {
        let node = domain.node::<ipc::Service>(&format!("{NODE_NAME}-wake"))?;
        let name = ServiceName::new(arrivals_name)
            .map_err(|e| IpcError::iceoryx("name service", arrivals_name, e))?;
        let factory = node
            .service_builder(&name)
            .event()
            .open_or_create()
            .map_err(|e| IpcError::iceoryx("open event service", arrivals_name, e))?;
        let notifier = factory
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("create notifier on", arrivals_name, e))?;
        Ok((node, notifier))
    };
    let notifier = setup();
    let (_node, notifier) = match notifier {
        Ok(n) => {
            let _ = ready.send(Ok(()));
            n
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return;
        }
    };
    while !stop.load(Ordering::Relaxed) {
        let mut woke = false;
        if let Err(e) = carrier_wake.timed_wait(|_| woke = true, DISCOVERY_INTERVAL) {
            tracing::warn!("zenoh carrier wake-up: {e:?}; falling back to the 100 ms tick");
            return;
        }
        if woke {
            let _ = notifier.notify();
        }
    }
}
