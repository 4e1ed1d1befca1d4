//! The crate's CSV reading and writing, in one place: `signals.csv` ([`crate::signals`]), the
//! timestamps file ([`crate::source::Timestamps`]) and the ground truth
//! ([`crate::synth::write_truth_csv`]) all go through these helpers.
//!
//! - [`open`]: a `csv` reader over a file whose lines are limited to
//!   [`ipmc_plant::text::MAX_LINE_BYTES`], so a file without newlines cannot fill memory;
//! - [`column`]: the index of a named column in the header, or a typed error listing the header;
//! - [`cell`]: a cell parsed, or [`Error::Csv`] naming the file and the line;
//! - [`read_timed_columns`]: named columns as finite numbers, the first a strictly increasing
//!   time, with errors naming the file, the line and the column;
//! - [`check_row_count`]: “name has N rows for M frames”;
//! - [`CsvFile`]: rows written through an [`AtomicFile`], renamed into place on commit.
//!
//! Line numbers count the header as line 1.

use std::fs::File;
use std::path::{Path, PathBuf};

use ipmc_plant::text::LineLimited;

use crate::atomic::AtomicFile;
use crate::error::io_error;
use crate::{Error, Result};

/// A `csv` reader over a line-limited file.
pub(crate) type Reader = csv::Reader<LineLimited<File>>;

/// Opens `path` for reading with `builder`'s settings, lines limited to
/// [`ipmc_plant::text::MAX_LINE_BYTES`] (a longer line fails the read as an I/O error).
///
/// # Errors
/// [`Error::Io`] naming `path` if it cannot be opened.
pub(crate) fn open(path: &Path, builder: &csv::ReaderBuilder) -> Result<Reader> {
    let file = File::open(path).map_err(|e| io_error(path, e))?;
    Ok(builder.from_reader(LineLimited::with_default_limit(file)))
}

/// [`Error::Csv`] naming `path` and `line`.
pub(crate) fn error(path: &Path, line: usize, message: String) -> Error {
    Error::Csv {
        path: path.to_path_buf(),
        line,
        message,
    }
}

/// `other(err)` unless `err` is an I/O error, which becomes [`Error::Io`] naming `path`.
pub(crate) fn io_or(
    err: csv::Error,
    path: &Path,
    other: impl FnOnce(csv::Error) -> Error,
) -> Error {
    if err.is_io_error() {
        io_error(path, err.into())
    } else {
        other(err)
    }
}

/// Maps a `csv` read error to the crate's error: [`Error::Io`] for an I/O error, else
/// [`Error::Csv`] at the error's line (`line` when `csv` knows no position).
pub(crate) fn read_error(err: csv::Error, path: &Path, line: usize) -> Error {
    let line = err
        .position()
        .map_or(line, |p| usize::try_from(p.line()).unwrap_or(usize::MAX));
    let path = PathBuf::from(path);
    let message = match err.into_kind() {
        csv::ErrorKind::Io(e) => return io_error(path, e),
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => format!("malformed row: {len} fields, but the header has {expected_len}"),
        csv::ErrorKind::Utf8 { err, .. } => format!("invalid UTF-8: {err}"),
        other => format!("{other:?}"),
    };
    Error::Csv {
        path,
        line,
        message,
    }
}

/// The index of the column `name` in `header` (line 1 of `path`).
///
/// # Errors
/// [`Error::Csv`] at line 1 naming the missing column and the header's columns.
pub(crate) fn column(path: &Path, header: &csv::StringRecord, name: &str) -> Result<usize> {
    header.iter().position(|h| h == name).ok_or_else(|| {
        error(
            path,
            1,
            if header.iter().all(str::is_empty) {
                format!("missing column {name}: the header is empty")
            } else {
                format!(
                    "missing column {name} (the header has: {})",
                    header.iter().collect::<Vec<_>>().join(", ")
                )
            },
        )
    })
}

/// `text` (a cell on `line` of `path`) parsed as a `T`.
///
/// # Errors
/// [`Error::Csv`] naming `path` and `line` with the message `what()` if it does not parse.
pub(crate) fn cell<T: std::str::FromStr>(
    path: &Path,
    line: usize,
    text: &str,
    what: impl FnOnce() -> String,
) -> Result<T> {
    text.parse().map_err(|_| error(path, line, what()))
}

