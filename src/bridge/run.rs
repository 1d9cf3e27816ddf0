//! `jointwatch bridge mqtt`: subscribes to every robot's fault events and status on iceoryx2,
//! sleeps on a WaitSet, and hands what arrives to the [`Link`]; the connection thread does the
//! rest. Runs until SIGINT or SIGTERM, then says `offline` and disconnects cleanly.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use jointwatch_ipc::heartbeat::Liveness;
use jointwatch_ipc::outputs::{Output, RobotOutputs};
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::{DomainConfig, RobotName};
use serde::Serialize;

use super::BridgeError;
use super::broker::BrokerSettings;
use super::connection::{self, Link};
use super::outbox::OutboxCounts;
use super::schema::{self, EventMessage, WallClock};

/// What to bridge, and where to.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// The cell's name: the second level of every topic.
    pub cell: String,
    /// The robots whose services are bridged.
    pub robots: Vec<RobotName>,
    pub broker: BrokerSettings,
    /// Events held while the broker is away (the oldest go first when full).
    pub buffer: usize,
    /// A robot's status is published at most this often.
    pub status_every: Duration,
    /// The iceoryx2 domain of the daemon.
    pub domain: DomainConfig,
}

impl BridgeConfig {
    /// The bridge's settings from a merged `[mqtt]` section (`jointwatch_daemon::layered`): the
    /// password is `password` when given, else the first line of the section's password file.
    pub fn from_section(
        m: &jointwatch_daemon::MqttConfig,
        password: Option<String>,
        robots: Vec<RobotName>,
        domain: DomainConfig,
    ) -> Result<Self, BridgeError> {
        let url = crate::broker::BrokerUrl::parse(&m.broker)?;
        let setting = |what: &str, why: String| BridgeError::Setting {
            what: what.into(),
            why,
        };
        let password = match (password, &m.password_file) {
            (Some(p), _) => Some(p),
            (None, Some(f)) => {
                let text = jointwatch_util::files::read_text_bounded(std::path::Path::new(f))
                    .map_err(|e| setting(&format!("password file {f}"), e.to_string()))?;
                Some(text.lines().next().unwrap_or("").to_string())
            }
            (None, None) => None,
        };
        if password.is_some() && m.username.is_none() {
            return Err(setting(
                "password",
                "a password needs a user name: give --username (or `username` in [mqtt])".into(),
            ));
        }
        Ok(BridgeConfig {
            broker: BrokerSettings {
                client_id: m
                    .client_id
                    .clone()
                    .unwrap_or(format!("jointwatch-{}", m.cell)),
                url,
                username: m.username.clone(),
                password,
                ca_file: m.ca_file.as_ref().map(std::path::PathBuf::from),
                client_cert: m
                    .client_cert
                    .as_ref()
                    .zip(m.client_key.as_ref())
                    .map(|(c, k)| (c.into(), k.into())),
                keep_alive: Duration::from_secs(m.keep_alive_s),
            },
            cell: m.cell.clone(),
            robots,
            buffer: m.buffer,
            status_every: Duration::from_millis(m.status_interval_ms),
            domain,
        })
    }
}

/// What the bridge did, reported when it stops.
#[derive(Debug, Clone, Serialize)]
pub struct BridgeSummary {
    /// Events received from the daemon.
    pub received: u64,
    /// Events the broker acknowledged.
    pub delivered: u64,
    /// Events dropped from the full buffer while the broker was away.
    pub dropped: u64,
    /// Events sent again after a lost link.
    pub resent: u64,
    /// Events the daemon published that never reached the bridge (its iceoryx2 queue overflowed).
    pub missed: u64,
    /// Events still buffered at the stop, unacknowledged: lost with the bridge.
    pub unsent_at_stop: u64,
}

/// Per robot: where its event sequence should be, and the events it missed.
struct RobotSide {
    next_event_seq: Option<u64>,
    missed: u64,
}

