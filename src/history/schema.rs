//! The history database's schema, versioned by SQLite's `user_version`: a file is brought up
//! to [`SCHEMA_VERSION`] by the migrations in order, each in its own transaction, and a file
//! from a newer build is refused rather than written wrongly. `docs/history.md` documents the
//! tables.

use rusqlite::Connection;

use crate::HistoryError;

/// The schema this build writes.
pub const SCHEMA_VERSION: i64 = 2;

/// The migrations: entry `k` takes a file from version `k` to `k + 1`.
const MIGRATIONS: [&str; SCHEMA_VERSION as usize] = [
    // 1: one row per robot, joint and interval; every event; what the service did.
    "CREATE TABLE joint_health (
         robot TEXT NOT NULL,
         t_unix_ms INTEGER NOT NULL,
         joint INTEGER NOT NULL,
         offset_deg REAL,
         se_deg REAL,
         samples INTEGER NOT NULL,
         state TEXT NOT NULL
     );
     CREATE INDEX joint_health_by_time ON joint_health (robot, joint, t_unix_ms);
     CREATE TABLE events (
         robot TEXT NOT NULL,
         t_unix_ms INTEGER NOT NULL,
         kind TEXT NOT NULL,
         joint INTEGER NOT NULL,
         offset_deg REAL,
         event_seq INTEGER,
         trigger_seq INTEGER
     );
     CREATE INDEX events_by_time ON events (robot, t_unix_ms);",
    // 2: every commissioning a robot's daemon is configured with, by the baseline's hash.
    "CREATE TABLE commissionings (
         robot TEXT NOT NULL,
         t_unix_ms INTEGER NOT NULL,
         sha256 TEXT NOT NULL,
         path TEXT NOT NULL,
         baseline TEXT NOT NULL
     );
     CREATE INDEX commissionings_by_time ON commissionings (robot, t_unix_ms);",
];

/// Opens (or creates) the database at `path` in WAL mode and brings its schema up to date.
pub fn open(path: &std::path::Path) -> Result<Connection, HistoryError> {
    open_at(path, SCHEMA_VERSION)
}

/// [`open`], bringing the schema up to `target` only (a test makes an older file with it).
pub(crate) fn open_at(path: &std::path::Path, target: i64) -> Result<Connection, HistoryError> {
    let db = |e: rusqlite::Error| HistoryError::Db {
        path: path.display().to_string(),
        source: e,
    };
    let mut c = Connection::open(path).map_err(db)?;
    c.pragma_update(None, "journal_mode", "WAL").map_err(db)?;
    // Each batch is one transaction, synced with the WAL: a kill loses at most the batch.
    c.pragma_update(None, "synchronous", "NORMAL").map_err(db)?;
    c.busy_timeout(std::time::Duration::from_secs(5))
        .map_err(db)?;
    let version: i64 = c
        .query_row("PRAGMA user_version", [], |r| r.get(0))
        .map_err(db)?;
    if version > SCHEMA_VERSION {
        return Err(HistoryError::NewerSchema {
            path: path.display().to_string(),
            version,
        });
    }
    let upto = MIGRATIONS.iter().enumerate().take(target as usize);
    for (k, sql) in upto.skip(version.max(0) as usize) {
        let tx = c.transaction().map_err(db)?;
        tx.execute_batch(sql).map_err(db)?;
        tx.pragma_update(None, "user_version", k as i64 + 1)
            .map_err(db)?;
        tx.commit().map_err(db)?;
    }
    Ok(c)
}
