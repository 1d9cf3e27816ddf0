//! Numeric CSV tables as jointwatch reads them: `#` comment lines, one header line, columns
//! found by name in any order, and errors that name the source, line and column. The leading
//! comments (a feed's `# model:` and the like) and the header are read here; the rows by the
//! `csv` crate, through a bound on the line length so that no input can grow memory without
//! limit.

use std::io::{BufRead, Read};

/// A problem with one line of a table.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{source_name}: line {line}{}: {message}", column.as_ref().map(|c| format!(", column {c}")).unwrap_or_default())]
pub struct LineError {
    /// File name or `stdin`.
    pub source_name: String,
    /// 1-based line number in the source.
    pub line: usize,
    /// The column concerned, where there is one.
    pub column: Option<String>,
    /// What is wrong.
    pub message: String,
}

/// Errors before any row is read, or I/O errors while reading.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// Reading failed.
    #[error("{source_name}: {source}")]
    Io {
        /// File name or `stdin`.
        source_name: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The header is missing or malformed, or a required column is absent.
    #[error(transparent)]
    Header(LineError),
    /// A data line is malformed (the rest of the table may still be readable).
    #[error(transparent)]
    Row(LineError),
    /// A line is longer than `MAX_LINE`: not a table (reading stops there).
    #[error(transparent)]
    TooLong(LineError),
}

/// The longest line a table may have, bytes (a feed row is about 200).
pub(crate) const MAX_LINE: usize = 64 * 1024;

/// Why a leading line could not be read.
enum LineFault {
    Io(std::io::Error),
    /// Longer than [`MAX_LINE`].
    TooLong,
    /// Not UTF-8 from this byte (0-based) of the line on.
    NotText(usize),
}

/// Reads one line into `buf` (cleared first), at most [`MAX_LINE`] bytes of it; `Ok(None)` at
/// the end.
fn read_line<R: BufRead>(input: &mut R, buf: &mut String) -> Result<Option<()>, LineFault> {
    buf.clear();
    let mut bytes = std::mem::take(buf).into_bytes();
    let n = input
        .by_ref()
        .take(MAX_LINE as u64 + 1)
        .read_until(b'\n', &mut bytes)
        .map_err(LineFault::Io)?;
    if n == 0 {
        return Ok(None);
    }
    *buf =
        String::from_utf8(bytes).map_err(|e| LineFault::NotText(e.utf8_error().valid_up_to()))?;
    if n > MAX_LINE && !buf.ends_with('\n') {
        return Err(LineFault::TooLong);
    }
    Ok(Some(()))
}

fn too_long(source_name: &str, line: usize) -> TableError {
    TableError::TooLong(LineError {
        source_name: source_name.to_string(),
        line,
        column: None,
        message: format!("is longer than {} KiB: not a table", MAX_LINE / 1024),
    })
}

/// One data line, split into trimmed fields.
#[derive(Debug, Clone)]
pub struct Record {
    /// 1-based line number.
    pub line: usize,
    fields: csv::StringRecord,
}

impl Record {
    /// Field `i` (trimmed).
    pub fn field(&self, i: usize) -> &str {
        self.fields.get(i).unwrap_or("")
    }
}

/// The rows' byte stream, cut off with an error at a line longer than [`MAX_LINE`], noting
/// where its lines start (the `csv` reader's own line count skips comment and blank lines).
struct LineBound<R> {
    inner: R,
    /// Bytes since the last newline.
    run: usize,
    /// Bytes passed on.
    passed: u64,
    /// Offsets of the newlines passed on and not yet behind the current record (at most a
    /// `csv` buffer's worth).
    newlines: std::collections::VecDeque<u64>,
    /// Newlines behind the current record.
    lines_before: usize,
}

impl<R> LineBound<R> {
    /// The 1-based line (of the rows' stream) that byte `offset` is on.
    fn line_of(&mut self, offset: u64) -> usize {
        while self.newlines.front().is_some_and(|&n| n < offset) {
            self.newlines.pop_front();
            self.lines_before += 1;
        }
        self.lines_before + 1
    }

