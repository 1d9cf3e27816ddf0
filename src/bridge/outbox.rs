//! The bridge's outbox: every fault event received from the daemon waits here, in arrival order,
//! until the broker has acknowledged it (QoS 1 PUBACK), across disconnections.
//!
//! It holds at most `capacity` events. When a new one arrives and it is full, the oldest is
//! dropped: the newest events are the ones a plant needs after an outage. Each robot's dropped
//! events are gathered into one [`DropNote`] (their first and last event sequence numbers and
//! their count), sent ahead of the robot's buffered events when the broker is back, so that a
//! consumer sees the gap explained where it sees the gap.
//!
//! The outbox knows nothing of the network: the connection tells it when it is connected, when a
//! publish left with which packet id, when one was acknowledged and when the link dropped; it
//! hands out what to publish through a callback. On a dropped link everything unacknowledged is
//! sent again in order on the next connection (at least once: a consumer tells a repeat by its
//! `event_seq`). Nothing leaves the outbox uncounted: delivered, dropped, or still buffered.

use std::collections::{HashMap, VecDeque};

/// Events of one robot the outbox dropped while full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct DropNote {
    /// The robot's index in the bridge's robot list.
    pub robot: usize,
    /// The first dropped event's sequence number.
    pub first_event_seq: u64,
    /// The last dropped event's sequence number.
    pub last_event_seq: u64,
    /// How many were dropped.
    pub count: u64,
}

impl DropNote {
    fn merge(&mut self, other: DropNote) {
        self.first_event_seq = self.first_event_seq.min(other.first_event_seq);
        self.last_event_seq = self.last_event_seq.max(other.last_event_seq);
        self.count += other.count;
    }
}

/// What the outbox asks to be published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Outgoing<'a> {
    /// A buffered event: its robot and its encoded payload.
    Event {
        /// The robot's index.
        robot: usize,
        /// The event's sequence number.
        event_seq: u64,
        /// The JSON payload.
        payload: &'a [u8],
    },
    /// A note of dropped events.
    Dropped(DropNote),
}

#[derive(Debug)]
struct Entry {
    id: u64,
    robot: usize,
    event_seq: u64,
    payload: Vec<u8>,
    handed: bool,
    /// Handed out on an earlier link: a further hand-out is a resend.
    sent_before: bool,
}

/// What a publish handed to the client was, matched to its packet id when it leaves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Handed {
    Event(u64),
    Note(DropNote),
    /// Something published outside the outbox (status, presence): acknowledged, not tracked.
    Other,
}

/// Counts over the bridge's life.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct OutboxCounts {
    /// Events taken in.
    pub received: u64,
    /// Events the broker acknowledged.
    pub delivered: u64,
    /// Events dropped because the outbox was full.
    pub dropped: u64,
    /// Events sent again after a dropped link.
    pub resent: u64,
}

/// The bounded, acknowledged, ordered event buffer.
#[derive(Debug)]
pub(crate) struct Outbox {
    capacity: usize,
    entries: VecDeque<Entry>,
    notes: Vec<Option<DropNote>>,
    handed: VecDeque<Handed>,
    flying: HashMap<u16, Handed>,
    connected: bool,
    next_id: u64,
    counts: OutboxCounts,
}

impl Outbox {
    /// An empty outbox for `robots` robots holding at most `capacity` (at least 1) events.
    pub fn new(capacity: usize, robots: usize) -> Self {
        Outbox {
            capacity: capacity.max(1),
            entries: VecDeque::with_capacity(capacity.clamp(1, 4096)),
            notes: vec![None; robots],
            handed: VecDeque::new(),
            flying: HashMap::new(),
            connected: false,
            next_id: 0,
            counts: OutboxCounts::default(),
        }
    }

    /// Takes in an event; returns the event dropped to make room, if one was.
    pub fn push(&mut self, robot: usize, event_seq: u64, payload: Vec<u8>) -> Option<DropNote> {
        self.counts.received += 1;
        let mut dropped = None;
        if self.entries.len() >= self.capacity
            && let Some(old) = self.entries.pop_front()
        {
            let note = DropNote {
                robot: old.robot,
                first_event_seq: old.event_seq,
                last_event_seq: old.event_seq,
                count: 1,
            };
            self.counts.dropped += 1;
            self.add_note(note);
            dropped = Some(note);
        }
        self.entries.push_back(Entry {
            id: self.next_id,
            robot,
            event_seq,
            payload,
            handed: false,
            sent_before: false,
        });
        self.next_id += 1;
        dropped
    }

    /// Notes events of `robot` that never reached the outbox (the bridge's queue from the daemon
    /// overflowed), so that the consumer is told of them like of dropped ones.
    pub(crate) fn note_missed(
        &mut self,
        robot: usize,
        first_event_seq: u64,
        last_event_seq: u64,
        count: u64,
    ) {
        self.add_note(DropNote {
            robot,
            first_event_seq,
            last_event_seq,
            count,
        });
    }

