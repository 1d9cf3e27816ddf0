//! Bridges beyond the cell PC: the daemon's fault events and status, read from iceoryx2, out to
//! the plant's MQTT broker (`jointwatch bridge mqtt`).
//!
//! The bridge is a process of its own: the daemon publishes with safe overflow and never waits
//! for it, and a broker that is slow or away costs the daemon nothing.
//!
//! - [`schema`]: the topics and JSON payloads (versioned), for consumers.
//! - [`broker`]: the broker URL, credentials and TLS, as rumqttc options.
//! - `outbox`: the bounded, acknowledged, ordered event buffer that rides out broker outages.
//! - [`connection`]: the thread that drives the MQTT link, reconnects with back-off, and tells
//!   the outbox what the broker acknowledged.
//! - [`run`]: the bridge itself: one subscriber per robot's fault and status service, a WaitSet,
//!   status at most once a second per robot, a clean stop on SIGINT/SIGTERM.

pub mod broker;
pub mod connection;
pub(crate) mod outbox;
pub mod run;
pub mod schema;

/// Why the bridge cannot start or run.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The broker URL cannot be used.
    #[error("broker URL '{url}': {why}")]
    BadUrl {
        /// The URL as given.
        url: String,
        /// What is wrong with it.
        why: String,
    },
    /// TLS set-up failed (a CA or certificate file).
    #[error("broker {broker}: TLS: {why}")]
    Tls {
        broker: String,
        /// What failed.
        why: String,
    },
    /// The first connection failed (unreachable, refused, bad credentials).
    #[error("broker {broker}: {why}")]
    Connect {
        broker: String,
        /// What failed.
        why: String,
    },
    /// A setting cannot be used.
    #[error("{what}: {why}")]
    Setting {
        /// The setting.
        what: String,
        /// What is wrong.
        why: String,
    },
    /// iceoryx2 set-up failed.
    #[error(transparent)]
    Ipc(#[from] jointwatch_ipc::IpcError),
    /// The WaitSet failed.
    #[error("waitset: {0}")]
    WaitSet(String),
}