    /// The line after every newline passed on.
    fn next_line(&self) -> usize {
        self.lines_before + self.newlines.len() + 1
    }
}

/// The marker of a cut-off line inside the `io::Error` the `csv` reader passes on.
#[derive(Debug, thiserror::Error)]
#[error("line too long")]
struct LineTooLong;

impl<R: BufRead> std::io::Read for LineBound<R> {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        let avail = self.inner.fill_buf()?;
        let mut n = avail.len().min(out.len());
        for (i, &b) in avail[..n].iter().enumerate() {
            if b == b'\n' {
                self.run = 0;
                self.newlines.push_back(self.passed + i as u64);
            } else {
                self.run += 1;
                if self.run > MAX_LINE {
                    if i == 0 {
                        return Err(std::io::Error::new(
                            std::io::ErrorKind::InvalidData,
                            LineTooLong,
                        ));
                    }
                    // What came before the long line still reaches the reader.
                    n = i;
                    break;
                }
            }
        }
        out[..n].copy_from_slice(&avail[..n]);
        self.inner.consume(n);
        self.passed += n as u64;
        Ok(n)
    }
}

/// Reads a table line by line.
pub struct TableReader<R> {
    /// The header line, then the rest of the input.
    rows: csv::Reader<LineBound<std::io::Chain<std::io::Cursor<Vec<u8>>, R>>>,
    source_name: String,
    header: Vec<String>,
    header_line: usize,
    comments: Vec<(usize, String)>,
    record: csv::StringRecord,
    /// Set once a fatal error was returned: nothing follows it.
    done: bool,
}

impl<R: BufRead> TableReader<R> {
    /// Reads the leading comment lines and the header.
    // Long (80 lines): one read over the comment lines, then the header with the same line count
    // and buffer; each error case is a few lines of its own message
    pub fn new(mut input: R, source_name: &str) -> Result<Self, TableError> {
        let mut line = 0;
        let mut comments = Vec::new();
        let mut buf = String::new();
        let io = |source| TableError::Io {
            source_name: source_name.to_string(),
            source,
        };
        loop {
            let read = match read_line(&mut input, &mut buf) {
                Ok(r) => r,
                Err(LineFault::Io(e)) => return Err(io(e)),
                Err(LineFault::TooLong) => return Err(too_long(source_name, line + 1)),
                Err(LineFault::NotText(at)) => {
                    return Err(TableError::Header(LineError {
                        source_name: source_name.to_string(),
                        line: line + 1,
                        column: None,
                        message: format!("is not UTF-8 text (from byte {}): not a table", at + 1),
                    }));
                }
            };
            if read.is_none() {
                return Err(TableError::Header(LineError {
                    source_name: source_name.to_string(),
                    line: line + 1,
                    column: None,
                    message: "no header line (the file is empty or holds only comments)".into(),
                }));
            }
            line += 1;
            let text = buf.trim_end_matches(['\n', '\r']);
            if let Some(c) = text.strip_prefix('#') {
                comments.push((line, c.trim().to_string()));
            } else if !text.trim().is_empty() {
                break;
            }
        }
        // One `csv` reader for the header line and the rows after it (building one is most of
        // the cost of a small table).
        let mut rows = csv_reader(LineBound {
            inner: std::io::Cursor::new(buf.into_bytes()).chain(input),
            run: 0,
            passed: 0,
            newlines: std::collections::VecDeque::new(),
            lines_before: 0,
        });
        let mut record = csv::StringRecord::new();
        let header: Vec<String> = match rows.read_record(&mut record) {
            Ok(true) => record.iter().map(str::to_string).collect(),
            _ => {
                return Err(TableError::Header(LineError {
                    source_name: source_name.to_string(),
                    line,
                    column: None,
                    message: "the header is not a line of UTF-8 column names".into(),
                }));
            }
        };
        let mut seen = std::collections::HashSet::new();
        for h in &header {
            if h.is_empty() || !seen.insert(h.clone()) {
                return Err(TableError::Header(LineError {
                    source_name: source_name.to_string(),
                    line,
                    column: Some(h.clone()),
                    message: "header has an empty or repeated column name".into(),
                }));
            }
        }
        Ok(TableReader {
            rows,
            source_name: source_name.to_string(),
            header,
            header_line: line,
            comments,
            record,
            done: false,
        })
    }

