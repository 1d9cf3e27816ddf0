//! A robot's session service in the daemon: a producer's end of session in, the answer out.
//! An end is taken only after every sample queued before it is processed (the caller drains
//! first), and a repeated end with no sample since (a producer that sent it again while it
//! waited) is answered again, never counted twice.

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::{IpcError, RobotName, SessionControl, SessionKind, services};

/// The session service's ports of one robot.
pub(crate) struct SessionPorts {
    subscriber: Subscriber<ipc::Service, SessionControl, ()>,
    publisher: Publisher<ipc::Service, SessionControl, ()>,
    notifier: Notifier<ipc::Service>,
    robot_id: u32,
    /// The last session's count and what it lost, until the next sample arrives.
    answered: Option<(u64, u64)>,
}

/// What to do with a producer's end of session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum End {
    /// A new end: the session sent this many samples.
    New(u64),
    /// The end just answered, sent again: answered again.
    Repeated,
}

impl SessionPorts {
    pub(super) fn open(node: &Node<ipc::Service>, name: &RobotName) -> Result<Self, IpcError> {
        let ch = services::session(node, name)?;
        Ok(SessionPorts {
            subscriber: ch.subscriber()?,
            publisher: ch.shared_publisher()?,
            notifier: ch.notifier()?,
            robot_id: name.id(),
            answered: None,
        })
    }

    /// A sample arrived: a later end belongs to a new session.
    #[inline]
    pub(super) fn sample_arrived(&mut self) {
        self.answered = None;
    }

    /// The producer's end of session waiting, if one is (the daemon's own answers and other
    /// robots' messages are passed over).
    pub(super) fn take_end(&mut self) -> Option<End> {
        let mut end = None;
        while let Ok(Some(m)) = self.subscriber.receive() {
            if m.kind() == Some(SessionKind::End) && m.robot_id == self.robot_id {
                end = Some(match self.answered {
                    Some((count, _)) if count == m.count => End::Repeated,
                    _ => End::New(m.count),
                });
            }
        }
        end
    }

    /// Answers an end: the session of `count` samples is closed, `lost` of them never came.
    pub(super) fn answer(&mut self, count: u64, lost: u64) {
        self.answered = Some((count, lost));
        self.send_answer();
    }

    /// Answers the last end again.
    pub(super) fn answer_again(&mut self) {
        self.send_answer();
    }

    fn send_answer(&mut self) {
        let Some((count, lost)) = self.answered else {
            return;
        };
        let answer = SessionControl {
            robot_id: self.robot_id,
            kind: SessionKind::Ended as u32,
            count,
            lost,
            time_ns: monotonic_ns(),
        };
        let sent = self
            .publisher
            .loan_uninit()
            .map(|l| l.write_payload(answer).send());
        if !matches!(sent, Ok(Ok(_))) || self.notifier.notify().is_err() {
            tracing::warn!(
                "cannot answer the producer's end of session (it counts it unconfirmed)"
            );
        }
    }
}
