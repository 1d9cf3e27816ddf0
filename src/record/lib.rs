//! `jointwatch record`: a cell's pose samples, fault events and status, read from iceoryx2 and
//! written as one MCAP recording (`feed::mcap`) that Foxglove opens and that replay,
//! diagnosis and commissioning read back.
//!
//! One thread sleeps on a WaitSet over every robot's fault and status services and drains the
//! pose samples every 50 ms. Each
//! pose sample becomes a feed row (its time from the first sample of the recording on; joints
//! in the UR controller's convention) and the MCAP views of it; a sample flagged not
//! measurable is counted and not recorded, as `produce live --record` does. A gap in a
//! robot's sample sequence is counted as lost: the recorder fell more than its queue (256
//! samples) behind. The current chunk is closed every second, so that a recorder killed
//! without warning loses at most the last second.

use std::path::{Path, PathBuf};
use std::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use jointwatch_ipc::outputs::{Output, RobotOutputs};
use jointwatch_ipc::record::EventRecord;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::{
    DomainConfig, EventKind, FaultEvent, PoseSample, RobotName, SessionControl, SessionKind, flags,
    services,
};
use serde::Serialize;

use jointwatch_feed::FeedMeta;
use jointwatch_feed::mcap::{LogLevel, McapFeedError, McapFeedWriter};
use jointwatch_feed::wire::row_from_sample;

/// What to record.
#[derive(Debug, Clone)]
pub struct RecordConfig {
    pub robots: Vec<RobotName>,
    /// The file.
    pub output: PathBuf,
    /// Stop after this long (else at SIGINT/SIGTERM).
    pub duration: Option<Duration>,
    pub domain: DomainConfig,
    /// Each robot's views at most this often, ns (0: with every sample).
    pub view_every_ns: u64,
}

/// One robot's counts.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize)]
pub struct RobotCounts {
    pub robot: String,
    /// Pose samples recorded.
    pub samples: u64,
    /// Samples flagged not measurable, not recorded.
    pub not_measurable: u64,
    /// Samples missed: gaps in the producer's sequence numbers.
    pub lost: u64,
    /// Fault events recorded.
    pub events: u64,
    /// Status heartbeats recorded.
    pub statuses: u64,
}

/// The version of [`RecordSummary`]'s fields (`docs/events.md`): within one, fields may be
/// added, never removed or retyped.
pub const RECORD_SUMMARY_SCHEMA: &str = "jointwatch.record-summary.v1";

