//! Writing a cell's recording as MCAP: per robot, the lossless feed row and the views Foxglove
//! shows (measured and modelled pose, joints, residual), the daemon's events as log messages
//! and its status. zstd chunks; [`McapFeedWriter::flush`] closes the current chunk, so that a
//! recorder killed without warning loses at most what came after its last flush.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use serde_json::json;

use super::{FEED_SCHEMA, META_NAME, McapFeedError};
use crate::feed::{FeedMeta, FeedRow};
use crate::kin::{EulerPaper, Pose, RobotModel, ToUr};

/// foxglove.LogLevel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum LogLevel {
    /// Information: a fault cleared, a daemon started, an estimate.
    Info = 2,
    /// A warning: a stale sensor, a source conflict.
    Warning = 3,
    /// An error: a fault raised.
    Error = 4,
}

/// Chunk size before compression.
pub const CHUNK_BYTES: u64 = 256 * 1024;

#[derive(Debug, Clone, Copy)]
struct Schemas {
    pose: u16,
    log: u16,
    joints: u16,
    residual: u16,
    feed: u16,
    status: u16,
}

#[derive(Debug, Clone, Copy)]
struct Channels {
    feed: u16,
    pose: u16,
    pose_model: u16,
    joints: u16,
    residual: u16,
    events: u16,
    status: u16,
}

/// A recording being written.
pub struct McapFeedWriter<W: Write + Seek> {
    w: mcap::Writer<W>,
    path: String,
    schemas: Schemas,
    robots: Vec<(String, Channels)>,
    sequence: u32,
    model: RobotModel,
    to_ur: ToUr,
}

const UR_JOINTS: [&str; 6] = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
];

fn stamp(t_ns: u64) -> serde_json::Value {
    json!({"sec": t_ns / 1_000_000_000, "nsec": t_ns % 1_000_000_000})
}

fn pose_json(t_ns: u64, p: &Pose) -> serde_json::Value {
    let [w, x, y, z] = crate::kin::rotation::quaternion_wxyz(&p.rotation);
    json!({
        "timestamp": stamp(t_ns),
        "frame_id": "base",
        "pose": {
            "position": {"x": p.translation.x / 1e3, "y": p.translation.y / 1e3, "z": p.translation.z / 1e3},
            "orientation": {"x": x, "y": y, "z": z, "w": w},
        }
    })
}

impl McapFeedWriter<std::io::BufWriter<std::fs::File>> {
    /// Creates `path` for a recording whose feed rows carry `meta` (its `model` is the one the
    /// joints are in, and the one the modelled pose is computed with).
    pub fn create(path: &std::path::Path, meta: &FeedMeta) -> Result<Self, McapFeedError> {
        let f = std::fs::File::create(path).map_err(|source| McapFeedError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::new(
            std::io::BufWriter::new(f),
            &path.display().to_string(),
            meta,
        )
    }
}

impl<W: Write + Seek> McapFeedWriter<W> {
    /// A recording on `w` (`path` names it in errors).
    pub fn new(w: W, path: &str, meta: &FeedMeta) -> Result<Self, McapFeedError> {
        let err = |e: mcap::McapError| McapFeedError::Write {
            path: path.into(),
            why: e.to_string(),
        };
        let model_name = meta.model().unwrap_or(crate::feed::DEFAULT_MODEL);
        let bad_model = |e: crate::kin::ModelError| McapFeedError::Write {
            path: path.into(),
            why: format!("model {model_name}: {e}"),
        };
        let model = RobotModel::resolve(model_name).map_err(bad_model)?;
        let to_ur = model.to_ur().map_err(bad_model)?;
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // 256 KiB before compression (about 200 rows): a cut file loses at most that
            // much, and 10 robots at 1 kHz make about 50 chunks a second.
            .chunk_size(Some(CHUNK_BYTES))
            .profile("")
            .library(concat!("jointwatch ", env!("CARGO_PKG_VERSION")))
            .create(w)
            .map_err(err)?;
        let mut schema = |name: &str, text: &str| w.add_schema(name, "jsonschema", text.as_bytes());
        let schemas = Schemas {
            pose: schema(
                "foxglove.PoseInFrame",
                include_str!("schemas/PoseInFrame.json"),
            )
            .map_err(err)?,
            log: schema("foxglove.Log", include_str!("schemas/Log.json")).map_err(err)?,
            joints: schema(
                "jointwatch.JointState",
                include_str!("schemas/JointState.json"),
            )
            .map_err(err)?,
            residual: schema("jointwatch.Residual", include_str!("schemas/Residual.json"))
                .map_err(err)?,
            feed: schema(FEED_SCHEMA, include_str!("schemas/FeedRow.json")).map_err(err)?,
            status: schema("jointwatch.Status", include_str!("schemas/Status.json"))
                .map_err(err)?,
        };
        let pairs: Vec<[&str; 2]> = meta
            .pairs
            .iter()
            .map(|(k, v)| [k.as_str(), v.as_str()])
            .collect();
        w.write_metadata(&mcap::records::Metadata {
            name: META_NAME.into(),
            metadata: BTreeMap::from([(
                "pairs".to_string(),
                serde_json::to_string(&pairs).unwrap_or_default(),
            )]),
        })
        .map_err(err)?;
        Ok(McapFeedWriter {
            w,
            path: path.into(),
            schemas,
            robots: Vec::new(),
            sequence: 0,
            model,
            to_ur,
        })
    }

