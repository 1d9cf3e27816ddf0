//! Recordings as MCAP (<https://mcap.dev>), which Foxglove and the robotics tools open: one
//! file for a cell, each robot's channels under `/<robot>/...`, JSON messages with JSON-schema
//! channels, zstd chunks.
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/<robot>/feed` | `jointwatch.FeedRow` | the feed row itself, lossless: what replay, diagnosis and commissioning read back |
//! | `/<robot>/pose` | `foxglove.PoseInFrame` | the measured tool pose (m, base frame) |
//! | `/<robot>/pose_model` | `foxglove.PoseInFrame` | the tool pose the feed's model gives for the reported joints |
//! | `/<robot>/joints` | `jointwatch.JointState` | the reported joints (UR convention, rad and deg) |
//! | `/<robot>/residual` | `jointwatch.Residual` | measured minus modelled: position (mm), rotation (deg), their norms |
//! | `/<robot>/events` | `foxglove.Log` | the daemon's fault events as text, on the timeline |
//! | `/<robot>/event` | `jointwatch.Event` | each fault event in its one JSON form (`docs/events.md`) |
//! | `/<robot>/status` | `jointwatch.Status` | the daemon's heartbeats |
//!
//! The feed's `# key: value` lines are the metadata record `jointwatch.feed`. [`write`](mod@write) makes
//! files; [`read`] reads a robot's feed back, naming the byte offset where a damaged file
//! stops making sense and keeping what came before it.

pub mod read;
pub mod write;

pub use read::{McapDamage, McapFeed, read_feed};
pub use write::{LogLevel, McapFeedWriter, McapRowSink};

/// The metadata record holding the feed's `# key: value` pairs (as a JSON array of pairs
/// under `pairs`, in order).
pub(crate) const META_NAME: &str = "jointwatch.feed";
/// The schema of the lossless feed channel.
pub(crate) const FEED_SCHEMA: &str = "jointwatch.FeedRow";

/// Whether a path names an MCAP file (by its extension).
pub fn is_mcap(path: &std::path::Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}

/// Why an MCAP recording cannot be written or read.
#[derive(Debug, thiserror::Error)]
pub enum McapFeedError {
    /// The file cannot be opened or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The mcap library refused a write.
    #[error("{path}: MCAP: {why}")]
    Write {
        /// The file.
        path: String,
        /// Its message.
        why: String,
    },
    /// Not an MCAP file at all.
    #[error("{path}: not an MCAP file (no MCAP magic at byte 0)")]
    NotMcap {
        /// The file.
        path: String,
    },
    /// No robot's feed channel in the file.
    #[error("{path}: holds no jointwatch feed channel ({FEED_SCHEMA}); its topics: {topics}")]
    NoFeed {
        /// The file.
        path: String,
        /// The topics it has.
        topics: String,
    },
    /// Several robots, none chosen, or the chosen one absent.
    #[error("{path}: {why}")]
    Robot {
        /// The file.
        path: String,
        /// Which robots it holds and what to give.
        why: String,
    },
}
