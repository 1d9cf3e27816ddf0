//! The MQTT link: what is published (events from the `Outbox`, status at most once per
//! interval per robot, the bridge's presence) and the thread that drives rumqttc's connection.
//!
//! [`Link`] sits behind a mutex shared by the bridge's two threads, never with another process:
//! the iceoryx2 side takes events and status in and publishes while the link is up; the
//! connection thread reports what rumqttc sent and what the broker acknowledged, and on every
//! connection publishes `online`, the latest status and everything the outbox still holds,
//! in order. rumqttc runs with a clean session, so it forgets a lost link's unacknowledged
//! publishes (they are drained here too); the outbox alone decides what is sent again.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use jointwatch_ipc::Status;
use rumqttc::{
    Client, ConnectReturnCode, Connection, ConnectionError, Event, Outgoing as MqttOut, Packet, QoS,
};

use super::BridgeError;
use super::outbox::{Outbox, Outgoing};
use super::schema::{self, DroppedMessage, StatusMessage, WallClock};

/// The shortest and longest wait before a reconnection attempt.
pub(crate) const BACKOFF_MIN: Duration = Duration::from_millis(100);
/// See [`BACKOFF_MIN`].
pub(crate) const BACKOFF_MAX: Duration = Duration::from_secs(5);

#[derive(Debug, Clone, Copy, Default)]
struct StatusSlot {
    latest: Option<Status>,
    silent: bool,
    dirty: bool,
    last_published: Option<Instant>,
}

/// The publishing side of the bridge.
pub struct Link {
    /// The event buffer.
    pub(crate) outbox: Outbox,
    client: Client,
    cell: String,
    robots: Vec<String>,
    event_topics: Vec<String>,
    status_topics: Vec<String>,
    presence_topic: String,
    statuses: Vec<StatusSlot>,
    status_every: Duration,
    /// Publishes the client's request queue refused (it holds more than the outbox can).
    pub refused: u64,
}

impl Link {
    /// A link for `robots` of `cell`, publishing through `client`.
    pub fn new(
        client: Client,
        cell: &str,
        robots: &[String],
        buffer: usize,
        status_every: Duration,
    ) -> Self {
        Link {
            outbox: Outbox::new(buffer, robots.len()),
            client,
            cell: cell.into(),
            robots: robots.to_vec(),
            event_topics: robots
                .iter()
                .map(|r| schema::event_topic(cell, r))
                .collect(),
            status_topics: robots
                .iter()
                .map(|r| schema::status_topic(cell, r))
                .collect(),
            presence_topic: schema::presence_topic(cell),
            statuses: vec![StatusSlot::default(); robots.len()],
            status_every,
            refused: 0,
        }
    }

    /// Hands the outbox's pending notes and events to the client, in order.
    pub(crate) fn publish_pending(&mut self) {
        let Link {
            outbox,
            client,
            cell,
            robots,
            event_topics,
            refused,
            ..
        } = self;
        outbox.pump(|out| {
            let (robot, payload) = match out {
                Outgoing::Event { robot, payload, .. } => (robot, payload.to_vec()),
                Outgoing::Dropped(n) => {
                    let m = DroppedMessage {
                        schema: schema::SCHEMA.into(),
                        cell: cell.clone(),
                        robot: robots[n.robot].clone(),
                        kind: schema::DROPPED_KIND.into(),
                        first_event_seq: n.first_event_seq,
                        last_event_seq: n.last_event_seq,
                        count: n.count,
                    };
                    (n.robot, serde_json::to_vec(&m).unwrap_or_default())
                }
            };
            let ok = client
                .try_publish(&event_topics[robot], QoS::AtLeastOnce, false, payload)
                .is_ok();
            *refused += u64::from(!ok);
            ok
        });
    }

    fn publish_other(&mut self, topic: String, payload: Vec<u8>, retain: bool) -> bool {
        let ok = self
            .client
            .try_publish(topic, QoS::AtLeastOnce, retain, payload)
            .is_ok();
        if ok {
            self.outbox.handed_other();
        } else {
            self.refused += 1;
        }
        ok
    }

    /// Takes robot `i`'s latest heartbeat (`silent`: the daemon's heartbeat has stopped).
    pub(crate) fn take_status(&mut self, i: usize, s: Option<Status>, silent: bool) {
        let slot = &mut self.statuses[i];
        if s.is_some() {
            slot.latest = s;
        }
        slot.dirty |= s.is_some() || slot.silent != silent;
        slot.silent = silent;
    }

    /// Publishes each robot's latest status if it changed and its interval has passed.
    pub(crate) fn publish_statuses(&mut self, now: Instant) {
        if !self.outbox.is_connected() {
            return;
        }
        let clock = WallClock::now();
        let counts = self.outbox.counts();
        let bridge = (self.outbox.buffered() as u64, counts.dropped);
        for i in 0..self.statuses.len() {
            let slot = self.statuses[i];
            let due = slot
                .last_published
                .is_none_or(|t| now.duration_since(t) >= self.status_every);
            let Some(s) = slot.latest.filter(|_| slot.dirty && due) else {
                continue;
            };
            let m =
                StatusMessage::new(&self.cell, &self.robots[i], &s, slot.silent, &clock, bridge);
            let payload = serde_json::to_vec(&m).unwrap_or_default();
            if self.publish_other(self.status_topics[i].clone(), payload, true) {
                self.statuses[i].dirty = false;
                self.statuses[i].last_published = Some(now);
            }
        }
    }

