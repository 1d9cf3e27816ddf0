//! `jointwatch history`: keeps each robot's joint health over weeks, beside the daemon. It
//! subscribes to every configured robot's status heartbeats and events (through
//! [`jointwatch_ipc::outputs::RobotOutputs`]) and keeps, in SQLite ([`schema`], WAL mode), per
//! robot and joint one row each interval (a minute by default) with the joint's offset
//! estimate against its commissioned zero, its standard error, the samples the daemon took
//! in the interval and the robot's state; every event, the daemon's falling silent and
//! coming back among them; and every commissioning (the robot's baseline, by its hash). The writes are batched a second at a time ([`store`]), off any
//! daemon's path: this is its own process, and a consumer never slows the daemon down.

mod commission;
pub mod schema;
pub mod store;

use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use jointwatch_ipc::heartbeat::Liveness;
use jointwatch_ipc::outputs::{Output, RobotOutputs};
use jointwatch_ipc::record::EventRecord;
use jointwatch_ipc::time::monotonic_ns;
use jointwatch_ipc::wire::Status;
use jointwatch_ipc::{DomainConfig, IpcError, RobotName};
use serde::Serialize;

use store::{Row, Store, StoreCounts};

/// Errors of the history service.
#[derive(Debug, thiserror::Error)]
pub enum HistoryError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The database cannot be opened or set up.
    #[error("{path}: {source}")]
    Db {
        path: String,
        #[source]
        source: rusqlite::Error,
    },
    /// The database was written by a newer build.
    #[error(
        "{path}: history schema version {version} is newer than this build's ({}): use a newer jointwatch, or another file",
        schema::SCHEMA_VERSION
    )]
    NewerSchema { path: String, version: i64 },
    #[error("waitset: {0}")]
    WaitSet(String),
}

/// What to keep, and where.
#[derive(Debug, Clone)]
pub struct HistoryConfig {
    pub robots: Vec<RobotName>,
    /// Each robot's commissioned baseline, where its daemon is configured with one.
    pub baselines: Vec<Option<PathBuf>>,
    pub db: PathBuf,
    pub domain: DomainConfig,
    /// One joint row per robot and joint this often.
    pub interval: Duration,
    /// Rows older than this many days are deleted.
    pub keep_days: f64,
    /// Stop after this long (run until a signal when `None`).
    pub duration: Option<Duration>,
}

/// The version of [`HistorySummary`]'s fields (`docs/events.md`).
pub const HISTORY_SUMMARY_SCHEMA: &str = "jointwatch.history-summary.v1";

/// What a run kept.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize)]
pub struct HistorySummary {
    /// [`HISTORY_SUMMARY_SCHEMA`].
    pub schema: String,
    pub db: String,
    /// The database's schema version.
    pub db_schema: i64,
    pub robots: Vec<String>,
    /// Status heartbeats and events received.
    pub heartbeats: u64,
    pub events: u64,
    pub store: StoreCounts,
    pub seconds: f64,
}

impl HistorySummary {
    /// Nothing kept yet.
    fn of(cfg: &HistoryConfig) -> Self {
        HistorySummary {
            schema: HISTORY_SUMMARY_SCHEMA.into(),
            db: cfg.db.display().to_string(),
            db_schema: schema::SCHEMA_VERSION,
            robots: cfg.robots.iter().map(|r| r.to_string()).collect(),
            ..HistorySummary::default()
        }
    }
}

/// One robot's interval in progress.
#[derive(Debug, Default)]
struct Interval {
    /// The latest heartbeat in it.
    latest: Option<Status>,
    /// `samples_in` at the interval's start (the first heartbeat's, before any).
    samples_at_start: Option<u64>,
}

/// Unix ms minus CLOCK_MONOTONIC ms, read once.
fn unix_offset_ms() -> i64 {
    let unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64);
    unix - (monotonic_ns() / 1_000_000) as i64
}

