//! Writing a cell's recording as MCAP: per robot, the lossless feed row and the views Foxglove
//! shows (measured and modelled pose, joints, residual), the daemon's events as log messages
//! and its status. zstd chunks; [`McapFeedWriter::flush`] closes the current chunk, so that a
//! recorder killed without warning loses at most what came after its last flush.

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use serde::Serialize;

use super::{FEED_SCHEMA, META_NAME, McapFeedError};
use crate::{FeedMeta, FeedRow};
use jointwatch_kin::{EulerPaper, Pose, RobotModel, ToUr};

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
pub(crate) const CHUNK_BYTES: u64 = 256 * 1024;

#[derive(Debug, Clone, Copy)]
struct Schemas {
    pose: u16,
    log: u16,
    joints: u16,
    residual: u16,
    feed: u16,
    status: u16,
    event: u16,
}

#[derive(Debug, Clone, Copy)]
struct Channels {
    feed: u16,
    pose: u16,
    pose_model: u16,
    joints: u16,
    residual: u16,
    events: u16,
    event: u16,
    status: u16,
}

/// A recording being written.
pub struct McapFeedWriter<W: Write + Seek> {
    w: mcap::Writer<W>,
    path: String,
    schemas: Schemas,
    /// Per robot: its name, channels and the time of its last views.
    robots: Vec<(String, Channels, Option<u64>)>,
    sequence: u32,
    model: RobotModel,
    to_ur: ToUr,
    buf: Vec<u8>,
    view_every_ns: u64,
}

/// The views (poses, joints, residual) of a robot are written at most this often by default,
/// ns (50 Hz): enough for Foxglove's plots and 3D panel (a fault's onset shows within 20 ms),
/// and a twentieth of the writing at 1 kHz. The feed channel keeps every row.
pub(crate) const VIEW_EVERY_NS: u64 = 20_000_000;

const UR_JOINTS: [&str; 6] = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
];

// The messages, as their schemas (schemas/*.json) lay them out: derived serialisation into a
// reused buffer, no JSON tree per message.

#[derive(Serialize)]
struct Time {
    sec: u64,
    nsec: u64,
}

fn stamp(t_ns: u64) -> Time {
    Time {
        sec: t_ns / 1_000_000_000,
        nsec: t_ns % 1_000_000_000,
    }
}

#[derive(Serialize)]
struct Vec3 {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize)]
struct Quat {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize)]
struct PoseBody {
    position: Vec3,
    orientation: Quat,
}

#[derive(Serialize)]
struct PoseInFrame {
    timestamp: Time,
    frame_id: &'static str,
    pose: PoseBody,
}

/// `v` to `decimals` places, as the double nearest that decimal (an exact integer divided by
/// an exact power of ten is rounded once), so that it prints in at most that many places:
/// short numbers cost less to print and to compress.
fn round(v: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    let n = (v * scale).round();
    if n.abs() < 9e15 { n / scale } else { v }
}

/// The feed format's precision (docs/feed-format.md): six decimals.
const FEED_DECIMALS: i32 = 6;

fn pose_msg(t_ns: u64, p: &Pose) -> PoseInFrame {
    let [w, x, y, z] = jointwatch_kin::rotation::quaternion_wxyz(&p.rotation).map(|c| round(c, 9));
    PoseInFrame {
        timestamp: stamp(t_ns),
        frame_id: "base",
        pose: PoseBody {
            // Metres, to the micrometre.
            position: Vec3 {
                x: round(p.translation.x / 1e3, 6),
                y: round(p.translation.y / 1e3, 6),
                z: round(p.translation.z / 1e3, 6),
            },
            orientation: Quat { x, y, z, w },
        },
    }
}

