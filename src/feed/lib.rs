//! The recorded pose feed, CSV format v1 (docs/feed-format.md): its rows, its reader (bad rows
//! skipped and counted, or a strict stop), its writer, and the conversion of a row to the wire
//! sample the daemon reads ([`wire`]), and the pairing of a pose with the joints at its
//! instant that the live producer and the daemon share ([`joint_track`]).

pub mod joint_track;
pub mod mcap;
pub mod signals;
pub mod wire;
mod write;

use std::io::BufRead;
use std::path::Path;

pub use signals::{ControllerSignals, SignalColumns};
pub use write::{FeedColumns, FeedWriter, feed_bytes};

use jointwatch_kin::Joints;
use jointwatch_util::table::{LineError, TableError, TableReader};

/// First line of every feed.
pub(crate) const MAGIC: &str = "jointwatch feed v1";
/// The pose columns, in order: position mm, paper Euler angles deg.
pub(crate) const POSE_COLUMNS: [&str; 6] =
    ["x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg"];
/// The reported joint-angle columns.
pub const JOINT_COLUMNS: [&str; 6] = ["q1_deg", "q2_deg", "q3_deg", "q4_deg", "q5_deg", "q6_deg"];
/// The optional column of the joints' own time stamp (s, the `t_s` clock).
pub(crate) const JOINT_TIME_COLUMN: &str = "joints_t_s";
/// The model a feed without a `# model:` line is taken to be in.
pub const DEFAULT_MODEL: &str = "ur10";
/// The share of bad rows above which a whole feed is refused by default.
pub const MAX_BAD_SHARE: f64 = 0.01;
/// Largest time stamp a feed row may have, s (about 30 years).
pub(crate) const MAX_TIME_S: f64 = 1e9;
/// Largest position coordinate, mm (a cell is metres across).
pub(crate) const MAX_POSITION_MM: f64 = 1e5;
/// Largest angle (attitude, joint, offset), deg.
pub(crate) const MAX_ANGLE_DEG: f64 = 720.0;

/// Where a producer records the rows it publishes: a feed CSV ([`FeedWriter`]) or an MCAP
/// recording ([`mcap::McapRowSink`]); [`create_recording`] picks by the file's extension.
pub trait RowSink {
    /// Writes one row.
    fn write_row(&mut self, r: &FeedRow) -> std::io::Result<()>;
    /// Hands what is written to the OS (an MCAP recording closes its current chunk).
    fn flush(&mut self) -> std::io::Result<()>;
    /// Ends the recording (an MCAP recording writes its summary and footer).
    fn finish(self: Box<Self>) -> std::io::Result<()>;
}

impl<W: std::io::Write> RowSink for FeedWriter<W> {
    fn write_row(&mut self, r: &FeedRow) -> std::io::Result<()> {
        FeedWriter::write_row(self, r)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        FeedWriter::flush(self)
    }
    fn finish(self: Box<Self>) -> std::io::Result<()> {
        FeedWriter::finish(*self).map(drop)
    }
}

/// Creates a recording at `path` of `robot`'s rows under `meta`: MCAP for a `.mcap` path
/// (the row times taken from now on the Unix clock), else a feed CSV with `cols`.
pub fn create_recording(
    path: &Path,
    meta: &FeedMeta,
    cols: FeedColumns,
    robot: &str,
) -> std::io::Result<Box<dyn RowSink>> {
    if mcap::is_mcap(path) {
        let sink = mcap::McapRowSink::create(path, meta, robot).map_err(std::io::Error::other)?;
        return Ok(Box::new(sink));
    }
    let file = jointwatch_util::output::create(path).map_err(|e| {
        std::io::Error::new(e.kind(), format!("cannot create {}: {e}", path.display()))
    })?;
    Ok(Box::new(FeedWriter::new(
        std::io::BufWriter::new(file),
        meta,
        cols,
    )?))
}

