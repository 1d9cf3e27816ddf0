//! The Zenoh link between cell PCs (cargo feature `zenoh`, `jointwatch bridge zenoh`): iceoryx2
//! 0.10's link tunnel over a Zenoh session carries this domain's `jointwatch/<robot>/*` services
//! to the tunnels on other hosts and mirrors theirs here. A producer on one PC feeds a daemon on
//! another; a line controller subscribes to a daemon across the plant network as it would on its
//! own PC, with the same `jointwatch-ipc` calls.
//!
//! What crosses, and how, is iceoryx2's (crates `iceoryx2-link`, `iceoryx2-link-tunnel` and the
//! Zenoh carrier): every publish-subscribe and event service the allow list admits, both ways,
//! sample by sample over Zenoh's reliable channel; a service's types and QoS travel with it, so a
//! mirror is created exactly as its original. What this module owns is the process around it:
//!
//! - `session`: the Zenoh configuration, from a file and the flags (listen, connect, scouting).
//! - `run`: the tunnel itself: the link, a WaitSet that wakes on the carried services'
//!   publications and on what the carrier delivers, discovery every 100 ms, the report of what
//!   is bridged and which peers are connected, a clean stop on SIGINT/SIGTERM.
//!
//! Without the crate's `zenoh` feature it is empty, so that a workspace build compiles no Zenoh.

#![cfg(feature = "zenoh")]

pub mod run;
pub mod session;

/// Why the tunnel cannot start or run.
#[derive(Debug, thiserror::Error)]
pub enum TunnelError {
    /// The Zenoh configuration or session cannot be used.
    #[error("zenoh: {what}: {why}")]
    Zenoh {
        /// The file, flag or step.
        what: String,
        /// What failed.
        why: String,
    },
    /// iceoryx2 set-up failed.
    #[error(transparent)]
    Ipc(#[from] jointwatch_ipc::IpcError),
    /// The iceoryx2 link failed to set up.
    #[error("iceoryx2 link: {0}")]
    Link(String),
    /// The WaitSet or the wake-up thread failed.
    #[error("waitset: {0}")]
    WaitSet(String),
}
