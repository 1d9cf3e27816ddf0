//! A labelled feed read whole from its file, with the SHA-256 of the file's bytes (what
//! `train`, `eval` and `commission` record as their data's identity). Bad rows are skipped
//! and reported unless the policy is strict; a feed with no good row or too many bad ones is
//! refused.

use std::path::Path;

use anyhow::{Context, Result};
use jointwatch_feed::{Feed, FeedReader, RowPolicy};

/// A feed and the hash of its file.
pub struct LoadedFeed {
    pub feed: Feed,
    pub sha256: String,
}

/// Reads `path` (of an MCAP recording with several robots, `robot`'s feed) under `rows`.
pub fn load_feed(path: &Path, robot: Option<&str>, rows: RowPolicy) -> Result<LoadedFeed> {
    // Streamed, line by line (an endless or binary file stops at its first over-long line),
    // then hashed in a second streamed pass.
    let reader = FeedReader::open_robot(path, robot)?;
    let feed = Feed::from_reader(reader, rows.bad)?;
    feed.check_usable(&path.display().to_string(), rows.max_bad_share)?;
    let sha256 = jointwatch_detect::model_file::sha256_file_hex(path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    if feed.bad_rows > 0 {
        tracing::warn!(
            "{}: skipped {} bad rows; first: {}",
            path.display(),
            feed.bad_rows,
            feed.bad_row_examples.join("; ")
        );
    }
    Ok(LoadedFeed { feed, sha256 })
}
