//! The writes, batched: rows wait in memory and go to the database in one transaction a
//! second (a killed service loses at most that batch). A write that fails (a full disk, a
//! locked file) is logged once per failing stretch, its rows are kept for the next try, and
//! the service goes on; past [`MAX_PENDING`] rows the oldest are dropped, and counted. Rows
//! older than the retention are deleted at start and every hour.

use std::collections::VecDeque;

use rusqlite::{Connection, params};

/// Rows held while the database cannot be written (a few hours of 10 robots a minute).
pub const MAX_PENDING: usize = 100_000;
/// How often old rows are deleted, ms.
const PRUNE_EVERY_MS: i64 = 3_600_000;

/// One row to write.
#[derive(Debug, Clone, PartialEq)]
pub enum Row {
    /// A joint's estimate over an interval.
    Joint {
        robot: String,
        t_unix_ms: i64,
        joint: u32,
        offset_deg: Option<f64>,
        se_deg: Option<f64>,
        samples: u64,
        state: &'static str,
    },
    /// An event (the daemon's, or the service's own: `daemon_silent`, `daemon_back`).
    Event {
        robot: String,
        t_unix_ms: i64,
        kind: String,
        joint: u32,
        offset_deg: Option<f64>,
        event_seq: Option<u64>,
        trigger_seq: Option<u64>,
    },
    /// A robot's baseline, first seen or changed.
    Commissioning {
        robot: String,
        t_unix_ms: i64,
        sha256: String,
        path: String,
        baseline: String,
    },
}

/// What the store did.
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct StoreCounts {
    /// Joint rows written.
    pub joint_rows: u64,
    /// Event rows written.
    pub event_rows: u64,
    /// Commissionings written.
    pub commissionings: u64,
    /// Batches that could not be written (and were tried again).
    pub failed_writes: u64,
    /// Rows dropped because too many waited.
    pub dropped_rows: u64,
    /// Rows deleted as older than the retention.
    pub pruned_rows: u64,
}

/// The database and the rows waiting for it.
pub struct Store {
    db: Connection,
    pending: VecDeque<Row>,
    keep_ms: i64,
    last_prune_ms: Option<i64>,
    failing: bool,
    counts: StoreCounts,
}

impl Store {
    pub fn new(db: Connection, keep_days: f64) -> Self {
        Store {
            db,
            pending: VecDeque::new(),
            keep_ms: (keep_days * 86_400_000.0) as i64,
            last_prune_ms: None,
            failing: false,
            counts: StoreCounts::default(),
        }
    }

    /// Queues a row for the next flush.
    pub fn push(&mut self, row: Row) {
        if self.pending.len() >= MAX_PENDING {
            self.pending.pop_front();
            self.counts.dropped_rows += 1;
        }
        self.pending.push_back(row);
    }

    /// What the store did so far.
    pub fn counts(&self) -> StoreCounts {
        self.counts
    }

    /// Writes what waits in one transaction, and deletes old rows when due (`now_ms`, Unix).
    pub fn flush(&mut self, now_ms: i64) {
        if self
            .last_prune_ms
            .is_none_or(|t| now_ms - t >= PRUNE_EVERY_MS)
        {
            self.last_prune_ms = Some(now_ms);
            self.prune(now_ms);
        }
        if self.pending.is_empty() {
            return;
        }
        match write(&mut self.db, &self.pending) {
            Ok([joints, events, commissionings]) => {
                if self.failing {
                    tracing::info!("the history database is written again");
                }
                self.failing = false;
                self.counts.joint_rows += joints;
                self.counts.event_rows += events;
                self.counts.commissionings += commissionings;
                self.pending.clear();
            }
            Err(e) => {
                self.counts.failed_writes += 1;
                if !self.failing {
                    tracing::warn!(
                        "cannot write the history database: {e}; keeping {} rows and trying again each second",
                        self.pending.len()
                    );
                }
                self.failing = true;
            }
        }
    }

    /// The hash of the last baseline kept for `robot`.
    pub fn last_commissioning(&self, robot: &str) -> Option<String> {
        self.db
            .query_row(
                "SELECT sha256 FROM commissionings WHERE robot = ?1 ORDER BY t_unix_ms DESC LIMIT 1",
                params![robot],
                |r| r.get(0),
            )
            .ok()
    }

    fn prune(&mut self, now_ms: i64) {
        let before = now_ms - self.keep_ms;
        let deleted = ["joint_health", "events"].iter().try_fold(0, |n, table| {
            self.db
                .execute(
                    &format!("DELETE FROM {table} WHERE t_unix_ms < ?1"),
                    params![before],
                )
                .map(|d| n + d as u64)
        });
        match deleted {
            Ok(n) => self.counts.pruned_rows += n,
            Err(e) => tracing::warn!("cannot delete old history rows: {e}"),
        }
    }
}

