//! Writing a feed: the magic line, `# key: value` comments, the header, then rows with six
//! decimals (1e-6 mm / 1e-6 deg), so that the same data always gives the same bytes.

use std::io::Write;

use super::signals::{ControllerSignals, SignalColumns};
use super::{FeedMeta, FeedRow, JOINT_COLUMNS, JOINT_TIME_COLUMN, MAGIC, POSE_COLUMNS};

/// Which optional columns a feed has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FeedColumns {
    /// `q1_deg..q6_deg`.
    pub joints: bool,
    /// `joints_t_s` (the joints stamped apart from the pose).
    pub joint_times: bool,
    /// `label,fault_deg`.
    pub labels: bool,
    /// The controller's signals: torques, temperatures, payload (after the labels).
    pub signals: SignalColumns,
}

impl FeedColumns {
    /// Joints and labels, one time stamp per row: what the emulator records by default.
    pub const LABELLED: FeedColumns = FeedColumns {
        joints: true,
        joint_times: false,
        labels: true,
        signals: SignalColumns::NONE,
    };
}

/// Writes feed rows to any `Write`.
pub struct FeedWriter<W: Write> {
    out: W,
    cols: FeedColumns,
    line: String,
}

impl<W: Write> FeedWriter<W> {
    /// Writes the comment lines and the header of the chosen columns.
    pub fn new(mut out: W, meta: &FeedMeta, cols: FeedColumns) -> std::io::Result<Self> {
        writeln!(out, "# {MAGIC}")?;
        for (k, v) in &meta.pairs {
            writeln!(out, "# {k}: {v}")?;
        }
        let mut header = vec!["t_s"];
        header.extend(POSE_COLUMNS);
        if cols.joints {
            header.extend(JOINT_COLUMNS);
            if cols.joint_times {
                header.push(JOINT_TIME_COLUMN);
            }
        }
        if cols.labels {
            header.extend(["label", "fault_deg"]);
        }
        header.extend(cols.signals.names());
        writeln!(out, "{}", header.join(","))?;
        Ok(FeedWriter {
            out,
            cols,
            line: String::with_capacity(512),
        })
    }

    /// Writes one row. Columns the writer was not created with are left out; a row that lacks
    /// a column the writer has is written with zeros there (a signal group: empty cells).
    pub fn write_row(&mut self, r: &FeedRow) -> std::io::Result<()> {
        use std::fmt::Write as _;
        self.line.clear();
        let _ = write!(self.line, "{:.6}", r.t_s);
        for v in r.pose {
            let _ = write!(self.line, ",{:.6}", no_negative_zero(v));
        }
        if self.cols.joints {
            for v in r.q.unwrap_or([0.0; 6]) {
                let _ = write!(self.line, ",{:.6}", no_negative_zero(v));
            }
            if self.cols.joint_times {
                let _ = write!(self.line, ",{:.6}", r.joints_t_s.unwrap_or(r.t_s));
            }
        }
        if self.cols.labels {
            let fault = no_negative_zero(r.fault_deg.unwrap_or(0.0));
            let _ = write!(self.line, ",{},{fault:.6}", r.label.unwrap_or(0));
        }
        write_cells(&mut self.line, self.cols.signals, &r.signals);
        self.line.push('\n');
        self.out.write_all(self.line.as_bytes())
    }

    /// Flushes and returns the inner writer.
    /// Hands what is buffered to the output (to the OS, for a file): what a kill -9 loses is
    /// only what came after.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Appends the signal groups `cols` names to a row being written: six decimals, empty cells for a
/// group the row lacks.
fn write_cells(line: &mut String, cols: SignalColumns, s: &ControllerSignals) {
    use std::fmt::Write as _;
    let mut cells = |on: bool, values: Option<&[f64]>, n: usize| {
        if !on {
            return;
        }
        match values {
            Some(v) => v.iter().for_each(|x| {
                let _ = write!(line, ",{:.6}", no_negative_zero(*x));
            }),
            None => (0..n).for_each(|_| line.push(',')),
        }
    };
    cells(cols.torques, s.torques_nm.as_ref().map(|v| &v[..]), 6);
    cells(
        cols.temperatures,
        s.temperatures_c.as_ref().map(|v| &v[..]),
        6,
    );
    let payload = s
        .payload
        .map(|p| [p.mass_kg, p.cog_mm[0], p.cog_mm[1], p.cog_mm[2]]);
    cells(cols.payload, payload.as_ref().map(|v| &v[..]), 4);
}

/// Values that print as zero at six decimals print as "0.000000", never "-0.000000".
fn no_negative_zero(v: f64) -> f64 {
    if v.abs() < 5e-7 { 0.0 } else { v }
}

/// A whole feed written to memory (which cannot fail): `rows` under `meta`'s comment lines.
pub fn feed_bytes(meta: &FeedMeta, cols: FeedColumns, rows: &[FeedRow]) -> Vec<u8> {
    let mut w = FeedWriter::new(Vec::with_capacity(rows.len() * 160), meta, cols)
        .expect("writing to memory");
    for r in rows {
        w.write_row(r).expect("writing to memory");
    }
    w.finish().expect("writing to memory")
}

#[cfg(test)]
mod tests {
    use super::super::{BadRows, Feed, FeedReader};
    use super::*;

    #[test]
    fn written_feed_reads_back() {
        let mut meta = FeedMeta::default();
        meta.push("model", "ur10-paper");
        let row = FeedRow {
            t_s: 0.004,
            pose: [612.0, -256.1, 815.3, 180.0, 0.0, 90.0],
            q: Some([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]),
            joints_t_s: None,
            label: Some(3),
            fault_deg: Some(0.5),
            signals: crate::ControllerSignals::NONE,
        };
        let mut w = FeedWriter::new(Vec::new(), &meta, FeedColumns::LABELLED).unwrap();
        w.write_row(&row).unwrap();
        let bytes = w.finish().unwrap();
        let f = Feed::from_reader(
            FeedReader::new(bytes.as_slice(), "mem").unwrap(),
            BadRows::Strict,
        )
        .unwrap();
        assert_eq!(f.meta, meta);
        assert_eq!(f.rows, vec![row]);
        // With the joints' own time stamps.
        let stamped = FeedRow {
            joints_t_s: Some(0.001),
            ..row
        };
        let cols = FeedColumns {
            joint_times: true,
            ..FeedColumns::LABELLED
        };
        let mut w = FeedWriter::new(Vec::new(), &meta, cols).unwrap();
        w.write_row(&stamped).unwrap();
        let bytes = w.finish().unwrap();
        let f = Feed::from_reader(
            FeedReader::new(bytes.as_slice(), "mem").unwrap(),
            BadRows::Strict,
        )
        .unwrap();
        assert_eq!(f.rows, vec![stamped]);
    }
}