/// Keeps the history until SIGINT/SIGTERM or the duration; `ready` is called once every
/// subscriber is up.
pub fn run(cfg: &HistoryConfig, ready: impl FnOnce()) -> Result<HistorySummary, HistoryError> {
    let db = schema::open(&cfg.db)?;
    let mut store = Store::new(db, cfg.keep_days);
    let mut baselines = commission::Baselines::new(&cfg.robots, &cfg.baselines, &store);
    let node = cfg.domain.node::<ipc::Service>("jointwatch-history")?;
    let outputs = cfg
        .robots
        .iter()
        .map(|r| RobotOutputs::open(&node, r, false))
        .collect::<Result<Vec<_>, _>>()?;
    let ws_err = |e: &dyn std::fmt::Debug| HistoryError::WaitSet(format!("{e:?}"));
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| ws_err(&e))?;
    let attached = outputs
        .iter()
        .map(|o| o.attach(&waitset))
        .collect::<Result<Vec<_>, _>>()?;
    let tick = waitset
        .attach_interval(Duration::from_millis(200))
        .map_err(|e| ws_err(&e))?;
    let offset_ms = unix_offset_ms();
    let unix_ms = |mono_ns: u64| (mono_ns / 1_000_000) as i64 + offset_ms;
    let start = monotonic_ns();
    let end = cfg.duration.map(|d| start + d.as_nanos() as u64);
    let interval_ns = cfg.interval.as_nanos().max(1) as u64;
    let mut next_row = start + interval_ns;
    let mut next_flush = start + 1_000_000_000;
    baselines.check(&mut store, unix_ms(start));
    let mut next_baselines = start + commission::CHECK_EVERY_NS;
    let mut intervals: Vec<Interval> = outputs.iter().map(|_| Interval::default()).collect();
    let mut summary = HistorySummary::of(cfg);
    ready();
    loop {
        let mut stop = false;
        let r = waitset
            .wait_and_process_once(|id| {
                let ticked = id.has_event_from(&tick);
                let now = monotonic_ns();
                for (i, o) in outputs.iter().enumerate() {
                    let robot = o.robot().as_str();
                    o.take(&id, &attached[i], ticked, now, |out| {
                        let iv = &mut intervals[i];
                        keep(out, robot, iv, &mut store, &mut summary, &unix_ms);
                    });
                }
                if now >= next_row {
                    next_row += interval_ns;
                    for (o, iv) in outputs.iter().zip(&mut intervals) {
                        close_interval(o.robot().as_str(), iv, unix_ms(now), &mut store);
                    }
                }
                if now >= next_baselines {
                    next_baselines = now + commission::CHECK_EVERY_NS;
                    baselines.check(&mut store, unix_ms(now));
                }
                if now >= next_flush {
                    next_flush = now + 1_000_000_000;
                    store.flush(unix_ms(now));
                }
                if ticked && end.is_some_and(|e| now >= e) {
                    stop = true;
                    return CallbackProgression::Stop;
                }
                CallbackProgression::Continue
            })
            .map_err(|e| ws_err(&e))?;
        if stop || r == WaitSetRunResult::TerminationRequest {
            break;
        }
    }
    store.flush(unix_ms(monotonic_ns()));
    summary.store = store.counts();
    summary.seconds = (monotonic_ns() - start) as f64 * 1e-9;
    Ok(summary)
}

/// Takes one output of `robot` in: a heartbeat into its interval, an event (or the daemon's
/// silence) into the store.
fn keep(
    out: Output,
    robot: &str,
    iv: &mut Interval,
    store: &mut Store,
    summary: &mut HistorySummary,
    unix_ms: &impl Fn(u64) -> i64,
) {
    match out {
        Output::Status(s) => {
            summary.heartbeats += 1;
            iv.samples_at_start.get_or_insert(s.samples_in);
            iv.latest = Some(s);
        }
        Output::Event(e) => {
            summary.events += 1;
            store.push(event_row(robot, &e, unix_ms(e.decision_time_ns)));
        }
        Output::Liveness(l) => store.push(liveness_row(robot, l, unix_ms(monotonic_ns()))),
        Output::Verdict(_) => {}
    }
}

/// The joint rows of a finished interval (none when no heartbeat came in it), and the next
/// interval started.
fn close_interval(robot: &str, iv: &mut Interval, t_unix_ms: i64, store: &mut Store) {
    let Some(s) = iv.latest.take() else {
        return;
    };
    let samples = s
        .samples_in
        .saturating_sub(iv.samples_at_start.unwrap_or(s.samples_in));
    iv.samples_at_start = Some(s.samples_in);
    let state = s.state().map_or("unknown", |st| st.name());
    let finite = |v: f64| v.is_finite().then_some(v);
    for j in 0..6 {
        store.push(Row::Joint {
            robot: robot.into(),
            t_unix_ms,
            joint: j as u32 + 1,
            offset_deg: finite(s.joint_offset_deg[j]),
            se_deg: finite(s.joint_offset_se_deg[j]),
            samples,
            state,
        });
    }
}

fn event_row(robot: &str, e: &jointwatch_ipc::FaultEvent, t_unix_ms: i64) -> Row {
    let r = EventRecord::from(e);
    Row::Event {
        robot: robot.into(),
        t_unix_ms,
        kind: r.kind.to_string(),
        joint: r.joint,
        offset_deg: r.offset_deg,
        event_seq: Some(r.event_seq),
        trigger_seq: Some(r.trigger_seq),
    }
}

fn liveness_row(robot: &str, l: Liveness, t_unix_ms: i64) -> Row {
    Row::Event {
        robot: robot.into(),
        t_unix_ms,
        kind: match l {
            Liveness::Silent { .. } => "daemon_silent",
            Liveness::Back => "daemon_back",
        }
        .into(),
        joint: 0,
        offset_deg: None,
        event_seq: None,
        trigger_seq: None,
    }
}