    fn err(&self, e: mcap::McapError) -> McapFeedError {
        McapFeedError::Write {
            path: self.path.clone(),
            why: e.to_string(),
        }
    }

    /// Adds a robot's channels (written out at once); returns its index for the writes.
    pub fn add_robot(&mut self, name: &str) -> Result<usize, McapFeedError> {
        let s = self.schemas;
        let none = BTreeMap::new();
        let mut ch = |schema: u16, what: &str| {
            self.w
                .add_channel(schema, &format!("/{name}/{what}"), "json", &none)
        };
        let c = (|| {
            Ok::<_, mcap::McapError>(Channels {
                feed: ch(s.feed, "feed")?,
                pose: ch(s.pose, "pose")?,
                pose_model: ch(s.pose, "pose_model")?,
                joints: ch(s.joints, "joints")?,
                residual: ch(s.residual, "residual")?,
                events: ch(s.log, "events")?,
                status: ch(s.status, "status")?,
            })
        })()
        .map_err(|e| self.err(e))?;
        self.robots.push((name.into(), c));
        // The channels in a chunk of their own: a file cut anywhere later still names them.
        self.flush()?;
        Ok(self.robots.len() - 1)
    }

    fn put(
        &mut self,
        channel: u16,
        t_ns: u64,
        data: &serde_json::Value,
    ) -> Result<(), McapFeedError> {
        self.sequence = self.sequence.wrapping_add(1);
        let bytes = serde_json::to_vec(data).unwrap_or_default();
        self.w
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence: self.sequence,
                    log_time: t_ns,
                    publish_time: t_ns,
                },
                &bytes,
            )
            .map_err(|e| self.err(e))
    }

    /// Writes one feed row of `robot` at `t_ns` (the recording's clock: Unix ns for a live
    /// recording): the row, the measured pose and, with joints, the joints, the modelled pose
    /// and the residual.
    pub fn write_row(
        &mut self,
        robot: usize,
        row: &FeedRow,
        t_ns: u64,
    ) -> Result<(), McapFeedError> {
        let c = self.robots[robot].1;
        self.put(
            c.feed,
            t_ns,
            &json!({
                "t_s": row.t_s, "pose": row.pose, "q": row.q, "joints_t_s": row.joints_t_s,
                "label": row.label, "fault_deg": row.fault_deg,
            }),
        )?;
        let r = EulerPaper {
            roll_deg: row.pose[3],
            pitch_deg: row.pose[4],
            yaw_deg: row.pose[5],
        }
        .to_rotation();
        let measured = Pose::from_parts(
            nalgebra::Translation3::new(row.pose[0], row.pose[1], row.pose[2]),
            r,
        );
        self.put(c.pose, t_ns, &pose_json(t_ns, &measured))?;
        let Some(q) = row.q else { return Ok(()) };
        let ur = self.to_ur.apply(&q);
        self.put(
            c.joints,
            t_ns,
            &json!({
                "timestamp": stamp(t_ns), "name": UR_JOINTS,
                "position": ur.map(f64::to_radians), "position_deg": ur,
            }),
        )?;
        let modelled = self.model.fk(&q);
        self.put(c.pose_model, t_ns, &pose_json(t_ns, &modelled))?;
        let dp = measured.translation.vector - modelled.translation.vector;
        let dr = crate::kin::rotation::rotation_log_deg(&measured.rotation, &modelled.rotation);
        self.put(
            c.residual,
            t_ns,
            &json!({
                "timestamp": stamp(t_ns),
                "position_mm": {"x": dp.x, "y": dp.y, "z": dp.z}, "position_norm_mm": dp.norm(),
                "rotation_deg": {"x": dr.x, "y": dr.y, "z": dr.z}, "rotation_norm_deg": dr.norm(),
            }),
        )
    }

    /// Writes a log message (a fault event) of `robot` on its events channel.
    pub fn write_log(
        &mut self,
        robot: usize,
        t_ns: u64,
        level: LogLevel,
        message: &str,
    ) -> Result<(), McapFeedError> {
        let c = self.robots[robot].1;
        let name = format!("jointwatch/{}", self.robots[robot].0);
        self.put(
            c.events,
            t_ns,
            &json!({
                "timestamp": stamp(t_ns), "level": level as u8, "message": message,
                "name": name, "file": "", "line": 0,
            }),
        )
    }

    /// Writes a status heartbeat of `robot` (its fields; the timestamp is added).
    pub fn write_status(
        &mut self,
        robot: usize,
        t_ns: u64,
        mut fields: serde_json::Value,
    ) -> Result<(), McapFeedError> {
        let c = self.robots[robot].1;
        if let Some(m) = fields.as_object_mut() {
            m.insert("timestamp".into(), stamp(t_ns));
        }
        self.put(c.status, t_ns, &fields)
    }

    /// Closes the current chunk and writes it out.
    pub fn flush(&mut self) -> Result<(), McapFeedError> {
        self.w.flush().map_err(|e| self.err(e))
    }

    /// Writes the summary and footer.
    pub fn finish(mut self) -> Result<(), McapFeedError> {
        self.w.finish().map_err(|e| self.err(e))?;
        Ok(())
    }
}

