//! Reading one robot's feed back from an MCAP recording: its `jointwatch.FeedRow` messages in
//! file order, and the feed's `# key: value` pairs.
//!
//! The top-level records are walked here, each at a known byte offset, so that a file cut
//! short (a recorder killed mid-write, a copy interrupted) or damaged stops with the offset of
//! the first record that does not make sense, and every row before it is kept: a recording's
//! first hour is not lost to its last second.

use std::collections::HashMap;

use serde::Deserialize;

use super::{FEED_SCHEMA, META_NAME, McapFeedError};
use crate::{FeedMeta, FeedRow};

/// Where and why a file stopped making sense.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct McapDamage {
    /// Byte offset of the record that could not be read.
    pub offset: u64,
    /// What was wrong with it.
    pub why: String,
}

impl std::fmt::Display for McapDamage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "at byte offset {}: {}", self.offset, self.why)
    }
}

/// One robot's feed, as far as the file could be read.
#[derive(Debug, Clone)]
pub struct McapFeed {
    /// The robot whose rows these are.
    pub robot: String,
    /// Every robot with a feed channel in the file.
    pub robots: Vec<String>,
    /// The feed's `# key: value` pairs.
    pub meta: FeedMeta,
    /// Its rows, in file order.
    pub rows: Vec<FeedRow>,
    /// Where the file stopped making sense, if it did before its footer.
    pub damage: Option<McapDamage>,
}

#[derive(Deserialize)]
struct RowJson {
    t_s: f64,
    pose: [f64; 6],
    #[serde(default)]
    q: Option<[f64; 6]>,
    #[serde(default)]
    joints_t_s: Option<f64>,
    #[serde(default)]
    label: Option<u8>,
    #[serde(default)]
    fault_deg: Option<f64>,
    #[serde(default)]
    tau_nm: Option<[f64; 6]>,
    #[serde(default)]
    temp_c: Option<[f64; 6]>,
    #[serde(default)]
    payload_kg: Option<f64>,
    #[serde(default)]
    payload_cog_mm: Option<[f64; 3]>,
}

/// What the walk has gathered.
#[derive(Default)]
struct Walk {
    /// Schema id -> name.
    schemas: HashMap<u16, String>,
    /// Channel id -> robot, for feed channels.
    feeds: HashMap<u16, String>,
    topics: Vec<String>,
    robots: Vec<String>,
    meta: Option<FeedMeta>,
    /// Rows per robot, in order.
    rows: HashMap<String, Vec<FeedRow>>,
}

impl Walk {
    /// Takes one record in; a message that does not parse is the damage.
    fn take(&mut self, r: mcap::records::Record<'_>) -> Result<(), String> {
        use mcap::records::Record;
        match r {
            Record::Schema { header, .. } => {
                self.schemas.insert(header.id, header.name);
            }
            Record::Channel(c) => {
                if !self.topics.contains(&c.topic) {
                    self.topics.push(c.topic.clone());
                }
                let is_feed = self
                    .schemas
                    .get(&c.schema_id)
                    .is_some_and(|n| n == FEED_SCHEMA);
                if let (true, Some(robot)) = (
                    is_feed,
                    c.topic
                        .strip_prefix('/')
                        .and_then(|t| t.strip_suffix("/feed")),
                ) {
                    if !self.robots.iter().any(|r| r == robot) {
                        self.robots.push(robot.to_string());
                    }
                    self.feeds.insert(c.id, robot.to_string());
                }
            }
            Record::Message { header, data } => {
                if let Some(robot) = self.feeds.get(&header.channel_id) {
                    let j: RowJson = serde_json::from_slice(&data).map_err(|e| {
                        format!("feed message {} of /{robot}/feed: {e}", header.sequence)
                    })?;
                    self.rows.entry(robot.clone()).or_default().push(FeedRow {
                        t_s: j.t_s,
                        pose: j.pose,
                        q: j.q,
                        joints_t_s: j.joints_t_s,
                        label: j.label,
                        fault_deg: j.fault_deg,
                        signals: crate::ControllerSignals {
                            torques_nm: j.tau_nm,
                            temperatures_c: j.temp_c,
                            payload: j.payload_kg.map(|mass_kg| jointwatch_kin::Payload {
                                mass_kg,
                                cog_mm: j.payload_cog_mm.unwrap_or_default(),
                            }),
                        },
                    });
                }
            }
            Record::Metadata(m) if m.name == META_NAME && self.meta.is_none() => {
                let pairs: Vec<(String, String)> = m
                    .metadata
                    .get("pairs")
                    .and_then(|p| serde_json::from_str(p).ok())
                    .ok_or_else(|| format!("metadata {META_NAME} has no readable 'pairs'"))?;
                self.meta = Some(FeedMeta { pairs });
            }
            _ => {}
        }
        Ok(())
    }
}