/// Runs the bridge until SIGINT/SIGTERM. `ready` is called once the broker has accepted the
/// first connection and every subscriber is up.
// Long (135 lines): the MQTT connection, ports, waitset and link thread it sets up must outlive
// the one wait loop that feeds the link; the teardown reads the same link and sides
pub fn run(cfg: &BridgeConfig, ready: impl FnOnce()) -> Result<BridgeSummary, BridgeError> {
    schema::check_topic_level(&cfg.cell).map_err(|why| BridgeError::Setting {
        what: "cell".into(),
        why,
    })?;
    if cfg.robots.is_empty() {
        return Err(BridgeError::Setting {
            what: "robot".into(),
            why: "no robot to bridge".into(),
        });
    }
    let names: Vec<String> = cfg.robots.iter().map(|r| r.as_str().to_string()).collect();
    for n in &names {
        schema::check_topic_level(n).map_err(|why| BridgeError::Setting {
            what: format!("robot {n}"),
            why,
        })?;
    }
    let broker = cfg.broker.url.to_string();
    let options = cfg
        .broker
        .mqtt_options(&schema::presence_topic(&cfg.cell))?;
    // The request queue holds everything the outbox can hand out at once, plus status and
    // presence for every robot: a refused publish is then a bug, not a load.
    let (client, mut conn) = rumqttc::Client::new(options, cfg.buffer + 4 * cfg.robots.len() + 16);
    connection::first_connect(&mut conn, &broker)?;

    let node = cfg
        .domain
        .node::<ipc::Service>(&format!("jointwatch-bridge-mqtt-{}", cfg.cell))?;
    let outputs = cfg
        .robots
        .iter()
        .map(|r| RobotOutputs::open(&node, r, false))
        .collect::<Result<Vec<_>, _>>()?;
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| BridgeError::WaitSet(format!("{e:?}")))?;
    let ws = |e: &dyn std::fmt::Debug| BridgeError::WaitSet(format!("{e:?}"));
    let attached = outputs
        .iter()
        .map(|o| o.attach(&waitset))
        .collect::<Result<Vec<_>, _>>()?;
    let tick = waitset
        .attach_interval(Duration::from_millis(100))
        .map_err(|e| ws(&e))?;

    let link = Arc::new(Mutex::new(Link::new(
        client,
        &cfg.cell,
        &names,
        cfg.buffer,
        cfg.status_every,
    )));
    let stop = Arc::new(AtomicBool::new(false));
    let driver = {
        let (link, stop, broker) = (link.clone(), stop.clone(), broker.clone());
        std::thread::Builder::new()
            .name("mqtt-link".into())
            .spawn(move || connection::drive(conn, link, stop, broker))
            .map_err(|e| BridgeError::Setting {
                what: "thread".into(),
                why: e.to_string(),
            })?
    };
    tracing::info!(
        broker = %broker,
        "connected to broker {broker}: bridging {} of cell {} (buffer {} events)",
        names.join(", "),
        cfg.cell,
        cfg.buffer
    );
    ready();

    let mut sides: Vec<RobotSide> = (0..names.len())
        .map(|_| RobotSide {
            next_event_seq: None,
            missed: 0,
        })
        .collect();
    loop {
        let r = waitset
            .wait_and_process_once(|id| {
                let ticked = id.has_event_from(&tick);
                let mut l = link.lock().unwrap_or_else(|p| p.into_inner());
                let clock = WallClock::now();
                for (i, (o, at)) in outputs.iter().zip(&attached).enumerate() {
                    o.take(&id, at, ticked, monotonic_ns(), |out| match out {
                        Output::Event(e) => {
                            take_event(&mut l, &mut sides[i], i, &cfg.cell, &names, &e, &clock);
                        }
                        Output::Status(s) => l.take_status(i, Some(s), false),
                        Output::Liveness(Liveness::Back) => {
                            tracing::info!("robot {}: the daemon's heartbeat is back", names[i]);
                        }
                        Output::Liveness(Liveness::Silent { .. }) => {
                            tracing::warn!("robot {}: the daemon's heartbeat stopped", names[i]);
                            l.take_status(i, None, true);
                        }
                        Output::Verdict(_) => {}
                    });
                }
                l.publish_pending();
                l.publish_statuses(Instant::now());
                CallbackProgression::Continue
            })
            .map_err(|e| ws(&e))?;
        if r == WaitSetRunResult::TerminationRequest {
            break;
        }
    }

    stop.store(true, Ordering::Relaxed);
    link.lock().unwrap_or_else(|p| p.into_inner()).say_goodbye();
    // The connection thread ends on the DISCONNECT going out, or at its next failure.
    let end = Instant::now() + Duration::from_secs(3);
    while !driver.is_finished() && Instant::now() < end {
        std::thread::sleep(Duration::from_millis(10));
    }
    let l = link.lock().unwrap_or_else(|p| p.into_inner());
    let OutboxCounts {
        received,
        delivered,
        dropped,
        resent,
    } = l.outbox.counts();
    Ok(BridgeSummary {
        received,
        delivered,
        dropped,
        resent,
        missed: sides.iter().map(|s| s.missed).sum(),
        unsent_at_stop: l.outbox.buffered() as u64,
    })
}

/// One event in: a gap in the daemon's sequence (the bridge's iceoryx2 queue overflowed) is
/// noted like a drop, a sequence that starts again is a restarted daemon.
fn take_event(
    l: &mut Link,
    side: &mut RobotSide,
    i: usize,
    cell: &str,
    names: &[String],
    e: &jointwatch_ipc::FaultEvent,
    clock: &WallClock,
) {
    let robot = names[i].as_str();
    if let Some(next) = side.next_event_seq
        && e.event_seq > next
    {
        let n = e.event_seq - next;
        side.missed += n;
        tracing::warn!(
            "robot {robot}: events {next}..{} never reached the bridge",
            e.event_seq - 1
        );
        l.outbox.note_missed(i, next, e.event_seq - 1, n);
    }
    side.next_event_seq = Some(e.event_seq + 1);
    let payload = serde_json::to_vec(&EventMessage::new(cell, robot, e, clock)).unwrap_or_default();
    let dropped = l.outbox.push(i, e.event_seq, payload);
    if let Some(d) = dropped {
        tracing::warn!(
            "buffer full: dropped event #{} of robot {} ({} dropped so far)",
            d.first_event_seq,
            names[d.robot],
            l.outbox.counts().dropped
        );
    }
    tracing::debug!(
        "robot {robot}: event #{} {} taken ({} buffered{})",
        e.event_seq,
        schema::kind_name(e),
        l.outbox.buffered(),
        if l.outbox.is_connected() {
            ""
        } else {
            "; broker away"
        }
    );
}