/// Reads the columns `names` of the CSV at `path` (header first, cells trimmed, other columns
/// ignored) as finite numbers; the first column is a time (s) that must strictly increase.
/// Shared by `signals.csv` and the timestamps file.
///
/// # Errors
/// [`Error::Io`] if the file cannot be read; [`Error::Csv`] naming the line for a missing
/// column, a malformed row, a cell that is not a finite number (naming the column) or a time
/// that does not exceed the previous one.
pub(crate) fn read_timed_columns<const N: usize>(
    path: &Path,
    names: [&'static str; N],
) -> Result<[Vec<f64>; N]> {
    let mut reader = open(
        path,
        csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All),
    )?;
    let header = reader
        .headers()
        .map_err(|e| read_error(e, path, 1))?
        .clone();
    let mut index = [0_usize; N];
    for (slot, name) in index.iter_mut().zip(names) {
        *slot = column(path, &header, name)?;
    }

    let mut columns: [Vec<f64>; N] = std::array::from_fn(|_| Vec::new());
    let mut record = csv::StringRecord::new();
    loop {
        // Without a position from `csv`, assume one line per row.
        let fallback_line = columns[0].len() + 2;
        match reader.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => return Err(read_error(e, path, fallback_line)),
        }
        let line = record.position().map_or(fallback_line, |p| {
            usize::try_from(p.line()).unwrap_or(usize::MAX)
        });
        for (k, (&col, name)) in index.iter().zip(names).enumerate() {
            // `flexible` is off, so every record has the header's field count.
            let text = record.get(col).unwrap_or("");
            let value: f64 = cell(path, line, text, || {
                format!("column {name}: cannot parse {text:?} as a number")
            })?;
            if !value.is_finite() {
                return Err(error(
                    path,
                    line,
                    format!("column {name}: {text:?} is not a finite number"),
                ));
            }
            if k == 0
                && let Some(&previous) = columns[0].last()
                && value <= previous
            {
                return Err(error(
                    path,
                    line,
                    format!(
                        "column {name}: {value} s is not greater than the previous row's \
                         {previous} s"
                    ),
                ));
            }
            columns[k].push(value);
        }
    }
    Ok(columns)
}

/// `Err(FramesMismatch)` “name has N rows for M frames” unless the counts agree.
pub(crate) fn check_row_count(path: &Path, rows: usize, frames: usize) -> Result<()> {
    if rows == frames {
        return Ok(());
    }
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    Err(Error::FramesMismatch {
        path: path.to_path_buf(),
        message: format!("{name} has {rows} rows for {frames} frames"),
    })
}

/// A CSV being written through an [`AtomicFile`]: the target appears, complete, on
/// [`CsvFile::commit`]; dropped uncommitted, it is left as it was.
pub(crate) struct CsvFile {
    path: PathBuf,
    writer: csv::Writer<AtomicFile>,
}

impl CsvFile {
    /// Starts writing `path` (the `csv` crate's default settings: `,`, `\n`, quoting only
    /// where needed).
    ///
    /// # Errors
    /// As [`AtomicFile::create`].
    pub(crate) fn create(path: &Path) -> Result<Self> {
        let file = AtomicFile::create(path)?;
        Ok(Self {
            path: path.to_path_buf(),
            writer: csv::Writer::from_writer(file),
        })
    }

    /// [`Error::Io`] naming the target for a `csv` write error.
    fn write_error(&self, err: csv::Error) -> Error {
        io_error(&self.path, err.into())
    }

    /// Writes one record (a header or a row of cells).
    ///
    /// # Errors
    /// [`Error::Io`] naming the target if it cannot be written.
    pub(crate) fn write_record<I, T>(&mut self, record: I) -> Result<()>
    where
        I: IntoIterator<Item = T>,
        T: AsRef<[u8]>,
    {
        self.writer
            .write_record(record)
            .map_err(|e| self.write_error(e))
    }

    /// Writes one row serialised by `serde` (the header, from the field names, before the
    /// first).
    ///
    /// # Errors
    /// [`Error::Io`] naming the target if it cannot be written.
    pub(crate) fn serialize(&mut self, row: impl serde::Serialize) -> Result<()> {
        self.writer.serialize(row).map_err(|e| self.write_error(e))
    }

    /// Flushes the rows and renames the file over its target.
    ///
    /// # Errors
    /// [`Error::Io`] naming the target if it cannot be written or renamed.
    pub(crate) fn commit(self) -> Result<()> {
        let path = self.path;
        self.writer
            .into_inner()
            .map_err(|e| io_error(&path, e.into_error()))?
            .commit()
    }
}