/// What the recorder did.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct RecordSummary {
    /// [`RECORD_SUMMARY_SCHEMA`].
    #[serde(default)]
    pub schema: String,
    /// The file.
    pub output: String,
    /// Per robot.
    pub robots: Vec<RobotCounts>,
    /// Wall time, s.
    pub seconds: f64,
    /// The file's size, bytes.
    pub bytes: u64,
}

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// iceoryx2 set-up failed.
    #[error(transparent)]
    Ipc(#[from] jointwatch_ipc::IpcError),
    /// The WaitSet failed.
    #[error("waitset: {0}")]
    WaitSet(String),
    /// Writing the file failed.
    #[error(transparent)]
    Write(#[from] McapFeedError),
}

struct Ports {
    pose: iceoryx2::port::subscriber::Subscriber<ipc::Service, PoseSample, ()>,
    /// The producer's end of session (its count: what never came is lost).
    session: iceoryx2::port::subscriber::Subscriber<ipc::Service, SessionControl, ()>,
    robot_id: u32,
    outputs: RobotOutputs,
}

impl Ports {
    /// The count of a producer's end of session waiting, if one is.
    fn session_end(&self) -> Option<u64> {
        let mut end = None;
        while let Ok(Some(m)) = self.session.receive() {
            if m.kind() == Some(SessionKind::End) && m.robot_id == self.robot_id {
                end = Some(m.count);
            }
        }
        end
    }
}

/// The log line of a fault event and its level.
fn event_log(e: &FaultEvent) -> (LogLevel, String) {
    let deg = if e.offset_deg.is_finite() {
        format!(" {:+.3} deg", e.offset_deg)
    } else {
        String::new()
    };
    let (level, what) = match e.kind() {
        Some(EventKind::Raised) => (
            LogLevel::Error,
            format!("FAULT RAISED on joint {}{deg}", e.joint),
        ),
        Some(EventKind::Suspect) => (
            LogLevel::Warning,
            format!(
                "fault suspected, joint not yet isolated (evidence, nats: {})",
                jointwatch_ipc::watch_line::suspect_evidence(e)
            ),
        ),
        Some(EventKind::Reassigned) => (
            LogLevel::Error,
            format!("FAULT REASSIGNED to joint {}{deg}", e.joint),
        ),
        Some(EventKind::Cleared) => (
            LogLevel::Info,
            format!("fault on joint {} cleared", e.joint),
        ),
        Some(EventKind::Estimate) => (
            LogLevel::Info,
            format!("joint {} offset estimate{deg}", e.joint),
        ),
        Some(k @ (EventKind::SensorStale | EventKind::SourceConflict)) => {
            (LogLevel::Warning, k.name().replace('_', " "))
        }
        Some(k) => (LogLevel::Info, k.name().replace('_', " ")),
        None => (LogLevel::Warning, format!("unknown event kind {}", e.kind)),
    };
    (
        level,
        format!("{what} (event #{}, sample {})", e.event_seq, e.trigger_seq),
    )
}

/// Unix ns of a CLOCK_MONOTONIC instant, by the offset read at the start.
fn unix_ns(offset: i128, mono: u64) -> u64 {
    (mono as i128 + offset).max(0) as u64
}

/// Records until SIGINT/SIGTERM or the duration; `ready` is called once every subscriber is
/// up.
// Long (129 lines): the ports, MCAP writer, waitset and Recorder it opens serve the one wait loop
// and the final drain after it; splitting would pass all of them around
pub fn run(cfg: &RecordConfig, ready: impl FnOnce()) -> Result<RecordSummary, RecordError> {
    let node = cfg.domain.node::<ipc::Service>("jointwatch-record")?;
    let mut ports = Vec::new();
    for r in &cfg.robots {
        let pose = services::pose(&node, r)?;
        ports.push(Ports {
            pose: pose.subscriber()?,
            session: services::session(&node, r)?.subscriber()?,
            robot_id: r.id(),
            outputs: RobotOutputs::open(&node, r, false)?,
        });
    }
    let mut meta = FeedMeta::default();
    meta.push("model", "ur10");
    meta.push("generator", "jointwatch record");
    let mut w = McapFeedWriter::create(&cfg.output, &meta)?;
    w.set_view_interval(cfg.view_every_ns);
    let ids = cfg
        .robots
        .iter()
        .map(|r| w.add_robot(r.as_str()))
        .collect::<Result<Vec<_>, _>>()?;
    let ws_err = |e: &dyn std::fmt::Debug| RecordError::WaitSet(format!("{e:?}"));
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| ws_err(&e))?;
    let attached = ports
        .iter()
        .map(|p| p.outputs.attach(&waitset))
        .collect::<Result<Vec<_>, _>>()?;
    // Samples are drained on this tick, not woken for one by one: a recorder has no latency
    // to keep, and 10 robots at 1 kHz would otherwise cost 10,000 wake-ups a second. The
    // subscriber's queue (256 samples) holds 256 ms at 1 kHz, five ticks.
    let tick = waitset
        .attach_interval(Duration::from_millis(50))
        .map_err(|e| ws_err(&e))?;
    let unix_now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128);
    let offset = unix_now - monotonic_ns() as i128;
    let start = monotonic_ns();
    let end = cfg.duration.map(|d| start + d.as_nanos() as u64);
    let mut rec = Recorder {
        counts: cfg
            .robots
            .iter()
            .map(|r| RobotCounts {
                robot: r.as_str().into(),
                ..RobotCounts::default()
            })
            .collect(),
        next_seq: vec![None; ports.len()],
        ended: vec![None; ports.len()],
        last_t_s: vec![f64::NEG_INFINITY; ports.len()],
        t0: None,
        offset,
        ids,
    };
    let mut last_flush = start;
    let mut failed: Option<McapFeedError> = None;
    tracing::info!(
        "recording robots {} to {}",
        rec.counts
            .iter()
            .map(|c| c.robot.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        cfg.output.display()
    );
    ready();
    loop {
        let mut stop = false;
        let r = waitset
            .wait_and_process_once(|id| {
                let ticked = id.has_event_from(&tick);
                let mut step = || -> Result<(), McapFeedError> {
                    for (i, (p, at)) in ports.iter().zip(&attached).enumerate() {
                        if ticked {
                            rec.drain_poses(i, p, &mut w)?;
                        }
                        let mut written = Ok(());
                        p.outputs.take(&id, at, ticked, monotonic_ns(), |o| {
                            if written.is_ok() {
                                written = rec.write_output(i, &mut w, o);
                            }
                        });
                        written?;
                    }
                    let now = monotonic_ns();
                    if now.saturating_sub(last_flush) >= 1_000_000_000 {
                        last_flush = now;
                        w.flush()?;
                    }
                    Ok(())
                };
                if let Err(e) = step() {
                    failed = Some(e);
                    return CallbackProgression::Stop;
                }
                if ticked && end.is_some_and(|e| monotonic_ns() >= e) {
                    stop = true;
                    return CallbackProgression::Stop;
                }
                CallbackProgression::Continue
            })
            .map_err(|e| ws_err(&e))?;
        if let Some(e) = failed {
            return Err(e.into());
        }
        if stop || r == WaitSetRunResult::TerminationRequest {
            break;
        }
    }
    // What arrived since the last tick.
    for (i, p) in ports.iter().enumerate() {
        rec.drain_poses(i, p, &mut w)?;
        let mut written = Ok(());
        p.outputs.take_all(monotonic_ns(), |o| {
            if written.is_ok() {
                written = rec.write_output(i, &mut w, o);
            }
        });
        written?;
    }
    w.finish()?;
    Ok(RecordSummary {
        schema: RECORD_SUMMARY_SCHEMA.into(),
        output: cfg.output.display().to_string(),
        bytes: file_size(&cfg.output),
        robots: rec.counts,
        seconds: (monotonic_ns() - start) as f64 * 1e-9,
    })
}