/// A feed row; an absent optional column is an absent field (the schema allows null too).
#[derive(Serialize)]
struct FeedRowMsg<'a> {
    t_s: f64,
    pose: &'a [f64; 6],
    #[serde(skip_serializing_if = "Option::is_none")]
    q: &'a Option<[f64; 6]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    joints_t_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    label: Option<u8>,
    #[serde(skip_serializing_if = "Option::is_none")]
    fault_deg: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    tau_nm: Option<[f64; 6]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    temp_c: Option<[f64; 6]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    payload_kg: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    payload_cog_mm: Option<[f64; 3]>,
}

#[derive(Serialize)]
struct JointStateMsg<'a> {
    timestamp: Time,
    name: &'a [&'a str; 6],
    position: [f64; 6],
    position_deg: [f64; 6],
}

#[derive(Serialize)]
struct ResidualMsg {
    timestamp: Time,
    position_mm: Vec3,
    position_norm_mm: f64,
    rotation_deg: Vec3,
    rotation_norm_deg: f64,
}

#[derive(Serialize)]
struct LogMsg<'a> {
    timestamp: Time,
    level: u8,
    message: &'a str,
    name: &'a str,
    file: &'a str,
    line: u32,
}

/// What an mcap error says: for an I/O error the system's own words ("No space left on
/// device"), which the library's message ("I/O error from writing, ...") leaves out.
fn mcap_why(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => io.to_string(),
        other => other.to_string(),
    }
}

impl McapFeedWriter<std::io::BufWriter<std::fs::File>> {
    /// Creates `path` for a recording whose feed rows carry `meta` (its `model` is the one the
    /// joints are in, and the one the modelled pose is computed with).
    pub fn create(path: &std::path::Path, meta: &FeedMeta) -> Result<Self, McapFeedError> {
        let f = jointwatch_util::output::create(path).map_err(|source| McapFeedError::Io {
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
            why: mcap_why(&e),
        };
        let model_name = meta.model().unwrap_or(crate::DEFAULT_MODEL);
        let bad_model = |e: jointwatch_kin::ModelError| McapFeedError::Write {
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
            // zstd's fastest level: at 10 robots x 1 kHz the default (3) made compression
            // half of the recorder's time.
            .compression_level(1)
            // In the writing thread: zstd's worker threads (the default, one per core) cost
            // more in hand-offs than they save on chunks this size, on cores the cell needs.
            .compression_threads(0)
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
            event: schema("jointwatch.Event", include_str!("schemas/Event.json")).map_err(err)?,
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
            buf: Vec::with_capacity(1024),
            view_every_ns: VIEW_EVERY_NS,
        })
    }

    fn err(&self, e: mcap::McapError) -> McapFeedError {
        McapFeedError::Write {
            path: self.path.clone(),
            why: mcap_why(&e),
        }
    }