    /// Name of the source, as used in errors.
    pub fn source_name(&self) -> &str {
        &self.source_name
    }

    /// The header's column names.
    pub fn header(&self) -> &[String] {
        &self.header
    }

    /// Comment lines before the header (without the `#`), with their line numbers.
    pub fn leading_comments(&self) -> &[(usize, String)] {
        &self.comments
    }

    /// Index of a column by name.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// Index of a column that must be there.
    pub fn require(&self, name: &str) -> Result<usize, TableError> {
        self.column(name).ok_or_else(|| {
            TableError::Header(LineError {
                source_name: self.source_name.clone(),
                line: self.header_line,
                column: Some(name.to_string()),
                message: format!(
                    "required column is missing (header has: {})",
                    self.header.join(",")
                ),
            })
        })
    }

    /// An error about a line and column of this table.
    pub fn error(
        &self,
        line: usize,
        column: Option<&str>,
        message: impl Into<String>,
    ) -> LineError {
        LineError {
            source_name: self.source_name.clone(),
            line,
            column: column.map(str::to_string),
            message: message.into(),
        }
    }

    /// The next data line; comment and blank lines are skipped. A line with the wrong number of
    /// fields is returned as an error.
    pub fn next_record(&mut self) -> Option<Result<Record, TableError>> {
        while !self.done {
            let read = self.rows.read_record(&mut self.record);
            let line = self.line_just_read();
            match read {
                Ok(false) => self.done = true,
                Ok(true) => {
                    // A line of blanks only.
                    if self.record.len() == 1 && self.record[0].is_empty() {
                        continue;
                    }
                    if self.record.len() != self.header.len() {
                        let e = self.error(
                            line,
                            None,
                            format!(
                                "has {} fields, the header has {}",
                                self.record.len(),
                                self.header.len()
                            ),
                        );
                        return Some(Err(TableError::Row(e)));
                    }
                    return Some(Ok(Record {
                        line,
                        fields: self.record.clone(),
                    }));
                }
                Err(e) => return Some(Err(self.read_error(e))),
            }
        }
        None
    }

    /// The line the record just read ends on: the reader is just past it (a record's own
    /// position is where the previous one ended, before any comment or blank line).
    fn line_just_read(&mut self) -> usize {
        let end = self.rows.position().byte().saturating_sub(1);
        self.header_line - 1 + self.rows.get_mut().line_of(end)
    }

    /// A reading error: a row that is not text (the next can be read), or the input cannot be
    /// read further.
    fn read_error(&mut self, e: csv::Error) -> TableError {
        self.done = !matches!(e.kind(), csv::ErrorKind::Utf8 { .. });
        let line = self.header_line - 1 + self.rows.get_ref().next_line();
        match e.into_kind() {
            csv::ErrorKind::Io(source) => {
                if source
                    .get_ref()
                    .is_some_and(|inner| inner.is::<LineTooLong>())
                {
                    too_long(&self.source_name, line)
                } else {
                    TableError::Io {
                        source_name: self.source_name.clone(),
                        source,
                    }
                }
            }
            csv::ErrorKind::Utf8 { err, .. } => TableError::Row(LineError {
                source_name: self.source_name.clone(),
                line: self.line_just_read(),
                column: None,
                message: format!("is not UTF-8 text ({err})"),
            }),
            other => TableError::Io {
                source_name: self.source_name.clone(),
                source: std::io::Error::other(format!("{other:?}")),
            },
        }
    }