/// The recorder's per-robot state.
struct Recorder {
    counts: Vec<RobotCounts>,
    next_seq: Vec<Option<u64>>,
    /// The count of the session that ended last, until the next sample.
    ended: Vec<Option<u64>>,
    last_t_s: Vec<f64>,
    /// The first sample's sensor time: the recording's t = 0.
    t0: Option<u64>,
    /// Unix minus CLOCK_MONOTONIC, ns.
    offset: i128,
    /// Each robot's index in the writer.
    ids: Vec<usize>,
}

impl Recorder {
    /// Writes the poses robot `i`'s queue holds.
    fn drain_poses<W: std::io::Write + std::io::Seek>(
        &mut self,
        i: usize,
        p: &Ports,
        w: &mut McapFeedWriter<W>,
    ) -> Result<(), McapFeedError> {
        let id = self.ids[i];
        // An end is taken before the samples queued ahead of it, and counted after them.
        let end = p.session_end();
        while let Ok(Some(s)) = p.pose.receive() {
            let s = *s;
            let c = &mut self.counts[i];
            if let Some(n) = self.next_seq[i]
                && s.seq > n
            {
                c.lost += s.seq - n;
            }
            self.next_seq[i] = Some(s.seq + 1);
            self.ended[i] = None;
            if s.flags & flags::NOT_MEASURABLE != 0 {
                c.not_measurable += 1;
                continue;
            }
            let t0 = *self.t0.get_or_insert(s.sensor_time_ns);
            let row = row_from_sample(&s, t0);
            // A feed's times increase strictly: a producer that starts again with older
            // stamps is skipped until it is past them.
            if row.t_s <= self.last_t_s[i] {
                c.not_measurable += 1;
                continue;
            }
            self.last_t_s[i] = row.t_s;
            w.write_row(id, &row, unix_ns(self.offset, s.sensor_time_ns))?;
            c.samples += 1;
        }
        if let Some(count) = end
            && self.ended[i] != Some(count)
        {
            // What the session sent after the last sample received never came; the next
            // session numbers from 0. (A producer that hears no answer sends its end again:
            // a repeat with no sample since is no new session.)
            let c = &mut self.counts[i];
            c.lost += count.saturating_sub(self.next_seq[i].unwrap_or(0));
            self.next_seq[i] = Some(0);
            self.ended[i] = Some(count);
        }
        Ok(())
    }

    /// Writes one of robot `i`'s outputs: an event as a log message, a status heartbeat.
    fn write_output<W: std::io::Write + std::io::Seek>(
        &mut self,
        i: usize,
        w: &mut McapFeedWriter<W>,
        o: Output,
    ) -> Result<(), McapFeedError> {
        let id = self.ids[i];
        match o {
            Output::Event(e) => {
                let (level, msg) = event_log(&e);
                let t = unix_ns(self.offset, e.decision_time_ns);
                w.write_log(id, t, level, &msg)?;
                let record = serde_json::to_value(EventRecord::from(&e)).unwrap_or_default();
                w.write_event(id, t, record)?;
                self.counts[i].events += 1;
            }
            Output::Status(s) => {
                let fields = serde_json::json!({
                    "state": s.state().map_or("unknown", |k| k.name()),
                    "joint": s.joint, "seq": s.seq, "samples_in": s.samples_in,
                    "rejected": s.rejected, "lost": s.lost, "events_out": s.events_out,
                    "processing_ns": s.processing_ns, "model": s.model_name(),
                    "joint_offset_deg": s.joint_health().map(|h| h.0),
                    "joint_offset_se_deg": s.joint_health().map(|h| h.1),
                });
                w.write_status(id, unix_ns(self.offset, s.time_ns), fields)?;
                self.counts[i].statuses += 1;
            }
            Output::Liveness(_) | Output::Verdict(_) => {}
        }
        Ok(())
    }
}

fn file_size(p: &Path) -> u64 {
    std::fs::metadata(p).map_or(0, |m| m.len())
}