/// Writes `rows` in one transaction; how many joint, event and commissioning rows.
fn write(db: &mut Connection, rows: &VecDeque<Row>) -> rusqlite::Result<[u64; 3]> {
    let tx = db.transaction()?;
    let (mut joints, mut events, mut commissionings) = (0, 0, 0);
    {
        let mut joint = tx.prepare_cached(
            "INSERT INTO joint_health (robot, t_unix_ms, joint, offset_deg, se_deg, samples, state)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
        )?;
        let mut event = tx.prepare_cached(
            "INSERT INTO events (robot, t_unix_ms, kind, joint, offset_deg, event_seq, trigger_seq)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
        )?;
        let mut commissioning = tx.prepare_cached(
            "INSERT INTO commissionings (robot, t_unix_ms, sha256, path, baseline)
             VALUES (?1, ?2, ?3, ?4, ?5)",
        )?;
        for r in rows {
            match r {
                Row::Joint {
                    robot,
                    t_unix_ms,
                    joint: j,
                    offset_deg,
                    se_deg,
                    samples,
                    state,
                } => {
                    joint.execute(params![
                        robot,
                        t_unix_ms,
                        j,
                        offset_deg,
                        se_deg,
                        *samples as i64,
                        state
                    ])?;
                    joints += 1;
                }
                Row::Event {
                    robot,
                    t_unix_ms,
                    kind,
                    joint: j,
                    offset_deg,
                    event_seq,
                    trigger_seq,
                } => {
                    event.execute(params![
                        robot,
                        t_unix_ms,
                        kind,
                        j,
                        offset_deg,
                        event_seq.map(|v| v as i64),
                        trigger_seq.map(|v| v as i64)
                    ])?;
                    events += 1;
                }
                Row::Commissioning {
                    robot,
                    t_unix_ms,
                    sha256,
                    path,
                    baseline,
                } => {
                    commissioning.execute(params![robot, t_unix_ms, sha256, path, baseline])?;
                    commissionings += 1;
                }
            }
        }
    }
    tx.commit()?;
    Ok([joints, events, commissionings])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(t: i64) -> Row {
        Row::Event {
            robot: "r1".into(),
            t_unix_ms: t,
            kind: "raised".into(),
            joint: 3,
            offset_deg: Some(0.5),
            event_seq: Some(1),
            trigger_seq: Some(10),
        }
    }

    fn rows(db: &Connection) -> i64 {
        db.query_row("SELECT COUNT(*) FROM events", [], |r| r.get(0))
            .unwrap()
    }

    /// A database that cannot be written keeps its rows waiting; they are written once it can
    /// be again, and rows past the retention are deleted.
    #[test]
    fn failed_writes_keep_their_rows_until_the_database_takes_them() {
        let dir = std::env::temp_dir().join(format!("jw-history-store-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("h.db");
        let now = 1_800_000_000_000;
        let mut s = Store::new(crate::schema::open(&path).unwrap(), 1.0);
        s.push(event(now - 2 * 86_400_000));
        s.flush(now - 2 * 86_400_000);
        assert_eq!(s.counts().event_rows, 1);
        // Refused, as a full disk would refuse it.
        s.db.pragma_update(None, "query_only", true).unwrap();
        s.push(event(now));
        s.flush(now);
        assert_eq!((s.counts().failed_writes, s.pending.len()), (1, 1));
        s.db.pragma_update(None, "query_only", false).unwrap();
        // An hour on: written, and the row two days old deleted.
        s.flush(now + PRUNE_EVERY_MS);
        assert_eq!((s.counts().event_rows, s.counts().pruned_rows), (2, 1));
        assert_eq!(rows(&s.db), 1);
        drop(s);
        // Reopened: appended to, never rewritten; a newer schema is refused.
        let db = crate::schema::open(&path).unwrap();
        assert_eq!(rows(&db), 1);
        db.pragma_update(None, "user_version", 7).unwrap();
        drop(db);
        let e = crate::schema::open(&path).unwrap_err().to_string();
        assert!(e.contains("version 7 is newer"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A file of schema 1 is migrated to the current one, its rows kept.
    #[test]
    fn an_older_file_is_migrated_with_its_rows() {
        let dir = std::env::temp_dir().join(format!("jw-history-migrate-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("h.db");
        // A file as schema 1 left it, with one event.
        let v1 = crate::schema::open_at(&path, 1).unwrap();
        v1.execute(
            "INSERT INTO events (robot, t_unix_ms, kind, joint) VALUES ('r1', 1, 'raised', 3)",
            [],
        )
        .unwrap();
        drop(v1);
        let db = crate::schema::open(&path).unwrap();
        let version: i64 = db
            .query_row("PRAGMA user_version", [], |r| r.get(0))
            .unwrap();
        assert_eq!((version, rows(&db)), (crate::schema::SCHEMA_VERSION, 1));
        let mut s = Store::new(db, 400.0);
        assert_eq!(s.last_commissioning("r1"), None);
        s.push(Row::Commissioning {
            robot: "r1".into(),
            t_unix_ms: 1_800_000_000_001,
            sha256: "ab".into(),
            path: "b.json".into(),
            baseline: "{}".into(),
        });
        s.flush(1_800_000_000_001);
        assert_eq!(s.last_commissioning("r1").as_deref(), Some("ab"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