    /// Writes the views of each robot at most every `ns` (0: with every row).
    pub fn set_view_interval(&mut self, ns: u64) {
        self.view_every_ns = ns;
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
                event: ch(s.event, "event")?,
                status: ch(s.status, "status")?,
            })
        })()
        .map_err(|e| self.err(e))?;
        self.robots.push((name.into(), c, None));
        // The channels in a chunk of their own: a file cut anywhere later still names them.
        self.flush()?;
        Ok(self.robots.len() - 1)
    }

    fn put(&mut self, channel: u16, t_ns: u64, data: &impl Serialize) -> Result<(), McapFeedError> {
        self.sequence = self.sequence.wrapping_add(1);
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, data).expect("serialising to memory");
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        match self.w.write_to_known_channel(&header, &self.buf) {
            Ok(()) => Ok(()),
            Err(e) => Err(self.err(e)),
        }
    }

    /// Writes one feed row of `robot` at `t_ns` (the recording's clock: Unix ns for a live
    /// recording), and, at most once per view interval, the measured pose and, with joints,
    /// the joints, the modelled pose and the residual.
    // Long (84 lines): one row's messages in order: the feed row, then once per view interval the
    // measured pose, joints, modelled pose and residual, sharing the poses computed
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
            &FeedRowMsg {
                t_s: round(row.t_s, FEED_DECIMALS),
                pose: &row.pose.map(|v| round(v, FEED_DECIMALS)),
                q: &row.q.map(|q| q.map(|v| round(v, FEED_DECIMALS))),
                joints_t_s: row.joints_t_s.map(|v| round(v, FEED_DECIMALS)),
                label: row.label,
                fault_deg: row.fault_deg.map(|v| round(v, FEED_DECIMALS)),
                tau_nm: row
                    .signals
                    .torques_nm
                    .map(|t| t.map(|v| round(v, FEED_DECIMALS))),
                temp_c: row
                    .signals
                    .temperatures_c
                    .map(|t| t.map(|v| round(v, FEED_DECIMALS))),
                payload_kg: row.signals.payload.map(|p| round(p.mass_kg, FEED_DECIMALS)),
                payload_cog_mm: row
                    .signals
                    .payload
                    .map(|p| p.cog_mm.map(|v| round(v, FEED_DECIMALS))),
            },
        )?;
        let last = &mut self.robots[robot].2;
        if last.is_some_and(|l| t_ns < l.saturating_add(self.view_every_ns)) {
            return Ok(());
        }
        *last = Some(t_ns);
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
        self.put(c.pose, t_ns, &pose_msg(t_ns, &measured))?;
        let Some(q) = row.q else { return Ok(()) };
        let ur = self.to_ur.apply(&q);
        self.put(
            c.joints,
            t_ns,
            &JointStateMsg {
                timestamp: stamp(t_ns),
                name: &UR_JOINTS,
                position: ur.map(|d| round(d.to_radians(), 9)),
                position_deg: ur.map(|d| round(d, 7)),
            },
        )?;
        let modelled = self.model.fk(&q);
        self.put(c.pose_model, t_ns, &pose_msg(t_ns, &modelled))?;
        let dp = measured.translation.vector - modelled.translation.vector;
        let dr = jointwatch_kin::rotation::rotation_log_deg(&measured.rotation, &modelled.rotation);
        self.put(
            c.residual,
            t_ns,
            &ResidualMsg {
                timestamp: stamp(t_ns),
                position_mm: Vec3 {
                    x: round(dp.x, 5),
                    y: round(dp.y, 5),
                    z: round(dp.z, 5),
                },
                position_norm_mm: round(dp.norm(), 5),
                rotation_deg: Vec3 {
                    x: round(dr.x, 6),
                    y: round(dr.y, 6),
                    z: round(dr.z, 6),
                },
                rotation_norm_deg: round(dr.norm(), 6),
            },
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
            &LogMsg {
                timestamp: stamp(t_ns),
                level: level as u8,
                message,
                name: &name,
                file: "",
                line: 0,
            },
        )
    }

    /// Writes a status heartbeat of `robot` (its fields; the timestamp is added).
    pub fn write_status(
        &mut self,
        robot: usize,
        t_ns: u64,
        fields: serde_json::Value,
    ) -> Result<(), McapFeedError> {
        let c = self.robots[robot].1;
        self.put(c.status, t_ns, &stamped(fields, t_ns))
    }

    /// Writes a fault event of `robot` in its one JSON form (`docs/events.md`; the timestamp
    /// is added) on its `event` channel, beside the `events` log line Foxglove shows.
    pub fn write_event(
        &mut self,
        robot: usize,
        t_ns: u64,
        record: serde_json::Value,
    ) -> Result<(), McapFeedError> {
        let c = self.robots[robot].1;
        self.put(c.event, t_ns, &stamped(record, t_ns))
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

/// `fields` with the MCAP message's `timestamp` added.
fn stamped(mut fields: serde_json::Value, t_ns: u64) -> serde_json::Value {
    if let Some(m) = fields.as_object_mut() {
        let t = stamp(t_ns);
        m.insert(
            "timestamp".into(),
            serde_json::json!({"sec": t.sec, "nsec": t.nsec}),
        );
    }
    fields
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

impl crate::RowSink for McapRowSink {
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