    fn add_note(&mut self, note: DropNote) {
        match &mut self.notes[note.robot] {
            Some(n) => n.merge(note),
            slot => *slot = Some(note),
        }
    }

    /// Whether the link is up (between [`Outbox::connected`] and [`Outbox::disconnected`]).
    pub(crate) fn is_connected(&self) -> bool {
        self.connected
    }

    /// The link is up: [`Outbox::pump`] may hand out publishes.
    pub fn connected(&mut self) {
        self.connected = true;
    }

    /// The link dropped: whatever was handed out and not acknowledged is to be sent again, in
    /// order, on the next connection.
    pub(crate) fn disconnected(&mut self) {
        self.connected = false;
        let lost: Vec<Handed> = self
            .handed
            .drain(..)
            .chain(self.flying.drain().map(|(_, h)| h))
            .collect();
        for h in lost {
            if let Handed::Note(n) = h {
                self.add_note(n);
            }
        }
        for e in &mut self.entries {
            e.handed = false;
        }
    }

    /// Hands out, in order, every note and event not yet handed out while connected: `send`
    /// publishes one and says whether the client took it (a full request queue stops the pump
    /// until the next call).
    pub(crate) fn pump(&mut self, mut send: impl FnMut(Outgoing<'_>) -> bool) {
        if !self.connected {
            return;
        }
        for slot in &mut self.notes {
            if let Some(n) = *slot {
                if !send(Outgoing::Dropped(n)) {
                    return;
                }
                self.handed.push_back(Handed::Note(n));
                *slot = None;
            }
        }
        for e in self.entries.iter_mut().filter(|e| !e.handed) {
            let out = Outgoing::Event {
                robot: e.robot,
                event_seq: e.event_seq,
                payload: &e.payload,
            };
            if !send(out) {
                return;
            }
            e.handed = true;
            if e.sent_before {
                self.counts.resent += 1;
            }
            e.sent_before = true;
            self.handed.push_back(Handed::Event(e.id));
        }
    }

    /// Records a publish made outside the outbox (status, presence), so that packet ids keep
    /// matching what was handed out.
    pub(crate) fn handed_other(&mut self) {
        self.handed.push_back(Handed::Other);
    }

    /// The client sent the next handed-out publish with packet id `pkid`.
    pub fn sent(&mut self, pkid: u16) {
        if let Some(h) = self.handed.pop_front() {
            self.flying.insert(pkid, h);
        }
    }

    /// The broker acknowledged packet `pkid`.
    pub fn acknowledged(&mut self, pkid: u16) {
        match self.flying.remove(&pkid) {
            Some(Handed::Event(id)) => {
                if let Some(i) = self.entries.iter().position(|e| e.id == id) {
                    self.entries.remove(i);
                    self.counts.delivered += 1;
                }
            }
            Some(Handed::Note(_)) | Some(Handed::Other) | None => {}
        }
    }

    /// Events buffered (not yet acknowledged).
    pub fn buffered(&self) -> usize {
        self.entries.len()
    }

    /// The counts so far.
    pub fn counts(&self) -> OutboxCounts {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A broker stand-in: takes what the pump hands out, with packet ids in order.
    #[derive(Default)]
    struct Link {
        next_pkid: u16,
        wire: Vec<(u16, String)>,
        taken: usize,
        limit: usize,
    }

    impl Link {
        fn pump(&mut self, o: &mut Outbox) {
            let mut sent = Vec::new();
            o.pump(|out| {
                if self.limit > 0 && self.taken >= self.limit {
                    return false;
                }
                self.taken += 1;
                sent.push(match out {
                    Outgoing::Event {
                        robot, event_seq, ..
                    } => format!("e{robot}:{event_seq}"),
                    Outgoing::Dropped(n) => format!(
                        "d{}:{}-{}x{}",
                        n.robot, n.first_event_seq, n.last_event_seq, n.count
                    ),
                });
                true
            });
            for s in sent {
                self.next_pkid = self.next_pkid % 100 + 1;
                o.sent(self.next_pkid);
                self.wire.push((self.next_pkid, s));
            }
        }
        fn ack_all(&mut self, o: &mut Outbox) {
            for (p, _) in self.wire.drain(..) {
                o.acknowledged(p);
            }
        }
    }

    #[test]
    fn events_wait_for_the_link_and_leave_in_order() {
        let mut o = Outbox::new(8, 2);
        o.push(0, 0, b"a".to_vec());
        o.push(1, 0, b"b".to_vec());
        let mut l = Link::default();
        l.pump(&mut o);
        assert!(l.wire.is_empty(), "nothing leaves before the link is up");
        o.connected();
        l.pump(&mut o);
        let names: Vec<_> = l.wire.iter().map(|w| w.1.clone()).collect();
        assert_eq!(names, ["e0:0", "e1:0"]);
        l.ack_all(&mut o);
        assert_eq!(o.buffered(), 0);
        assert_eq!(o.counts().delivered, 2);
    }

    #[test]
    fn a_full_outbox_drops_the_oldest_and_notes_them_ahead_of_the_rest() {
        let mut o = Outbox::new(3, 2);
        for s in 0..5 {
            o.push(0, s, vec![]);
        }
        o.push(1, 7, vec![]);
        // Robot 0's events 0 and 1 went for room, then 2 for robot 1's.
        assert_eq!(o.counts().dropped, 3);
        let mut l = Link::default();
        o.connected();
        l.pump(&mut o);
        let names: Vec<_> = l.wire.iter().map(|w| w.1.clone()).collect();
        assert_eq!(names, ["d0:0-2x3", "e0:3", "e0:4", "e1:7"]);
    }

    #[test]
    fn a_dropped_link_sends_the_unacknowledged_again_in_order() {
        let mut o = Outbox::new(16, 1);
        for s in 0..4 {
            o.push(0, s, vec![]);
        }
        o.connected();
        let mut l = Link::default();
        l.pump(&mut o);
        // Only the first is acknowledged before the link drops.
        let first = l.wire[0].0;
        o.acknowledged(first);
        o.disconnected();
        o.push(0, 4, vec![]);
        o.connected();
        l.wire.clear();
        l.pump(&mut o);
        let names: Vec<_> = l.wire.iter().map(|w| w.1.clone()).collect();
        assert_eq!(names, ["e0:1", "e0:2", "e0:3", "e0:4"]);
        assert_eq!(o.counts().resent, 3);
        l.ack_all(&mut o);
        assert_eq!(o.counts().delivered, 5);
        assert_eq!(o.buffered(), 0);
    }

    #[test]
    fn a_note_lost_with_the_link_is_merged_and_sent_again() {
        let mut o = Outbox::new(1, 1);
        o.push(0, 0, vec![]);
        o.push(0, 1, vec![]);
        o.connected();
        let mut l = Link::default();
        l.pump(&mut o);
        o.disconnected();
        o.push(0, 2, vec![]);
        o.connected();
        l.wire.clear();
        l.pump(&mut o);
        let names: Vec<_> = l.wire.iter().map(|w| w.1.clone()).collect();
        assert_eq!(names, ["d0:0-1x2", "e0:2"]);
    }

    #[test]
    fn other_publishes_keep_packet_ids_matched() {
        let mut o = Outbox::new(4, 1);
        o.connected();
        o.handed_other();
        o.sent(1);
        o.push(0, 9, vec![]);
        let mut l = Link {
            next_pkid: 1,
            ..Link::default()
        };
        l.pump(&mut o);
        assert_eq!(l.wire[0].0, 2);
        o.acknowledged(1);
        assert_eq!(o.buffered(), 1, "the status ack is not the event's");
        o.acknowledged(2);
        assert_eq!(o.buffered(), 0);
    }

    proptest! {
        /// Any run of pushes, link drops, partial acknowledgements and a full request queue:
        /// every event is delivered, dropped or still buffered, and each robot's events are
        /// acknowledged in event order, never one twice.
        #[test]
        fn nothing_is_lost_uncounted_and_order_holds(
            ops in proptest::collection::vec(0u8..6, 1..200),
            capacity in 1usize..12,
        ) {
            let mut o = Outbox::new(capacity, 2);
            let mut l = Link { limit: 0, ..Link::default() };
            let mut seqs = [0u64; 2];
            let mut seen: Vec<Vec<u64>> = vec![vec![], vec![]];
            let mut delivered_names = Vec::new();
            for op in ops {
                match op {
                    0 | 1 => {
                        let r = op as usize;
                        o.push(r, seqs[r], vec![]);
                        seqs[r] += 1;
                    }
                    2 => { if !o.is_connected() { o.connected(); } l.pump(&mut o); }
                    3 => {
                        // Acknowledge the oldest half of what is on the wire.
                        let n = l.wire.len().div_ceil(2);
                        for (p, name) in l.wire.drain(..n) {
                            o.acknowledged(p);
                            delivered_names.push(name);
                        }
                    }
                    4 => { o.disconnected(); l.wire.clear(); }
                    _ => { l.limit = l.taken + 1; l.pump(&mut o); l.limit = 0; }
                }
            }
            let c = o.counts();
            prop_assert_eq!(c.received, seqs[0] + seqs[1]);
            prop_assert_eq!(c.received, c.delivered + c.dropped + o.buffered() as u64);
            for name in delivered_names {
                if let Some(rest) = name.strip_prefix('e') {
                    let (r, s) = rest.split_once(':').unwrap();
                    seen[r.parse::<usize>().unwrap()].push(s.parse().unwrap());
                }
            }
            for s in &seen {
                prop_assert!(s.windows(2).all(|w| w[0] < w[1]), "acknowledged out of order: {:?}", s);
            }
        }
    }
}