/// One sample of a feed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeedRow {
    /// Sample time in seconds.
    pub t_s: f64,
    /// Measured pose: x, y, z (mm), roll, pitch, yaw (deg, paper convention), base frame.
    pub pose: [f64; 6],
    /// Joint angles the controller reported (model convention, deg), when the feed has them.
    pub q: Option<Joints>,
    /// When the controller reported them (s, on the `t_s` clock), when the feed stamps the
    /// joints apart from the pose (`joints_t_s` column); else they are taken at `t_s`.
    pub joints_t_s: Option<f64>,
    /// Ground truth: 0 healthy, 1..6 the faulty joint.
    pub label: Option<u8>,
    /// Ground truth: signed size of the offset in degrees.
    pub fault_deg: Option<f64>,
    /// What the controller reported besides the joints (torques, temperatures, payload),
    /// each group where the feed has it.
    pub signals: ControllerSignals,
}

/// The `# key: value` comment lines of a feed, in order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FeedMeta {
    /// Every `key: value` pair (the `model` key included).
    pub pairs: Vec<(String, String)>,
}

impl FeedMeta {
    /// The value of a key, if present.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.pairs
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// The kinematic model the feed names.
    pub fn model(&self) -> Option<&str> {
        self.get("model")
    }

    /// Appends a pair.
    pub fn push(&mut self, key: &str, value: impl ToString) {
        self.pairs.push((key.to_string(), value.to_string()));
    }
}

/// What to do with a bad row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BadRows {
    /// Skip and count it, and go on (the default).
    #[default]
    Skip,
    /// Stop at the first one.
    Strict,
}

/// How a run treats bad rows: skipped or fatal, and the share of them it tolerates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowPolicy {
    /// Skip bad rows, or stop at the first.
    pub bad: BadRows,
    /// The largest share of bad rows (0..1) a run still stands for.
    pub max_bad_share: f64,
}

impl Default for RowPolicy {
    fn default() -> Self {
        Self {
            bad: BadRows::Skip,
            max_bad_share: MAX_BAD_SHARE,
        }
    }
}