    /// Parses field `col` of `rec` as a finite number.
    pub fn number(&self, rec: &Record, col: usize) -> Result<f64, LineError> {
        let text = rec.field(col);
        let name = &self.header[col];
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(self.error(
                rec.line,
                Some(name),
                format!("'{text}' is not a finite number"),
            )),
            Err(_) => Err(self.error(
                rec.line,
                Some(name),
                format!("cannot parse '{text}' as a number"),
            )),
        }
    }
}

/// The `csv` reader for rows (and the header line): `#` comments skipped, fields trimmed, rows
/// of any length (checked against the header here, with the line named).
fn csv_reader<I: std::io::Read>(input: I) -> csv::Reader<I> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(input)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_comments_header_rows_and_names_bad_fields() {
        let text = "# a: b\n\nx,y\n1,2\n# mid\n3,oops\n4\n";
        let mut t = TableReader::new(text.as_bytes(), "mem").unwrap();
        assert_eq!(t.leading_comments(), &[(1, "a: b".to_string())]);
        assert_eq!(t.column("y"), Some(1));
        let r = t.next_record().unwrap().unwrap();
        assert_eq!((r.line, t.number(&r, 1).unwrap()), (4, 2.0));
        let r = t.next_record().unwrap().unwrap();
        let e = t.number(&r, 1).unwrap_err().to_string();
        assert_eq!(e, "mem: line 6, column y: cannot parse 'oops' as a number");
        let e = t.next_record().unwrap().unwrap_err().to_string();
        assert!(e.contains("line 7") && e.contains("1 fields"), "{e}");
        assert!(t.next_record().is_none());
        let e = t.require("z").err().unwrap().to_string();
        assert!(e.contains("column z"), "{e}");
    }

    #[test]
    fn an_endless_line_stops_the_reading_with_an_error() {
        // A header that never ends (as /dev/zero), and a row that is far too long.
        let zeros = std::io::BufReader::new(std::io::repeat(0));
        let e = TableReader::new(zeros, "/dev/zero").err().unwrap();
        assert!(matches!(e, TableError::TooLong(_)), "{e}");
        assert!(e.to_string().contains("/dev/zero: line 1"), "{e}");
        let text = format!("x\n1\n{}\n2\n", "9".repeat(MAX_LINE + 10));
        let mut t = TableReader::new(text.as_bytes(), "mem").unwrap();
        assert!(t.next_record().unwrap().is_ok());
        let e = t.next_record().unwrap().unwrap_err();
        assert!(
            matches!(e, TableError::TooLong(_)) && e.to_string().contains("line 3"),
            "{e}"
        );
    }

    #[test]
    fn blank_and_crlf_lines_quotes_and_a_row_that_is_not_text() {
        let mut bytes = b"# c\r\nx , y\r\n\r\n1,2\r\n   \r\n\"3\", 4\r\n".to_vec();
        bytes.extend_from_slice(b"5,\xff\n6,7\n");
        let mut t = TableReader::new(&bytes[..], "mem").unwrap();
        assert_eq!(t.header(), ["x", "y"]);
        let mut got = Vec::new();
        while let Some(r) = t.next_record() {
            got.push(match r {
                Ok(rec) => format!(
                    "{}:{}+{}",
                    rec.line,
                    t.number(&rec, 0).unwrap(),
                    t.number(&rec, 1).unwrap()
                ),
                Err(e) => e.to_string(),
            });
        }
        assert_eq!(
            got,
            [
                "4:1+2",
                "6:3+4",
                "mem: line 7: is not UTF-8 text (invalid utf-8: invalid UTF-8 in field 1 near byte index 0)",
                "8:6+7"
            ]
        );
    }

    #[test]
    fn empty_input_and_nan_are_errors() {
        assert!(TableReader::new("# only\n".as_bytes(), "mem").is_err());
        let mut t = TableReader::new("x\nNaN\n".as_bytes(), "mem").unwrap();
        let r = t.next_record().unwrap().unwrap();
        assert!(t.number(&r, 0).unwrap_err().message.contains("finite"));
    }
}
