//! CSV outputs: one row type per file, written by [`csv::Writer`] into an [`Out`] (standard
//! output, or a file renamed into place only when finished).
//!
//! Numbers are written as [`Num`] prints them (shortest round-trip form, exponent outside
//! 1e-5..1e9), the form these files have always had; an absent value is an empty field.

use std::path::{Path, PathBuf};

use ipmc::plant::Num;
use serde::{Serialize, Serializer};

use crate::CliError;
use crate::files::{Out, open_out};

/// A number in a CSV field, written as [`Num`] writes it (it parses back to the same `f64`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CsvNum(pub(crate) f64);

impl Serialize for CsvNum {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&Num(self.0))
    }
}

impl From<f64> for CsvNum {
    fn from(v: f64) -> Self {
        CsvNum(v)
    }
}

/// A row of one CSV file: its fields, in order, named as the header's columns.
pub(crate) trait CsvRow: Serialize {
    /// The header line's columns: the field names of the row type (checked by the tests).
    const HEADER: &'static [&'static str];
}

/// A CSV file being written: the header first (even with no rows), then one line per row.
pub(crate) struct CsvOut {
    writer: csv::Writer<Out>,
    path: PathBuf,
}

impl CsvOut {
    /// Opens `path` (`-`: standard output) and writes `R`'s header.
    pub(crate) fn create<R: CsvRow>(path: &Path) -> Result<Self, CliError> {
        let out = open_out(path)?;
        // The header is written here from `R::HEADER`, so that a file with no rows still has
        // one; `csv` would write it only before the first serialized row.
        let mut writer = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(out);
        let path = path.to_path_buf();
        writer
            .write_record(R::HEADER)
            .map_err(|e| csv_error(&path, &e))?;
        Ok(Self { writer, path })
    }

    /// Writes one row.
    pub(crate) fn row<R: CsvRow>(&mut self, row: &R) -> Result<(), CliError> {
        self.writer
            .serialize(row)
            .map_err(|e| csv_error(&self.path, &e))
    }

    /// Writes one row; the error is the cause alone (for errors that name the path
    /// themselves).
    pub(crate) fn row_or_cause<R: CsvRow>(&mut self, row: &R) -> Result<(), String> {
        self.writer.serialize(row).map_err(|e| cause(&e))
    }

    /// Flushes and renames the finished file into place (see [`Out::finish`]).
    pub(crate) fn finish(self) -> Result<(), CliError> {
        let path = self.path;
        let out = self
            .writer
            .into_inner()
            .map_err(|e| CliError::Message(format!("{}: {}", path.display(), e.error())))?;
        out.finish()
    }
}

/// `path: cause` for a write error.
fn csv_error(path: &Path, e: &csv::Error) -> CliError {
    CliError::Message(format!("{}: {}", path.display(), cause(e)))
}

/// What went wrong: the I/O error itself (a full disk, a closed pipe), or `csv`'s message.
fn cause(e: &csv::Error) -> String {
    match e.kind() {
        csv::ErrorKind::Io(io) => io.to_string(),
        _ => e.to_string(),
    }
}

/// `Err` naming `what` and `cause` unless every value is finite: nothing non-finite reaches
/// a CSV file.
pub(crate) fn check_all_finite(what: &str, values: &[f64], cause: &str) -> Result<(), CliError> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(CliError::Message(format!(
            "{what}[{i}] = {} is not finite: {cause}",
            Num(values[i])
        ))),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The header `csv` derives from `row`'s field names, to compare with `R::HEADER`.
    pub(crate) fn serde_header<R: CsvRow>(row: &R) -> Vec<String> {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(row).unwrap();
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        let header = text.lines().next().unwrap().to_string();
        header.split(',').map(str::to_string).collect()
    }

    /// Writes `rows` as the CLI does (header from `R::HEADER`) into a string.
    pub(crate) fn to_text<R: CsvRow>(rows: &[R]) -> String {
        let mut w = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(Vec::new());
        w.write_record(R::HEADER).unwrap();
        for r in rows {
            w.serialize(r).unwrap();
        }
        String::from_utf8(w.into_inner().unwrap()).unwrap()
    }

    #[test]
    fn numbers_are_written_as_num_and_round_trip() {
        #[derive(Serialize)]
        struct Row {
            a: CsvNum,
            b: Option<CsvNum>,
        }
        impl CsvRow for Row {
            const HEADER: &'static [&'static str] = &["a", "b"];
        }
        let values = [0.1 + 0.2, 1.0, 2e7, 1e-7, -3.5e12, 0.0, 1.0 / 3.0];
        let rows: Vec<Row> = values
            .iter()
            .map(|&v| Row {
                a: CsvNum(v),
                b: None,
            })
            .collect();
        let text = to_text(&rows);
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("a,b"));
        for (&v, line) in values.iter().zip(lines) {
            assert_eq!(line, format!("{},", Num(v)));
            let back: f64 = line.trim_end_matches(',').parse().unwrap();
            assert_eq!(back.to_bits(), v.to_bits());
        }
        assert_eq!(serde_header(&rows[0]), Row::HEADER);
    }
}
