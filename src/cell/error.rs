//! Why a cell's process could not be started, was not ready, or said nothing readable.

/// What went wrong with a cell's process or its services.
#[derive(Debug, thiserror::Error)]
pub enum CellError {
    #[error(transparent)]
    Ipc(#[from] jointwatch_ipc::IpcError),
    /// A child process could not be started or misbehaved.
    #[error("{what}: {detail}")]
    Child { what: String, detail: String },
    /// A port count did not reach what readiness needs in time.
    #[error("{what} of robot {robot} did not come up within {seconds} s")]
    NotReady {
        what: String,
        robot: String,
        seconds: u64,
    },
}

impl CellError {
    /// A child's failure, `what` naming the child.
    pub fn child(what: &str, detail: impl ToString) -> Self {
        CellError::Child {
            what: what.into(),
            detail: detail.to_string(),
        }
    }
}
