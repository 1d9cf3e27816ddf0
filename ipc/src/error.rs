//! The errors of this crate, each naming what failed.

/// Errors of the IPC layer, with the name of what failed.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A name (domain, robot, service, path) is not acceptable.
    #[error("invalid {what} '{value}': {why}")]
    InvalidName {
        /// What kind of name.
        what: &'static str,
        /// The name.
        value: String,
        /// The rule it breaks.
        why: String,
    },
    /// The cell's settings file is unusable.
    #[error("settings {source_name}: {message}")]
    Settings {
        /// The file.
        source_name: String,
        /// What is wrong.
        message: String,
    },
    /// A service that takes one publisher already has it, held by a live process.
    #[error("{what}")]
    Taken {
        /// The service.
        service: String,
        /// Who holds it, and what to do.
        what: String,
    },
    /// The domain's management segment keeps this process out (see [`crate::management`]).
    #[error("cannot join domain '{domain}': {why}")]
    Management {
        /// The domain.
        domain: String,
        /// What is wrong with the segment, and what to do.
        why: String,
    },
    /// The iceoryx2 root (or the directory it is in) is not this user's to trust (see
    /// [`crate::ownership`]).
    #[error("cannot trust the iceoryx2 root: {path} {why}")]
    UntrustedRoot {
        /// The directory.
        path: String,
        /// Who owns it and how it may be written, and what to do.
        why: String,
    },
    /// iceoryx2 refused to create or open something.
    #[error("iceoryx2: cannot {action} {name}: {source:?}")]
    Iceoryx {
        /// What was attempted ("create node", "open service", ...).
        action: &'static str,
        /// Of what.
        name: String,
        /// iceoryx2's error (its variant name is what the message shows).
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
}

impl IpcError {
    /// An iceoryx2 call on the service or node `name` failed: `action` says which (`open
    /// service`, `create listener on`, ...).
    pub fn iceoryx(
        action: &'static str,
        name: &str,
        e: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        IpcError::Iceoryx {
            action,
            name: name.to_string(),
            source: Box::new(e),
        }
    }
}
