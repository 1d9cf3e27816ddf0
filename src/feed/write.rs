//! Writing a feed: the magic line, `# key: value` comments, the header, then rows with six
//! decimals (1e-6 mm / 1e-6 deg), so that the same data always gives the same bytes.

use std::io::Write;

use super::{FeedMeta, FeedRow, JOINT_COLUMNS, MAGIC, POSE_COLUMNS};

/// Writes feed rows to any `Write`.
pub struct FeedWriter<W: Write> {
    out: W,
    joints: bool,
    labels: bool,
    line: String,
}

impl<W: Write> FeedWriter<W> {
    /// Writes the comment lines and header. `joints` and `labels` choose the optional columns.
    pub fn new(mut out: W, meta: &FeedMeta, joints: bool, labels: bool) -> std::io::Result<Self> {
        writeln!(out, "# {MAGIC}")?;
        for (k, v) in &meta.pairs {
            writeln!(out, "# {k}: {v}")?;
        }
        let mut header = vec!["t_s"];
        header.extend(POSE_COLUMNS);
        if joints {
            header.extend(JOINT_COLUMNS);
        }
        if labels {
            header.extend(["label", "fault_deg"]);
        }
        writeln!(out, "{}", header.join(","))?;
        Ok(FeedWriter {
            out,
            joints,
            labels,
            line: String::with_capacity(256),
        })
    }

    /// Writes one row. Columns the writer was not created with are left out; a row that lacks
    /// a column the writer has is written with zeros there.
    pub fn write_row(&mut self, r: &FeedRow) -> std::io::Result<()> {
        use std::fmt::Write as _;
        self.line.clear();
        let _ = write!(self.line, "{:.6}", r.t_s);
        for v in r.pose {
            let _ = write!(self.line, ",{:.6}", no_negative_zero(v));
        }
        if self.joints {
            for v in r.q.unwrap_or([0.0; 6]) {
                let _ = write!(self.line, ",{:.6}", no_negative_zero(v));
            }
        }
        if self.labels {
            let fault = no_negative_zero(r.fault_deg.unwrap_or(0.0));
            let _ = write!(self.line, ",{},{fault:.6}", r.label.unwrap_or(0));
        }
        self.line.push('\n');
        self.out.write_all(self.line.as_bytes())
    }

    /// Flushes and returns the inner writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Values that print as zero at six decimals print as "0.000000", never "-0.000000".
fn no_negative_zero(v: f64) -> f64 {
    if v.abs() < 5e-7 { 0.0 } else { v }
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
            label: Some(3),
            fault_deg: Some(0.5),
        };
        let mut w = FeedWriter::new(Vec::new(), &meta, true, true).unwrap();
        w.write_row(&row).unwrap();
        let bytes = w.finish().unwrap();
        let f = Feed::from_reader(
            FeedReader::new(bytes.as_slice(), "mem").unwrap(),
            BadRows::Strict,
        )
        .unwrap();
        assert_eq!(f.meta, meta);
        assert_eq!(f.rows, vec![row]);
    }
}