    /// The link is up: presence, then every robot's latest status and the buffered events.
    fn on_connected(&mut self) {
        self.outbox.connected();
        self.publish_other(
            self.presence_topic.clone(),
            schema::ONLINE.as_bytes().to_vec(),
            true,
        );
        for s in &mut self.statuses {
            s.dirty |= s.latest.is_some();
            s.last_published = None;
        }
        self.publish_statuses(Instant::now());
        self.publish_pending();
    }

    /// A clean stop: `offline` (retained) and a DISCONNECT, so the broker does not send the
    /// last will for a bridge that said goodbye.
    pub(crate) fn say_goodbye(&mut self) {
        if self.outbox.is_connected() {
            self.publish_other(
                self.presence_topic.clone(),
                schema::OFFLINE.as_bytes().to_vec(),
                true,
            );
        }
        let _ = self.client.try_disconnect();
    }
}

/// What a connection failure means, in words for the log and the exit message.
pub fn describe(e: &ConnectionError) -> String {
    match e {
        ConnectionError::ConnectionRefused(
            ConnectReturnCode::BadUserNamePassword | ConnectReturnCode::NotAuthorized,
        ) => "the broker refused the login: bad user name or password, or not authorised".into(),
        ConnectionError::ConnectionRefused(ConnectReturnCode::BadClientId) => {
            "the broker refused the client id".into()
        }
        ConnectionError::ConnectionRefused(c) => {
            format!("the broker refused the connection: {c:?}")
        }
        ConnectionError::Io(io) => format!("cannot reach it: {io}"),
        ConnectionError::NetworkTimeout => "no answer to the connection attempt".into(),
        ConnectionError::Tls(t) => tls_words(&t.to_string()),
        other => other.to_string(),
    }
}

/// A TLS failure, with what to do where the cause is a common set-up mistake.
fn tls_words(t: &str) -> String {
    if t.contains("CaUsedAsEndEntity") {
        format!(
            "TLS: {t}: the broker presents a CA certificate (CA:TRUE, as `openssl req -x509` \
             makes by default) as its own, which rustls refuses; make a CA, sign the broker a \
             certificate with CA:FALSE and its name or address, and give the CA as --ca-file \
             (docs/mqtt.md, \"A broker's certificate\")"
        )
    } else {
        format!("TLS: {t}")
    }
}

/// Waits for the first connection's CONNACK; any failure is the start-up error.
pub(crate) fn first_connect(conn: &mut Connection, broker: &str) -> Result<(), BridgeError> {
    let fail = |why: String| BridgeError::Connect {
        broker: broker.into(),
        why,
    };
    loop {
        match conn.recv() {
            Ok(Ok(Event::Incoming(Packet::ConnAck(_)))) => return Ok(()),
            Ok(Ok(_)) => {}
            Ok(Err(e)) => return Err(fail(describe(&e))),
            Err(_) => return Err(fail("the client closed".into())),
        }
    }
}

fn lock(link: &Mutex<Link>) -> MutexGuard<'_, Link> {
    link.lock().unwrap_or_else(|p| p.into_inner())
}

/// The connection thread: drives `conn` (already connected once) until the client
/// disconnects or closes, reconnecting with a doubling back-off while `stop` is unset.
pub fn drive(mut conn: Connection, link: Arc<Mutex<Link>>, stop: Arc<AtomicBool>, broker: String) {
    lock(&link).on_connected();
    let mut backoff = BACKOFF_MIN;
    let mut down_since: Option<Instant> = None;
    let mut attempts = 0u64;
    loop {
        match conn.recv() {
            Ok(Ok(Event::Incoming(Packet::ConnAck(_)))) => {
                let mut l = lock(&link);
                l.on_connected();
                tracing::info!(
                    broker = %broker,
                    "broker {broker} back after {:.1} s: sending {} buffered events",
                    down_since.map_or(0.0, |t| t.elapsed().as_secs_f64()),
                    l.outbox.buffered()
                );
                backoff = BACKOFF_MIN;
                down_since = None;
                attempts = 0;
            }
            Ok(Ok(Event::Outgoing(MqttOut::Publish(pkid)))) => lock(&link).outbox.sent(pkid),
            Ok(Ok(Event::Incoming(Packet::PubAck(a)))) => lock(&link).outbox.acknowledged(a.pkid),
            Ok(Ok(Event::Outgoing(MqttOut::Disconnect))) => {
                lock(&link).outbox.disconnected();
                if stop.load(Ordering::Relaxed) {
                    return;
                }
            }
            Ok(Ok(_)) => {}
            Ok(Err(e)) => {
                {
                    let mut l = lock(&link);
                    l.outbox.disconnected();
                    // Requests the client queued after rumqttc's own clean-up: the outbox
                    // sends them again, so rumqttc must not.
                    conn.eventloop.clean();
                    if stop.load(Ordering::Relaxed) {
                        return;
                    }
                    // Every attempt while the back-off grows, then one a minute.
                    attempts += 1;
                    if backoff < BACKOFF_MAX || attempts % 12 == 0 {
                        tracing::warn!(
                            broker = %broker,
                            "broker {broker}: {}; reconnecting in {} ms (attempt {attempts}; {} events buffered, {} dropped so far)",
                            describe(&e),
                            backoff.as_millis(),
                            l.outbox.buffered(),
                            l.outbox.counts().dropped
                        );
                    }
                }
                down_since.get_or_insert_with(Instant::now);
                let until = Instant::now() + backoff;
                while Instant::now() < until && !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(20).min(backoff));
                }
                backoff = (backoff * 2).min(BACKOFF_MAX);
            }
            Err(_) => return,
        }
    }
}