/// Errors that stop reading a feed.
#[derive(Debug, thiserror::Error)]
pub enum FeedError {
    /// I/O, header or (in strict mode) row error.
    #[error(transparent)]
    Table(#[from] TableError),
    /// Too few of its rows are good for a run on them to stand for the feed.
    #[error("feed {source_name}: {why}")]
    Unusable {
        /// The feed.
        source_name: String,
        /// How many rows were bad, and the first.
        why: String,
    },
    /// An MCAP recording that holds no usable feed.
    #[error(transparent)]
    Mcap(#[from] mcap::McapFeedError),
    /// The file could not be opened.
    #[error("cannot open feed {path}: {source}")]
    Open {
        path: String,
        /// The cause.
        source: std::io::Error,
    },
}

/// A feed declares a model whose joints cannot be converted to the UR controller's
/// convention.
#[derive(Debug, thiserror::Error)]
#[error("feed {source_name} declares '# model: {model}'")]
pub struct FeedModelError {
    /// The feed.
    pub source_name: String,
    /// The model it names.
    pub model: String,
    /// Why it does not serve.
    #[source]
    pub source: Box<jointwatch_kin::ModelError>,
}

struct Columns {
    t: usize,
    pose: [usize; 6],
    q: Option<[usize; 6]>,
    q_t: Option<usize>,
    label: Option<usize>,
    fault: Option<usize>,
    signals: signals::SignalIndex,
}

/// Reads a feed row by row.
pub struct FeedReader<R> {
    table: TableReader<R>,
    cols: Columns,
    meta: FeedMeta,
    last_t: Option<f64>,
    bad_rows: usize,
    good_rows: usize,
    first_bad: Option<LineError>,
    /// Where an MCAP source stopped making sense: reported as a bad row after its last row.
    damage: Option<LineError>,
}

/// A feed source opened by path: a CSV file, or an MCAP recording's rows.
pub(crate) type FeedSource = Box<dyn BufRead + Send>;

impl FeedReader<FeedSource> {
    /// Opens a feed file: CSV, or an MCAP recording (`.mcap`) with one robot's feed.
    pub fn open(path: &Path) -> Result<Self, FeedError> {
        Self::open_robot(path, None)
    }

    /// Opens a feed file; of an MCAP recording with several robots, `robot`'s feed.
    ///
    /// An MCAP recording's rows go through the CSV reader at the feed format's six decimals
    /// (1 nm, 1 µdeg), so that every check a CSV row meets applies to them too. A recording
    /// that stops making sense before its end (cut short, damaged) gives the rows before that
    /// point, then one bad row that names the byte offset.
    pub fn open_robot(path: &Path, robot: Option<&str>) -> Result<Self, FeedError> {
        let name = path.display().to_string();
        let open_err = |source| FeedError::Open {
            path: name.clone(),
            source,
        };
        if !mcap::is_mcap(path) {
            let f = std::fs::File::open(path).map_err(open_err)?;
            return Self::new(Box::new(std::io::BufReader::new(f)), &name);
        }
        let bytes = std::fs::read(path).map_err(open_err)?;
        let feed = mcap::read_feed(&bytes, &name, robot)?;
        let cols = FeedColumns {
            joints: feed.rows.iter().any(|r| r.q.is_some()),
            joint_times: feed.rows.iter().any(|r| r.joints_t_s.is_some()),
            labels: feed.rows.iter().any(|r| r.label.is_some()),
            signals: SignalColumns::of(feed.rows.iter().map(|r| &r.signals)),
        };
        let csv = feed_bytes(&feed.meta, cols, &feed.rows);
        let mut reader = Self::new(Box::new(std::io::Cursor::new(csv)), &name)?;
        reader.damage = feed.damage.map(|d| LineError {
            source_name: name.clone(),
            line: feed.rows.len() + 1,
            column: None,
            message: format!(
                "(row {} of /{}/feed on) the MCAP file stops making sense {d}; the {} rows before it are read",
                feed.rows.len() + 1,
                feed.robot,
                feed.rows.len()
            ),
        });
        Ok(reader)
    }
}

impl<R: BufRead> FeedReader<R> {
    /// Reads the comment lines and header of a feed.
    pub fn new(input: R, source_name: &str) -> Result<Self, FeedError> {
        let table = TableReader::new(input, source_name)?;
        let header_err = |line, message: String| {
            FeedError::Table(TableError::Header(LineError {
                source_name: source_name.to_string(),
                line,
                column: None,
                message,
            }))
        };
        let comments = table.leading_comments();
        match comments.first() {
            Some((1, c)) if c == MAGIC => {}
            _ => return Err(header_err(1, format!("the first line must be '# {MAGIC}'"))),
        }
        let mut meta = FeedMeta::default();
        for (_, c) in &comments[1..] {
            if let Some((k, v)) = c.split_once(':') {
                meta.push(k.trim(), v.trim());
            }
        }
        let pose = {
            let mut p = [0; 6];
            for (i, name) in POSE_COLUMNS.iter().enumerate() {
                p[i] = table.require(name)?;
            }
            p
        };
        let q_found: Vec<Option<usize>> = JOINT_COLUMNS.iter().map(|c| table.column(c)).collect();
        let q = if q_found.iter().all(Option::is_some) {
            Some(std::array::from_fn(|i| q_found[i].unwrap()))
        } else if q_found.iter().any(Option::is_some) {
            let missing: Vec<&str> = JOINT_COLUMNS
                .iter()
                .zip(&q_found)
                .filter(|(_, f)| f.is_none())
                .map(|(c, _)| *c)
                .collect();
            return Err(FeedError::Table(table.require(missing[0]).err().unwrap()));
        } else {
            None
        };
        let cols = Columns {
            t: table.require("t_s")?,
            pose,
            q,
            q_t: table.column(JOINT_TIME_COLUMN),
            label: table.column("label"),
            fault: table.column("fault_deg"),
            signals: signals::SignalIndex::find(&table)?,
        };
        Ok(FeedReader {
            table,
            cols,
            meta,
            last_t: None,
            bad_rows: 0,
            good_rows: 0,
            first_bad: None,
            damage: None,
        })
    }

    /// The `# key: value` lines.
    pub fn meta(&self) -> &FeedMeta {
        &self.meta
    }

    /// Whether rows carry reported joint angles.
    pub fn has_joints(&self) -> bool {
        self.cols.q.is_some()
    }

    /// The kinematic model the feed declares (`# model:`), or [`DEFAULT_MODEL`].
    pub fn model_name(&self) -> &str {
        self.meta.model().unwrap_or(DEFAULT_MODEL)
    }

    /// The conversion of the feed's joint angles to the UR controller's convention (the
    /// wire's), from the model the feed declares.
    pub fn to_ur(&self) -> Result<jointwatch_kin::ToUr, FeedModelError> {
        let name = self.model_name();
        let err = |source| FeedModelError {
            source_name: self.source_name().to_string(),
            model: name.to_string(),
            source: Box::new(source),
        };
        jointwatch_kin::RobotModel::resolve(name)
            .and_then(|m| m.to_ur())
            .map_err(err)
    }

    /// Which of the controller's signal groups (torques, temperatures, payload) the feed has.
    pub fn signal_columns(&self) -> SignalColumns {
        self.cols.signals.columns()
    }

    /// Whether rows carry ground-truth labels.
    pub fn has_labels(&self) -> bool {
        self.cols.label.is_some()
    }

    /// Name of the source in messages.
    pub fn source_name(&self) -> &str {
        self.table.source_name()
    }

    /// The first bad row met, if any.
    pub fn first_bad_row(&self) -> Option<&LineError> {
        self.first_bad.as_ref()
    }

    /// Bad rows met so far.
    pub fn bad_rows(&self) -> usize {
        self.bad_rows
    }

    /// The next row: `Some(Ok)` a good row, `Some(Err(TableError::Row))` a bad one (counted;
    /// the caller decides whether to go on), `Some(Err(other))` a fatal error, `None` the end.
    pub fn next_row(&mut self) -> Option<Result<FeedRow, TableError>> {
        let Some(record) = self.table.next_record() else {
            let d = self.damage.take()?;
            self.bad_rows += 1;
            self.first_bad.get_or_insert_with(|| d.clone());
            return Some(Err(TableError::Row(d)));
        };
        let parsed = match record {
            Ok(r) => self.parse(&r),
            Err(TableError::Row(e)) => Err(e),
            Err(e) => return Some(Err(e)),
        };
        match parsed {
            Ok(row) => {
                self.last_t = Some(row.t_s);
                self.good_rows += 1;
                Some(Ok(row))
            }
            Err(e) => {
                self.bad_rows += 1;
                self.first_bad.get_or_insert_with(|| e.clone());
                Some(Err(TableError::Row(e)))
            }
        }
    }

    /// Whether what was read can stand for the feed: at least one good row, and bad rows no
    /// more than `max_bad_share` of all. Otherwise an error that names the first bad row: a
    /// run on a few of a file's rows would be a result about something else.
    pub fn check_usable(&self, max_bad_share: f64) -> Result<(), FeedError> {
        let first = self.first_bad.as_ref().map(ToString::to_string);
        check_share(
            self.source_name(),
            self.good_rows,
            self.bad_rows,
            first.as_deref(),
            max_bad_share,
        )
    }

    fn parse(&self, rec: &jointwatch_util::table::Record) -> Result<FeedRow, LineError> {
        let t = &self.table;
        let in_range = |c: usize, max: f64| -> Result<f64, LineError> {
            let v = t.number(rec, c)?;
            if v.abs() > max {
                return Err(t.error(
                    rec.line,
                    Some(&t.header()[c]),
                    format!("{v:e} is out of range (at most {max} in magnitude)"),
                ));
            }
            Ok(v)
        };
        let t_s = in_range(self.cols.t, MAX_TIME_S)?;
        if let Some(last) = self.last_t
            && t_s <= last
        {
            return Err(t.error(
                rec.line,
                Some("t_s"),
                format!("time {t_s} does not increase (previous {last})"),
            ));
        }
        let mut pose = [0.0; 6];
        for (i, &c) in self.cols.pose.iter().enumerate() {
            pose[i] = in_range(
                c,
                if i < 3 {
                    MAX_POSITION_MM
                } else {
                    MAX_ANGLE_DEG
                },
            )?;
        }
        let q = match &self.cols.q {
            Some(cols) => {
                let mut q = [0.0; 6];
                for (i, &c) in cols.iter().enumerate() {
                    q[i] = in_range(c, MAX_ANGLE_DEG)?;
                }
                Some(q)
            }
            None => None,
        };
        let joints_t_s = match (self.cols.q_t, q) {
            (Some(c), Some(_)) => Some(in_range(c, MAX_TIME_S)?),
            _ => None,
        };
        let label = match self.cols.label {
            Some(c) => {
                let v = t.number(rec, c)?;
                if v.fract() != 0.0 || !(0.0..=6.0).contains(&v) {
                    return Err(t.error(
                        rec.line,
                        Some("label"),
                        format!("'{v}' is not a class 0..6"),
                    ));
                }
                Some(v as u8)
            }
            None => None,
        };
        let fault_deg = self
            .cols
            .fault
            .map(|c| in_range(c, MAX_ANGLE_DEG))
            .transpose()?;
        let signals = self.cols.signals.parse(t, rec)?;
        Ok(FeedRow {
            t_s,
            pose,
            q,
            joints_t_s,
            label,
            fault_deg,
            signals,
        })
    }
}

/// At least one good row, and bad rows no more than `max_bad_share` of all (see
/// [`FeedReader::check_usable`]).
fn check_share(
    source_name: &str,
    good: usize,
    bad: usize,
    first_bad: Option<&str>,
    max_bad_share: f64,
) -> Result<(), FeedError> {
    let first = first_bad.map_or_else(String::new, |e| format!("; the first: {e}"));
    let unusable = |why: String| {
        Err(FeedError::Unusable {
            source_name: source_name.to_string(),
            why,
        })
    };
    if good == 0 {
        return unusable(format!("it has no usable row ({bad} bad{first})"));
    }
    let total = good + bad;
    let share = bad as f64 / total as f64;
    if share > max_bad_share {
        return unusable(format!(
            "{bad} of its {total} rows ({:.1}%) are bad, more than the {:.1}% allowed (--max-bad-share){first}",
            100.0 * share,
            100.0 * max_bad_share,
        ));
    }
    Ok(())
}

/// A whole feed in memory.
#[derive(Debug, Clone)]
pub struct Feed {
    /// The `# key: value` lines.
    pub meta: FeedMeta,
    /// The good rows in order.
    pub rows: Vec<FeedRow>,
    /// Whether rows carry joint angles.
    pub has_joints: bool,
    /// Whether rows carry labels.
    pub has_labels: bool,
    /// Which of the controller's signal groups the feed has columns for.
    pub signals: SignalColumns,
    /// Rows skipped as bad.
    pub bad_rows: usize,
    /// The first few bad-row messages (at most 10).
    pub bad_row_examples: Vec<String>,
}

impl Feed {
    /// Whether the rows read can stand for the feed (see [`FeedReader::check_usable`]).
    pub fn check_usable(&self, source_name: &str, max_bad_share: f64) -> Result<(), FeedError> {
        check_share(
            source_name,
            self.rows.len(),
            self.bad_rows,
            self.bad_row_examples.first().map(String::as_str),
            max_bad_share,
        )
    }

    /// Reads a whole feed file.
    pub fn read(path: &Path, policy: BadRows) -> Result<Feed, FeedError> {
        Self::from_reader(FeedReader::open(path)?, policy)
    }

    /// Reads the rest of a feed from a reader.
    pub fn from_reader<R: BufRead>(
        mut r: FeedReader<R>,
        policy: BadRows,
    ) -> Result<Feed, FeedError> {
        let mut rows = Vec::new();
        let mut examples = Vec::new();
        while let Some(next) = r.next_row() {
            match next {
                Ok(row) => rows.push(row),
                Err(TableError::Row(e)) if policy == BadRows::Skip => {
                    if examples.len() < 10 {
                        examples.push(e.to_string());
                    }
                }
                Err(e) => return Err(e.into()),
            }
        }
        Ok(Feed {
            meta: r.meta().clone(),
            has_joints: r.has_joints(),
            has_labels: r.has_labels(),
            signals: r.signal_columns(),
            bad_rows: r.bad_rows(),
            bad_row_examples: examples,
            rows,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "# jointwatch feed v1\n# model: ur10\n# seed: 7\n\
        t_s,x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,label,fault_deg,extra\n\
        0.0,1,2,3,4,5,6,0,-90,90,0,0,0,0,0.0,x\n\
        0.1,1,2,3,4,5,6,0,-90,90,0,0,0,2,0.5,y\n";

    #[test]
    fn reads_a_good_feed_and_ignores_unknown_columns() {
        let f = Feed::from_reader(
            FeedReader::new(GOOD.as_bytes(), "mem").unwrap(),
            BadRows::Strict,
        )
        .unwrap();
        assert_eq!(f.meta.model(), Some("ur10"));
        assert_eq!(f.meta.get("seed"), Some("7"));
        assert_eq!(f.rows.len(), 2);
        assert_eq!(f.rows[1].label, Some(2));
        assert_eq!(f.rows[1].q.unwrap()[1], -90.0);
    }

    #[test]
    fn bad_rows_are_counted_or_stop_in_strict_mode() {
        let text = format!(
            "{GOOD}0.05,1,2,3,4,5,6,0,0,0,0,0,0,0,0,z\n0.2,1,2,nan,4,5,6,0,0,0,0,0,0,0,0,z\n0.3,1,2\n0.4,1,2,3,4,5,6,0,0,0,0,0,0,9,0,z\n0.5,1,2,3,4,5,6,0,0,0,0,0,0,0,0,z\n"
        );
        let f = Feed::from_reader(
            FeedReader::new(text.as_bytes(), "mem").unwrap(),
            BadRows::Skip,
        )
        .unwrap();
        assert_eq!((f.rows.len(), f.bad_rows), (3, 4));
        assert!(
            f.bad_row_examples[0].contains("line 7, column t_s"),
            "{:?}",
            f.bad_row_examples
        );
        assert!(f.bad_row_examples[1].contains("line 8, column z_mm"));
        assert!(f.bad_row_examples[3].contains("column label"));
        let e = Feed::from_reader(
            FeedReader::new(text.as_bytes(), "mem").unwrap(),
            BadRows::Strict,
        )
        .unwrap_err();
        assert!(e.to_string().contains("line 7"), "{e}");
    }

    #[test]
    fn header_problems_are_errors_before_any_row() {
        let no_magic = GOOD.replacen("# jointwatch feed v1\n", "", 1);
        assert!(
            FeedReader::new(no_magic.as_bytes(), "mem")
                .err()
                .unwrap()
                .to_string()
                .contains("first line")
        );
        let no_z = GOOD.replace("z_mm", "zz");
        let e = FeedReader::new(no_z.as_bytes(), "mem")
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("column z_mm") && e.contains("missing"), "{e}");
        let half_q = GOOD.replace("q3_deg", "q3");
        let e = FeedReader::new(half_q.as_bytes(), "mem")
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("q3_deg"), "{e}");
    }
}