/// Walks the file's top-level records from the magic on; returns where it had to stop.
fn walk(bytes: &[u8], w: &mut Walk) -> Option<McapDamage> {
    let mut at = mcap::MAGIC.len();
    let damage = |offset: usize, why: String| {
        Some(McapDamage {
            offset: offset as u64,
            why,
        })
    };
    loop {
        if at == bytes.len() {
            return damage(
                at,
                "the file ends here, before its footer (truncated)".into(),
            );
        }
        if bytes.len() - at < 9 {
            return damage(
                at,
                format!(
                    "a record header needs 9 bytes, {} are left (truncated)",
                    bytes.len() - at
                ),
            );
        }
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("8 bytes"));
        let body_at = at + 9;
        if len > (bytes.len() - body_at) as u64 {
            return damage(
                at,
                format!(
                    "record (opcode 0x{op:02x}) of {len} bytes, but the file ends {} bytes on (truncated)",
                    bytes.len() - body_at
                ),
            );
        }
        let body = &bytes[body_at..body_at + len as usize];
        let record = match mcap::read::parse_record(op, body) {
            Ok(r) => r,
            Err(e) => return damage(at, format!("record (opcode 0x{op:02x}): {e}")),
        };
        match record {
            mcap::records::Record::Footer(_) => {
                let end = body_at + len as usize;
                return match &bytes[end..] {
                    m if m == mcap::MAGIC => None,
                    _ => damage(
                        end,
                        "no closing MCAP magic after the footer (truncated)".into(),
                    ),
                };
            }
            mcap::records::Record::Chunk { header, data } => {
                let reader = match mcap::read::ChunkReader::new(header, &data) {
                    Ok(r) => r,
                    Err(e) => return damage(at, format!("chunk: {e}")),
                };
                for (i, r) in reader.enumerate() {
                    let taken = r.map_err(|e| e.to_string()).and_then(|r| w.take(r));
                    if let Err(e) = taken {
                        return damage(at, format!("chunk, record {i} in it: {e}"));
                    }
                }
            }
            r => {
                if let Err(e) = w.take(r) {
                    return damage(at, e);
                }
            }
        }
        at = body_at + len as usize;
    }
}