/// One robot's rows into an MCAP recording, as a producer's `--record F.mcap` writes them: a
/// row at `t_s` is logged at the recording's start (Unix time) plus `t_s`.
pub struct McapRowSink {
    w: McapFeedWriter<std::io::BufWriter<std::fs::File>>,
    robot: usize,
    t0_unix_ns: u64,
}

impl McapRowSink {
    /// Creates `path` for `robot`'s rows under `meta`.
    pub fn create(
        path: &std::path::Path,
        meta: &FeedMeta,
        robot: &str,
    ) -> Result<Self, McapFeedError> {
        let mut w = McapFeedWriter::create(path, meta)?;
        let robot = w.add_robot(robot)?;
        let t0_unix_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        Ok(McapRowSink {
            w,
            robot,
            t0_unix_ns,
        })
    }
}

impl crate::feed::RowSink for McapRowSink {
    fn write_row(&mut self, r: &FeedRow) -> std::io::Result<()> {
        let t = self.t0_unix_ns.saturating_add_signed((r.t_s * 1e9) as i64);
        self.w
            .write_row(self.robot, r, t)
            .map_err(std::io::Error::other)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.w.flush().map_err(std::io::Error::other)
    }
    fn finish(self: Box<Self>) -> std::io::Result<()> {
        self.w.finish().map_err(std::io::Error::other)
    }
}