/// Reads `robot`'s feed (or the only robot's, when `robot` is None) from an MCAP file's
/// bytes; `path` names it in errors.
pub fn read_feed(bytes: &[u8], path: &str, robot: Option<&str>) -> Result<McapFeed, McapFeedError> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(McapFeedError::NotMcap { path: path.into() });
    }
    let mut w = Walk::default();
    let damage = walk(bytes, &mut w);
    if w.robots.is_empty() {
        return Err(McapFeedError::NoFeed {
            path: path.into(),
            topics: if w.topics.is_empty() {
                "none".into()
            } else {
                w.topics.join(", ")
            } + &damage.as_ref().map_or(String::new(), |d| {
                format!("; the file stops making sense {d}")
            }),
        });
    }
    let chosen = match robot {
        Some(r) if w.robots.iter().any(|x| x == r) => r.to_string(),
        Some(r) => {
            return Err(McapFeedError::Robot {
                path: path.into(),
                why: format!("no feed of robot '{r}'; it holds {}", w.robots.join(", ")),
            });
        }
        None if w.robots.len() == 1 => w.robots[0].clone(),
        None => {
            return Err(McapFeedError::Robot {
                path: path.into(),
                why: format!(
                    "holds the feeds of robots {}: say which with --feed-robot",
                    w.robots.join(", ")
                ),
            });
        }
    };
    Ok(McapFeed {
        rows: w.rows.remove(&chosen).unwrap_or_default(),
        robot: chosen,
        robots: w.robots,
        meta: w.meta.unwrap_or_default(),
        damage,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcap::McapFeedWriter;

    fn rows(n: usize) -> Vec<FeedRow> {
        (0..n)
            // Values at six decimals (the feed format's), as the nearest doubles.
            .map(|i| FeedRow {
                t_s: (i * 4) as f64 / 1000.0,
                pose: [612.0 + i as f64, -256.1, 815.3, -180.0, 0.1, 90.0],
                q: Some([0.0, -90.0, 90.0, 0.0, 0.0, i as f64 / 1000.0]),
                joints_t_s: None,
                label: Some(0),
                fault_deg: Some(0.0),
                // The controller's signals on every third row, none on the others.
                signals: if i % 3 == 0 {
                    crate::ControllerSignals {
                        torques_nm: Some([0.5, -120.25, -40.0, 3.0, 0.125, i as f64 / 1000.0]),
                        temperatures_c: Some([31.5, 33.0, 32.25, 29.0, 29.5, 28.75]),
                        payload: Some(jointwatch_kin::Payload {
                            mass_kg: 5.0,
                            cog_mm: [0.0, 12.5, 60.0],
                        }),
                    }
                } else {
                    crate::ControllerSignals::NONE
                },
            })
            .collect()
    }

    fn recording(n: usize, robots: &[&str]) -> Vec<u8> {
        let mut meta = FeedMeta::default();
        meta.push("model", "ur10");
        meta.push("seed", 7);
        let mut cur = std::io::Cursor::new(Vec::new());
        let mut w = McapFeedWriter::new(&mut cur, "mem", &meta).unwrap();
        let ids: Vec<usize> = robots.iter().map(|r| w.add_robot(r).unwrap()).collect();
        for (i, r) in rows(n).iter().enumerate() {
            for &id in &ids {
                w.write_row(id, r, 1_000 + i as u64 * 4_000_000).unwrap();
            }
            if i % 100 == 99 {
                w.flush().unwrap();
            }
        }
        w.finish().unwrap();
        cur.into_inner()
    }

    #[test]
    fn rows_and_meta_come_back_exactly() {
        let bytes = recording(250, &["r1"]);
        let f = read_feed(&bytes, "mem", None).unwrap();
        assert_eq!(f.rows, rows(250));
        assert_eq!(f.meta.get("seed"), Some("7"));
        assert_eq!(f.meta.pairs[0], ("model".to_string(), "ur10".to_string()));
        assert_eq!(f.damage, None);
    }

    #[test]
    fn several_robots_need_a_choice_and_an_unknown_one_is_named() {
        let bytes = recording(10, &["a", "b"]);
        let e = read_feed(&bytes, "mem", None).unwrap_err().to_string();
        assert!(
            e.contains("robots a, b") && e.contains("--feed-robot"),
            "{e}"
        );
        assert_eq!(read_feed(&bytes, "mem", Some("b")).unwrap().rows.len(), 10);
        let e = read_feed(&bytes, "mem", Some("c")).unwrap_err().to_string();
        assert!(e.contains("no feed of robot 'c'"), "{e}");
    }

    #[test]
    fn a_cut_file_keeps_the_rows_before_the_cut_and_names_its_offset() {
        let bytes = recording(1000, &["r1"]);
        for cut in [bytes.len() - 1, bytes.len() / 2, bytes.len() / 3 + 17] {
            let f = read_feed(&bytes[..cut], "mem", None).unwrap();
            let d = f.damage.expect("damage reported");
            assert!(d.offset as usize <= cut, "{d}");
            assert!(
                d.why.contains("truncated") || d.why.contains("chunk"),
                "{d}"
            );
            // Whole chunks before the cut are kept: 100 rows each.
            assert!(
                f.rows.len() % 100 == 0 && f.rows == rows(f.rows.len()),
                "{}",
                f.rows.len()
            );
            if cut > bytes.len() * 2 / 3 {
                assert_eq!(f.rows.len(), 1000);
            }
        }
        // A flipped byte inside a chunk: the chunk is refused at its offset, earlier ones kept.
        let mut bad = bytes.clone();
        let mid = bad.len() / 2;
        bad[mid] ^= 0xff;
        bad[mid + 1] ^= 0xff;
        let f = read_feed(&bad, "mem", None).unwrap();
        if let Some(d) = &f.damage {
            assert!(d.offset as usize <= mid, "{d}");
        }
        assert!(f.rows == rows(f.rows.len()));
        let e = read_feed(b"not an mcap", "x.mcap", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.mcap: not an MCAP file"), "{e}");
    }

    #[test]
    fn a_full_disk_is_named_as_the_system_names_it() {
        // /dev/full answers every write with ENOSPC, as a full file system does.
        let full = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap();
        let meta = FeedMeta::default();
        let e = match McapFeedWriter::new(std::io::BufWriter::new(full), "full.mcap", &meta) {
            Err(e) => e,
            Ok(mut w) => {
                let id = w.add_robot("r1").unwrap();
                let mut e = None;
                for (i, r) in rows(2000).iter().enumerate() {
                    if let Err(x) = w.write_row(id, r, i as u64 * 4_000_000) {
                        e = Some(x);
                        break;
                    }
                }
                e.or_else(|| w.finish().err())
                    .expect("a full disk fails a write")
            }
        };
        let e = e.to_string();
        assert!(
            e.contains("full.mcap") && e.contains("No space left on device"),
            "{e}"
        );
    }
}
