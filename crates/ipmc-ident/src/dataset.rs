//! Recorded input/output data: loading, validation, preprocessing and splitting.
//!
//! - [`Dataset`] holds a uniformly sampled input `u` and output `y` and the sample period
//!   `ts_s`. Sample `n` is at time `n · ts_s`; every constructor checks equal lengths,
//!   finite samples, a valid period and at least [`MIN_SAMPLES`] samples.
//! - [`Dataset::from_csv_path`] and [`Dataset::from_csv_reader`] read a CSV file with a
//!   header, picking the time, input and output columns named by [`Columns`]. The time
//!   stamps must be uniformly spaced to within [`SAMPLING_TOLERANCE`] (the `_with_tolerance`
//!   variants take another tolerance).
//! - [`Dataset::remove_offset`] and [`Dataset::detrend_mean`] subtract a constant level
//!   from both signals and return it as [`Offsets`]; [`Dataset::split_at_fraction`],
//!   [`Dataset::split_at`] and [`Dataset::slice`] cut estimation and validation parts.
//!
//! ```
//! use ipmc_ident::dataset::{Columns, Dataset};
//!
//! // A step from rest, recorded at 100 Hz, with an extra column the loader ignores.
//! let mut csv = String::from("t_s,u,y,temperature_c\n");
//! for n in 0..40 {
//!     let u = if n < 10 { 0.0 } else { 2.0 };
//!     let y = 0.5 + if n < 10 { 0.0 } else { 1.0 };
//!     csv.push_str(&format!("{},{u},{y},25.0\n", n as f64 * 0.01));
//! }
//! let data = Dataset::from_csv_reader(csv.as_bytes(), &Columns::default())?;
//! assert_eq!(data.len(), 40);
//! assert!((data.ts_s() - 0.01).abs() < 1e-12);
//!
//! // Remove the initial (rest) level, then keep 3/4 for estimation.
//! let (data, offsets) = data.remove_offset();
//! assert!((offsets.y - 0.5).abs() < 1e-12);
//! let (estimation, validation) = data.split_at_fraction(0.75)?;
//! assert_eq!((estimation.len(), validation.len()), (30, 10));
//! # Ok::<(), ipmc_ident::Error>(())
//! ```

use std::io::Read;
use std::ops::{Bound, RangeBounds};
use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// The fewest samples a [`Dataset`] (and each part of a split) may hold.
///
/// Below this no model of useful order can be estimated, and a file that short is almost
/// certainly a mistake (a wrong file or a truncated recording).
pub const MIN_SAMPLES: usize = 10;

/// Default relative tolerance on the time steps of a CSV file.
///
/// Every step must be within `SAMPLING_TOLERANCE · ts` of the nominal step `ts` (the median
/// step). CSV time stamps are printed rounded, so consecutive differences are not exact
/// (`0.001` next to `0.0009999999`, a few ppm); a dropped sample, on the other hand, makes
/// one step twice as long, a 100 % deviation. 0.1 % sits between the two: it accepts
/// rounding and rejects gaps.
pub const SAMPLING_TOLERANCE: f64 = 1e-3;

/// How many initial samples [`Dataset::remove_offset`] averages (fewer if the dataset is
/// shorter).
pub const OFFSET_SAMPLES: usize = 10;

/// The names of the CSV columns to read (other columns are ignored), made by
/// [`Columns::builder`] or [`Columns::default`] (`t_s`, `u`, `y`).
///
/// ```
/// use ipmc_ident::dataset::Columns;
///
/// let columns = Columns::builder().input("volts").output("tip_mm").build()?;
/// assert_eq!((columns.time(), columns.input(), columns.output()), ("t_s", "volts", "tip_mm"));
/// // One column in two roles is refused when the names are built, before any file is read.
/// assert!(Columns::builder().output("u").build().is_err());
/// # Ok::<(), ipmc_ident::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Columns {
    time: String,
    input: String,
    output: String,
}

/// The settings of a [`Columns`]: plain setters, checked by [`ColumnsBuilder::build`].
#[derive(Debug, Clone)]
pub struct ColumnsBuilder(Columns);

impl ColumnsBuilder {
    /// The time column, in seconds (default `t_s`).
    pub fn time(mut self, name: impl Into<String>) -> Self {
        self.0.time = name.into();
        self
    }

    /// The input column (default `u`).
    pub fn input(mut self, name: impl Into<String>) -> Self {
        self.0.input = name.into();
        self
    }

    /// The output column (default `y`).
    pub fn output(mut self, name: impl Into<String>) -> Self {
        self.0.output = name.into();
        self
    }

    /// Checks the names.
    ///
    /// # Errors
    /// [`Error::SameColumn`] if two roles name one column.
    pub fn build(self) -> Result<Columns> {
        let c = self.0;
        let roles = [
            ("time", &c.time),
            ("input", &c.input),
            ("output", &c.output),
        ];
        for (i, &(first, a)) in roles.iter().enumerate() {
            if let Some(&(second, _)) = roles[i + 1..].iter().find(|&&(_, b)| b == a) {
                return Err(Error::SameColumn {
                    first,
                    second,
                    name: a.clone(),
                });
            }
        }
        Ok(c)
    }
}

impl Columns {
    /// The default names (`t_s`, `u`, `y`), to change with the builder's setters.
    pub fn builder() -> ColumnsBuilder {
        ColumnsBuilder(Self {
            time: "t_s".to_owned(),
            input: "u".to_owned(),
            output: "y".to_owned(),
        })
    }

    /// The time column, in seconds.
    pub fn time(&self) -> &str {
        &self.time
    }

    /// The input column.
    pub fn input(&self) -> &str {
        &self.input
    }

    /// The output column.
    pub fn output(&self) -> &str {
        &self.output
    }
}

impl Default for Columns {
    /// `t_s`, `u`, `y`.
    fn default() -> Self {
        Self::builder().0
    }
}

/// The constant levels removed by [`Dataset::remove_offset`] or [`Dataset::detrend_mean`].
///
/// Add them back to map a model's output to the original units: `y = y_model + offsets.y`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Offsets {
    /// The level subtracted from the input.
    pub u: f64,
    /// The level subtracted from the output.
    pub y: f64,
}

/// A uniformly sampled input/output record.
///
/// Sample `n` of [`u`](Self::u) and [`y`](Self::y) is at time `n · ts_s`. When the data come
/// from a file, its first time stamp is taken as `t = 0` whatever its value: identification
/// assumes the system is at rest at the start (or that the initial level is removed, see
/// [`remove_offset`](Self::remove_offset)), and making sure of that is the user's
/// responsibility.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    u: Vec<f64>,
    y: Vec<f64>,
    ts_s: f64,
}

impl Dataset {
    /// Builds a dataset from an input, an output and a sample period in seconds.
    ///
    /// # Errors
    ///
    /// - [`Error::LengthMismatch`] if `u` and `y` differ in length;
    /// - [`Error::Plant`] (`InvalidSamplePeriod`) if `ts_s` is not finite and > 0;
    /// - [`Error::NonFiniteSample`] naming the column (`"u"` or `"y"`) and index of the first
    ///   NaN or infinite sample;
    /// - [`Error::TooFewSamples`] if there are fewer than [`MIN_SAMPLES`] samples.
    pub fn new(u: Vec<f64>, y: Vec<f64>, ts_s: f64) -> Result<Self> {
        if u.len() != y.len() {
            return Err(Error::LengthMismatch {
                u_len: u.len(),
                y_len: y.len(),
            });
        }
        if !(ts_s.is_finite() && ts_s > 0.0) {
            return Err(ipmc_plant::Error::InvalidSamplePeriod { ts_s }.into());
        }
        check_finite("u", &u)?;
        check_finite("y", &y)?;
        if u.len() < MIN_SAMPLES {
            return Err(Error::TooFewSamples {
                what: "a dataset",
                needed: MIN_SAMPLES,
                got: u.len(),
            });
        }
        Ok(Self { u, y, ts_s })
    }

    /// Reads a CSV file with the default [`SAMPLING_TOLERANCE`]; see
    /// [`from_csv_reader`](Self::from_csv_reader) for the format and the errors.
    ///
    /// # Errors
    ///
    /// [`Error::Io`] naming the path if the file cannot be opened or read (for example, it
    /// does not exist), and every error of [`from_csv_reader`](Self::from_csv_reader).
    pub fn from_csv_path(path: impl AsRef<Path>, columns: &Columns) -> Result<Self> {
        Self::from_csv_path_with_tolerance(path, columns, SAMPLING_TOLERANCE)
    }

    /// Like [`from_csv_path`](Self::from_csv_path) with a relative sampling tolerance other
    /// than [`SAMPLING_TOLERANCE`].
    ///
    /// # Errors
    ///
    /// As [`from_csv_path`](Self::from_csv_path), and [`Error::InvalidParameter`] if
    /// `sampling_tolerance` is not in (0, 1).
    pub fn from_csv_path_with_tolerance(
        path: impl AsRef<Path>,
        columns: &Columns,
        sampling_tolerance: f64,
    ) -> Result<Self> {
        let path = path.as_ref();
        let file = std::fs::File::open(path).map_err(|e| Error::Io {
            path: path.to_path_buf(),
            source: e.into(),
        })?;
        read_csv(file, columns, sampling_tolerance, path)
    }

    /// Reads CSV text with the default [`SAMPLING_TOLERANCE`].
    ///
    /// The first record is the header. The columns named by `columns` are read (others are
    /// ignored); leading and trailing whitespace in headers and cells is trimmed. The time
    /// column must be uniformly spaced: the sample period is the median step, and every step
    /// must lie within `SAMPLING_TOLERANCE` of it, relatively. The dataset's
    /// [`ts_s`](Self::ts_s) is the whole span divided by the number of steps, which averages
    /// out the rounding of the printed time stamps.
    ///
    /// # Errors
    ///
    /// - [`Error::MissingColumn`] if a requested column is not in the header;
    /// - [`Error::OutputIsInput`] if the output equals the input at every sample (one signal
    ///   under two names: there is no response to fit);
    /// - [`Error::Csv`] with the 1-based file line (the header is line 1) and the column for a
    ///   cell that is not a number (the message quotes the text), and with an empty column
    ///   name for a malformed record (a wrong number of fields, invalid UTF-8);
    /// - [`Error::NonFiniteSample`] for a `nan` or `inf` cell (Rust parses those as floats),
    ///   with column `"t_s"`, `"u"` or `"y"` and the sample index, which is the file line − 2
    ///   when the file has no blank lines;
    /// - [`Error::TooFewSamples`] if there are fewer than [`MIN_SAMPLES`] records;
    /// - [`Error::NonUniformSampling`] at the first step that is not positive or is off the
    ///   median step by more than the tolerance (a dropped or repeated sample, time going
    ///   backwards);
    /// - [`Error::Io`] (with the path `<reader>`) if reading fails.
    pub fn from_csv_reader(reader: impl Read, columns: &Columns) -> Result<Self> {
        Self::from_csv_reader_with_tolerance(reader, columns, SAMPLING_TOLERANCE)
    }

    /// Like [`from_csv_reader`](Self::from_csv_reader) with a relative sampling tolerance
    /// other than [`SAMPLING_TOLERANCE`] (e.g. a looser one for a logger with timing jitter).
    ///
    /// # Errors
    ///
    /// As [`from_csv_reader`](Self::from_csv_reader), and [`Error::InvalidParameter`] if
    /// `sampling_tolerance` is not in (0, 1).
    pub fn from_csv_reader_with_tolerance(
        reader: impl Read,
        columns: &Columns,
        sampling_tolerance: f64,
    ) -> Result<Self> {
        read_csv(reader, columns, sampling_tolerance, Path::new("<reader>"))
    }

    /// The input samples.
    pub fn u(&self) -> &[f64] {
        &self.u
    }

    /// The output samples.
    pub fn y(&self) -> &[f64] {
        &self.y
    }

    /// The sample period in seconds.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }

    /// The number of samples (at least [`MIN_SAMPLES`]).
    pub fn len(&self) -> usize {
        self.u.len()
    }

    /// Always `false`: a dataset holds at least [`MIN_SAMPLES`] samples.
    pub fn is_empty(&self) -> bool {
        self.u.is_empty()
    }

    /// The time covered, `len · ts_s` in seconds: the last sample is at `(len − 1) · ts_s`
    /// and, held for one period, ends at `len · ts_s`.
    pub fn duration_s(&self) -> f64 {
        self.len() as f64 * self.ts_s
    }

    /// Subtracts the initial level of each signal: the mean of the first
    /// `min(OFFSET_SAMPLES, len)` samples ([`OFFSET_SAMPLES`] = 10).
    ///
    /// For a step experiment from rest this is the right level to remove, not the mean: a
    /// linear model simulated from zero initial state must see zero input and output before
    /// the step, while the mean of a step response lies somewhere between the two levels.
    /// Averaging a few samples rather than taking the first one alone reduces the effect of
    /// measurement noise.
    pub fn remove_offset(&self) -> (Dataset, Offsets) {
        let k = OFFSET_SAMPLES.min(self.len());
        let offsets = Offsets {
            u: mean(&self.u[..k]),
            y: mean(&self.y[..k]),
        };
        (self.shifted(offsets), offsets)
    }

    /// Subtracts the mean of each signal, the usual choice for a stationary experiment
    /// (a PRBS or a sweep around an operating point). For a step from rest use
    /// [`remove_offset`](Self::remove_offset) instead.
    pub fn detrend_mean(&self) -> (Dataset, Offsets) {
        let offsets = Offsets {
            u: mean(&self.u),
            y: mean(&self.y),
        };
        (self.shifted(offsets), offsets)
    }

    /// Splits into an estimation part (the first `round(fraction · len)` samples) and a
    /// validation part (the rest).
    ///
    /// # Errors
    ///
    /// [`Error::InvalidParameter`] if `fraction` is not in (0, 1), and
    /// [`Error::TooFewSamples`] if either part would hold fewer than [`MIN_SAMPLES`] samples.
    pub fn split_at_fraction(&self, fraction: f64) -> Result<(Dataset, Dataset)> {
        if !(fraction.is_finite() && fraction > 0.0 && fraction < 1.0) {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "fraction",
                value: fraction,
                expected: "a value in (0, 1), the share of samples used for estimation",
            }));
        }
        // fraction is in (0, 1), so the product is in [0, len]: the cast cannot wrap.
        let index = (fraction * self.len() as f64).round() as usize;
        self.split_at(index)
    }

    /// Splits into samples `..index` (estimation) and `index..` (validation). The second part
    /// keeps the sample period; its time restarts at 0.
    ///
    /// # Errors
    ///
    /// [`Error::TooFewSamples`] if either part would hold fewer than [`MIN_SAMPLES`] samples
    /// (including `index > len`).
    pub fn split_at(&self, index: usize) -> Result<(Dataset, Dataset)> {
        if index < MIN_SAMPLES {
            return Err(Error::TooFewSamples {
                what: "the estimation part of a split",
                needed: MIN_SAMPLES,
                got: index,
            });
        }
        let rest = self.len().saturating_sub(index);
        if rest < MIN_SAMPLES {
            return Err(Error::TooFewSamples {
                what: "the validation part of a split",
                needed: MIN_SAMPLES,
                got: rest,
            });
        }
        Ok((self.part(0, index), self.part(index, self.len())))
    }

    /// The samples in `range` (any range of sample indices: `100..`, `..500`, `100..=499`)
    /// as a new dataset; its time restarts at 0.
    ///
    /// # Errors
    ///
    /// [`Error::InvalidParameter`] if the range runs past the end or starts after it ends,
    /// and [`Error::TooFewSamples`] if it holds fewer than [`MIN_SAMPLES`] samples.
    pub fn slice(&self, range: impl RangeBounds<usize>) -> Result<Dataset> {
        let start = match range.start_bound() {
            Bound::Included(&s) => s,
            Bound::Excluded(&s) => s.saturating_add(1),
            Bound::Unbounded => 0,
        };
        let end = match range.end_bound() {
            Bound::Included(&e) => e.saturating_add(1),
            Bound::Excluded(&e) => e,
            Bound::Unbounded => self.len(),
        };
        if end > self.len() {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "slice end (sample index)",
                value: end as f64,
                expected: "an exclusive end <= the number of samples",
            }));
        }
        if start > end {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "slice start (sample index)",
                value: start as f64,
                expected: "a start <= the end of the range",
            }));
        }
        if end - start < MIN_SAMPLES {
            return Err(Error::TooFewSamples {
                what: "a dataset",
                needed: MIN_SAMPLES,
                got: end - start,
            });
        }
        Ok(self.part(start, end))
    }

    /// Samples `start..end`; the caller has checked the bounds and the length.
    fn part(&self, start: usize, end: usize) -> Dataset {
        Dataset {
            u: self.u[start..end].to_vec(),
            y: self.y[start..end].to_vec(),
            ts_s: self.ts_s,
        }
    }

    /// The dataset with `offsets` subtracted.
    fn shifted(&self, offsets: Offsets) -> Dataset {
        Dataset {
            u: self.u.iter().map(|v| v - offsets.u).collect(),
            y: self.y.iter().map(|v| v - offsets.y).collect(),
            ts_s: self.ts_s,
        }
    }
}

/// The arithmetic mean; `values` is not empty.
fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len() as f64
}

/// Names the first non-finite value of `values`.
fn check_finite(column: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Error::NonFiniteSample {
            column,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

/// Maps a `csv` error to the crate's error; `line` is used when `csv` knows no position.
fn csv_error(err: csv::Error, source: &Path, line: usize) -> Error {
    let line = err
        .position()
        .map_or(line, |p| usize::try_from(p.line()).unwrap_or(usize::MAX));
    match err.into_kind() {
        csv::ErrorKind::Io(e) => Error::Io {
            path: PathBuf::from(source),
            source: e.into(),
        },
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => Error::Csv {
            line,
            column: String::new(),
            message: format!("malformed record: {len} fields, but the header has {expected_len}"),
        },
        csv::ErrorKind::Utf8 { err, .. } => Error::Csv {
            line,
            column: String::new(),
            message: format!("invalid UTF-8: {err}"),
        },
        other => Error::Csv {
            line,
            column: String::new(),
            message: format!("{other:?}"),
        },
    }
}

/// Reads and validates a CSV; `source` names it in I/O errors.
fn read_csv(
    reader: impl Read,
    columns: &Columns,
    sampling_tolerance: f64,
    source: &Path,
) -> Result<Dataset> {
    if !(sampling_tolerance.is_finite() && sampling_tolerance > 0.0 && sampling_tolerance < 1.0) {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "sampling_tolerance",
            value: sampling_tolerance,
            expected: "a relative tolerance in (0, 1)",
        }));
    }
    let (t, u, y) = read_columns(reader, columns, source)?;
    let ts_s = check_uniform(&t, sampling_tolerance)?;
    check_output_is_not_input(columns, &u, &y)?;
    Dataset::new(u, y, ts_s)
}

/// [`Error::OutputIsInput`] if `y` repeats `u` sample for sample: checked after everything
/// else about a file, so that a file with another fault is named for that one.
fn check_output_is_not_input(columns: &Columns, u: &[f64], y: &[f64]) -> Result<()> {
    if u == y {
        return Err(Error::OutputIsInput {
            input: columns.input.clone(),
            output: columns.output.clone(),
        });
    }
    Ok(())
}

/// The time, input and output columns of a CSV, at least [`MIN_SAMPLES`] rows, all finite.
fn read_columns(
    reader: impl Read,
    columns: &Columns,
    source: &Path,
) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_reader(ipmc_plant::text::LineLimited::with_default_limit(reader));
    let header = rdr.headers().map_err(|e| csv_error(e, source, 1))?.clone();
    let find = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| Error::MissingColumn {
                name: name.to_owned(),
                available: header.iter().map(str::to_owned).collect(),
            })
    };
    // (index in the record, name for messages, name in NonFiniteSample)
    let wanted = [
        (find(&columns.time)?, columns.time.as_str(), "t_s"),
        (find(&columns.input)?, columns.input.as_str(), "u"),
        (find(&columns.output)?, columns.output.as_str(), "y"),
    ];

    let (mut t, mut u, mut y) = (Vec::new(), Vec::new(), Vec::new());
    let mut record = csv::StringRecord::new();
    loop {
        let index = t.len();
        // Without a position from `csv`, assume no blank lines: sample n is on line n + 2.
        let fallback_line = index + 2;
        match rdr.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => return Err(csv_error(e, source, fallback_line)),
        }
        let line = record.position().map_or(fallback_line, |p| {
            usize::try_from(p.line()).unwrap_or(usize::MAX)
        });
        let mut values = [0.0; 3];
        for (value, &(col, name, short)) in values.iter_mut().zip(&wanted) {
            // `flexible` is off, so every record has the header's field count.
            let text = record.get(col).unwrap_or("");
            *value = text.parse::<f64>().map_err(|_| Error::Csv {
                line,
                column: name.to_owned(),
                message: format!("cannot parse {text:?} as a number"),
            })?;
            if !value.is_finite() {
                return Err(Error::NonFiniteSample {
                    column: short,
                    index,
                    value: *value,
                });
            }
        }
        t.push(values[0]);
        u.push(values[1]);
        y.push(values[2]);
    }

    if t.len() < MIN_SAMPLES {
        return Err(Error::TooFewSamples {
            what: "a dataset",
            needed: MIN_SAMPLES,
            got: t.len(),
        });
    }
    Ok((t, u, y))
}

/// A recording at its own sample times, uniform or not (a camera's time stamps with dropped
/// frames): what [`crate::greybox`] fits. The input `u[k]` is held from `t_s[k]` to
/// `t_s[k + 1]` (a zero-order hold, as a DAC drives the strip).
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    t_s: Vec<f64>,
    u: Vec<f64>,
    y: Vec<f64>,
}

impl Recording {
    /// A recording from its columns.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`]; [`Error::TooFewSamples`] below [`MIN_SAMPLES`];
    /// [`Error::NonFiniteSample`]; [`Error::NonUniformSampling`] naming the first time stamp
    /// that does not increase (its `expected_s` is 0: any increase would do).
    pub fn new(t_s: Vec<f64>, u: Vec<f64>, y: Vec<f64>) -> Result<Self> {
        for (len, name) in [(u.len(), "u"), (y.len(), "y")] {
            if len != t_s.len() {
                return Err(Error::LengthMismatch {
                    u_len: if name == "u" { len } else { u.len() },
                    y_len: if name == "y" { len } else { t_s.len() },
                });
            }
        }
        if t_s.len() < MIN_SAMPLES {
            return Err(Error::TooFewSamples {
                what: "a recording",
                needed: MIN_SAMPLES,
                got: t_s.len(),
            });
        }
        check_stamped(&[("t_s", &t_s), ("u", &u), ("y", &y)])?;
        Ok(Self { t_s, u, y })
    }

    /// Reads `t_s,u,y` (names from `columns`) from a CSV file; the times may be uneven.
    ///
    /// # Errors
    /// As [`Dataset::from_csv_path`], without the uniform-sampling check; those of
    /// [`Recording::new`].
    pub fn from_csv_path(path: impl AsRef<Path>, columns: &Columns) -> Result<Self> {
        let path = path.as_ref();
        let file = std::fs::File::open(path).map_err(|e| Error::Io {
            path: path.to_path_buf(),
            source: e.into(),
        })?;
        let (t, u, y) = read_columns(file, columns, path)?;
        let rec = Self::new(t, u, y)?;
        check_output_is_not_input(columns, &rec.u, &rec.y)?;
        Ok(rec)
    }

    /// Reads `t_s,u,y` (names from `columns`) from CSV text, front to back once (a pipe or a
    /// FIFO as well as a file); the times may be uneven.
    ///
    /// # Errors
    /// As [`Dataset::from_csv_reader`], without the uniform-sampling check; those of
    /// [`Recording::new`].
    pub fn from_csv_reader(reader: impl Read, columns: &Columns) -> Result<Self> {
        let (t, u, y) = read_columns(reader, columns, Path::new("<reader>"))?;
        let rec = Self::new(t, u, y)?;
        check_output_is_not_input(columns, &rec.u, &rec.y)?;
        Ok(rec)
    }

    /// A uniformly sampled dataset as a recording (`t = k·ts`).
    pub fn from_dataset(data: &Dataset) -> Self {
        let ts = data.ts_s();
        Self {
            t_s: (0..data.len()).map(|k| k as f64 * ts).collect(),
            u: data.u().to_vec(),
            y: data.y().to_vec(),
        }
    }

    /// The sample times (s), strictly increasing.
    pub fn t_s(&self) -> &[f64] {
        &self.t_s
    }

    /// The input.
    pub fn u(&self) -> &[f64] {
        &self.u
    }

    /// The output.
    pub fn y(&self) -> &[f64] {
        &self.y
    }

    /// Samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// The output, to rewrite in place (the EM of [`crate::greybox`] reuses one recording):
    /// check it with [`Recording::check_y`] after.
    pub(crate) fn y_mut(&mut self) -> &mut [f64] {
        &mut self.y
    }

    /// [`Error::NonFiniteSample`] for an output value that is not finite.
    pub(crate) fn check_y(&self) -> Result<()> {
        check_finite("y", &self.y)
    }

    /// Never true (a recording has at least [`MIN_SAMPLES`]).
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }
}

/// Checks that the time stamps `t` (at least two, all finite) are uniformly spaced and
/// returns the sample period: the span over the number of steps.
fn check_uniform(t: &[f64], tolerance: f64) -> Result<f64> {
    let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let mid = steps.len() / 2;
    let (_, &mut upper, _) = steps.select_nth_unstable_by(mid, f64::total_cmp);
    let expected_s = if steps.len().is_multiple_of(2) {
        // The lower middle is the largest of the elements before `mid`.
        let lower = steps[..mid]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lower + upper)
    } else {
        upper
    };
    for (i, w) in t.windows(2).enumerate() {
        let dt_s = w[1] - w[0];
        if dt_s <= 0.0 || (dt_s - expected_s).abs() > tolerance * expected_s.abs() {
            return Err(Error::NonUniformSampling {
                index: i + 1,
                t_s: w[1],
                dt_s,
                expected_s,
            });
        }
    }
    // Every step is within the tolerance of a positive median, so the span is positive.
    Ok((t[t.len() - 1] - t[0]) / (t.len() - 1) as f64)
}

/// Checks columns stamped by the first (`t_s`): every value finite, the stamps strictly
/// increasing (lengths are the caller's). What a recording, and a simulation at a
/// recording's times, needs.
///
/// # Errors
/// [`Error::NonFiniteSample`]; [`Error::NonUniformSampling`] naming the first time stamp that
/// does not increase (its `expected_s` is 0: any increase would do).
pub(crate) fn check_stamped(columns: &[(&'static str, &[f64])]) -> Result<()> {
    for &(column, v) in columns {
        check_finite(column, v)?;
    }
    let t_s = columns.first().map_or(&[][..], |c| c.1);
    if let Some(k) = t_s.windows(2).position(|w| w[1] <= w[0]) {
        return Err(Error::NonUniformSampling {
            index: k + 1,
            t_s: t_s[k + 1],
            dt_s: t_s[k + 1] - t_s[k],
            expected_s: 0.0,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::{assert_abs_diff_eq, assert_relative_eq};

    const OE_PRBS7: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/oe_prbs7.csv");
    const SWEEP_STEP: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/ipmc_sweep_step.csv"
    );

    /// A valid CSV with `n` rows at ts = 0.1 s.
    fn good_csv(n: usize) -> String {
        let mut s = String::from("t_s,u,y\n");
        for i in 0..n {
            s.push_str(&format!(
                "{},{},{}\n",
                i as f64 * 0.1,
                i % 3,
                0.5 * i as f64
            ));
        }
        s
    }

    fn read(text: &str) -> Result<Dataset> {
        Dataset::from_csv_reader(text.as_bytes(), &Columns::default())
    }

    /// The good CSV with line `line` (1-based, header = 1) replaced.
    fn with_line(n: usize, line: usize, replacement: &str) -> String {
        good_csv(n)
            .lines()
            .enumerate()
            .map(|(i, l)| if i + 1 == line { replacement } else { l })
            .collect::<Vec<_>>()
            .join("\n")
    }

    #[test]
    fn loads_oe_prbs7() {
        let d = Dataset::from_csv_path(OE_PRBS7, &Columns::default()).unwrap();
        assert_eq!(d.len(), 500);
        assert!(!d.is_empty());
        assert_relative_eq!(d.ts_s(), 1.0, max_relative = 1e-12);
        assert_relative_eq!(d.duration_s(), 500.0, max_relative = 1e-12);
        assert_abs_diff_eq!(d.u()[0], -1.0);
        assert_abs_diff_eq!(d.y()[1], -0.4276769136, epsilon = 1e-15);
    }

    #[test]
    fn loads_sweep_with_rounded_time_stamps() {
        let d = Dataset::from_csv_path(SWEEP_STEP, &Columns::default()).unwrap();
        assert_eq!(d.len(), 20000);
        assert_relative_eq!(d.ts_s(), 0.001, max_relative = 1e-9);
        assert_relative_eq!(d.duration_s(), 20.0, max_relative = 1e-9);
        assert_eq!(d.u().len(), d.y().len());
    }

    #[test]
    fn custom_columns_whitespace_and_extra_columns() {
        let mut s = String::from(" time , extra , volts , mm \n");
        for i in 0..12 {
            s.push_str(&format!(
                "  {} , x , {} ,{}  \n",
                i as f64 * 0.5,
                i,
                -(i as f64)
            ));
        }
        let columns = Columns::builder()
            .time("time")
            .input("volts")
            .output("mm")
            .build()
            .unwrap();
        let d = Dataset::from_csv_reader(s.as_bytes(), &columns).unwrap();
        assert_eq!(d.len(), 12);
        assert_relative_eq!(d.ts_s(), 0.5);
        assert_abs_diff_eq!(d.u()[11], 11.0);
        assert_abs_diff_eq!(d.y()[11], -11.0);
    }

    #[test]
    fn a_column_in_two_roles_or_an_output_that_is_the_input_is_refused() {
        let result = Columns::builder().output("u").build();
        assert!(
            matches!(&result, Err(Error::SameColumn { first: "input", second: "output", name }) if name == "u"),
            "{result:?}"
        );
        let result = Columns::builder().input("t_s").build();
        assert!(
            matches!(&result, Err(Error::SameColumn { first: "time", second: "input", name }) if name == "t_s"),
            "{result:?}"
        );
        let mut twice = String::from("t_s,u,y\n");
        for i in 0..12 {
            twice.push_str(&format!("{},{},{}\n", i as f64 * 0.5, i % 3, i % 3));
        }
        assert!(matches!(read(&twice), Err(Error::OutputIsInput { .. })));
        assert!(matches!(
            Recording::from_csv_reader(twice.as_bytes(), &Columns::default()),
            Err(Error::OutputIsInput { .. })
        ));
        // Another fault of the file is named first.
        let mut late = twice.clone();
        late.push_str("100,1,1\n");
        assert!(matches!(read(&late), Err(Error::NonUniformSampling { .. })));
    }

    #[test]
    fn first_time_stamp_is_taken_as_zero() {
        let mut s = String::from("t_s,u,y\n");
        for i in 0..10 {
            s.push_str(&format!("{},{i},{}\n", 100.0 + i as f64 * 0.25, 2 * i));
        }
        let d = read(&s).unwrap();
        assert_relative_eq!(d.ts_s(), 0.25, max_relative = 1e-12);
        assert_relative_eq!(d.duration_s(), 2.5, max_relative = 1e-12);
    }

    #[test]
    fn missing_column() {
        let s = good_csv(12).replacen("t_s,u,y", "time,u,y", 1);
        match read(&s) {
            Err(Error::MissingColumn { name, available }) => {
                assert_eq!(name, "t_s");
                assert_eq!(available, ["time", "u", "y"]);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_line_without_end_is_refused_not_buffered() {
        // `/dev/zero` as a recording: 2 MiB and no newline.
        let zeros = vec![0u8; 2 << 20];
        let err = Dataset::from_csv_reader(&zeros[..], &Columns::default()).unwrap_err();
        assert!(err.to_string().contains("line longer than"), "{err}");
        let mut long = good_csv(12);
        long.push_str(&"7".repeat(2 << 20));
        let err = read(&long).unwrap_err();
        assert!(err.to_string().contains("line longer than"), "{err}");
    }

    #[test]
    fn non_numeric_cell_names_line_and_column() {
        let s = with_line(12, 5, "0.3,abc,1.5");
        let err = read(&s).unwrap_err();
        assert_eq!(
            err,
            Error::Csv {
                line: 5,
                column: "u".into(),
                message: "cannot parse \"abc\" as a number".into(),
            }
        );
        assert!(err.to_string().contains("line 5"));
        assert!(err.to_string().contains("abc"));
    }

    #[test]
    fn empty_cell_is_not_a_number() {
        let s = with_line(12, 3, "0.1,1,");
        assert!(matches!(
            read(&s),
            Err(Error::Csv { line: 3, ref column, .. }) if column == "y"
        ));
    }

    #[test]
    fn nan_cell() {
        let s = with_line(12, 4, "0.2,2,NaN");
        match read(&s) {
            Err(Error::NonFiniteSample {
                column,
                index,
                value,
            }) => {
                assert_eq!((column, index), ("y", 2));
                assert!(value.is_nan());
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn inf_cell() {
        let s = with_line(12, 7, "0.5,inf,2.5");
        assert!(matches!(
            read(&s),
            Err(Error::NonFiniteSample { column: "u", index: 5, value }) if value.is_infinite()
        ));
        let s = with_line(12, 7, "-infinity,1,2.5");
        assert!(matches!(
            read(&s),
            Err(Error::NonFiniteSample {
                column: "t_s",
                index: 5,
                ..
            })
        ));
    }

    #[test]
    fn dropped_row_is_non_uniform() {
        let text = good_csv(20);
        let mut lines: Vec<&str> = text.lines().collect();
        lines.remove(8); // the row of sample 7 (t = 0.7)
        let s = lines.join("\n");
        match read(&s) {
            Err(Error::NonUniformSampling {
                index,
                t_s,
                dt_s,
                expected_s,
            }) => {
                assert_eq!(index, 7);
                assert_relative_eq!(t_s, 0.8, max_relative = 1e-12);
                assert_relative_eq!(dt_s, 0.2, max_relative = 1e-9);
                assert_relative_eq!(expected_s, 0.1, max_relative = 1e-9);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn decreasing_time_is_non_uniform() {
        let s = with_line(12, 6, "0.25,1,2");
        assert!(matches!(
            read(&s),
            Err(Error::NonUniformSampling { index: 4, dt_s, .. }) if dt_s < 0.0
        ));
        // Time running backwards throughout.
        let mut s = String::from("t_s,u,y\n");
        for i in 0..12 {
            s.push_str(&format!("{},0,0\n", -(i as f64)));
        }
        assert!(matches!(
            read(&s),
            Err(Error::NonUniformSampling { index: 1, .. })
        ));
    }

    #[test]
    fn tolerance_accepts_rounding_and_is_adjustable() {
        // Jitter of 0.5 % on one step: rejected by default, accepted with 1 %.
        let s = with_line(12, 6, "0.4005,1,2");
        assert!(matches!(
            read(&s),
            Err(Error::NonUniformSampling { index: 4, .. })
        ));
        let d = Dataset::from_csv_reader_with_tolerance(s.as_bytes(), &Columns::default(), 0.01)
            .unwrap();
        assert_relative_eq!(d.ts_s(), 0.1, max_relative = 1e-9);
        for bad in [0.0, -0.1, 1.0, f64::NAN] {
            assert!(matches!(
                Dataset::from_csv_reader_with_tolerance(s.as_bytes(), &Columns::default(), bad),
                Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name: "sampling_tolerance",
                    ..
                }))
            ));
        }
    }

    #[test]
    fn too_few_samples() {
        assert_eq!(
            read(&good_csv(9)),
            Err(Error::TooFewSamples {
                what: "a dataset",
                needed: MIN_SAMPLES,
                got: 9
            })
        );
        assert!(matches!(
            read("t_s,u,y\n"),
            Err(Error::TooFewSamples { got: 0, .. })
        ));
        assert!(matches!(
            Dataset::new(vec![0.0; 3], vec![0.0; 3], 1.0),
            Err(Error::TooFewSamples { got: 3, .. })
        ));
    }

    #[test]
    fn empty_input_has_no_columns() {
        assert!(matches!(
            read(""),
            Err(Error::MissingColumn { ref available, .. }) if available.is_empty()
        ));
    }

    #[test]
    fn length_mismatch() {
        assert_eq!(
            Dataset::new(vec![0.0; 12], vec![0.0; 11], 1.0),
            Err(Error::LengthMismatch {
                u_len: 12,
                y_len: 11
            })
        );
    }

    #[test]
    fn new_rejects_bad_period_and_non_finite() {
        for ts_s in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                Dataset::new(vec![0.0; 12], vec![0.0; 12], ts_s),
                Err(Error::Plant {
                    source: ipmc_plant::Error::InvalidSamplePeriod { .. }
                })
            ));
        }
        let mut y = vec![0.0; 12];
        y[4] = f64::NEG_INFINITY;
        assert!(matches!(
            Dataset::new(vec![0.0; 12], y, 1.0),
            Err(Error::NonFiniteSample {
                column: "y",
                index: 4,
                ..
            })
        ));
    }

    #[test]
    fn nonexistent_path_names_the_path() {
        let missing = "/nonexistent/ipmc/recording.csv";
        let err = Dataset::from_csv_path(missing, &Columns::default()).unwrap_err();
        assert!(matches!(err, Error::Io { ref path, .. } if path == Path::new(missing)));
        let text = err.to_string();
        assert!(text.contains(missing), "{text}");
        assert!(text.to_lowercase().contains("no such file"), "{text}");
    }

    #[test]
    fn malformed_record() {
        let s = with_line(12, 6, "0.4,1,2,3");
        match read(&s) {
            Err(Error::Csv {
                line,
                column,
                message,
            }) => {
                assert_eq!(line, 6);
                assert!(column.is_empty());
                assert!(message.contains("malformed"), "{message}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn remove_offset_uses_initial_level() {
        let u: Vec<f64> = (0..30).map(|n| if n < 15 { 1.0 } else { 3.0 }).collect();
        let y: Vec<f64> = (0..30).map(|n| if n < 15 { -2.0 } else { 5.0 }).collect();
        let d = Dataset::new(u, y, 0.01).unwrap();
        let (r, offsets) = d.remove_offset();
        assert_abs_diff_eq!(offsets.u, 1.0);
        assert_abs_diff_eq!(offsets.y, -2.0);
        assert_abs_diff_eq!(r.u()[0], 0.0);
        assert_abs_diff_eq!(r.y()[29], 7.0);
        assert_relative_eq!(r.ts_s(), 0.01);

        let (m, offsets) = d.detrend_mean();
        assert_abs_diff_eq!(offsets.u, 2.0, epsilon = 1e-12);
        assert_abs_diff_eq!(offsets.y, 1.5, epsilon = 1e-12);
        assert_abs_diff_eq!(m.u().iter().sum::<f64>(), 0.0, epsilon = 1e-12);
        assert_abs_diff_eq!(m.y().iter().sum::<f64>(), 0.0, epsilon = 1e-12);
    }

    #[test]
    fn splits_and_slices() {
        let d = Dataset::from_csv_path(OE_PRBS7, &Columns::default()).unwrap();
        let (e, v) = d.split_at_fraction(0.7).unwrap();
        assert_eq!((e.len(), v.len()), (350, 150));
        assert_abs_diff_eq!(v.y()[0], d.y()[350]);
        let (e, v) = d.split_at(490).unwrap();
        assert_eq!((e.len(), v.len()), (490, 10));
        let s = d.slice(100..200).unwrap();
        assert_eq!(s.len(), 100);
        assert_abs_diff_eq!(s.u()[0], d.u()[100]);
        assert_eq!(d.slice(..).unwrap(), d);
        assert_eq!(d.slice(490..=499).unwrap().len(), 10);
        assert!(matches!(d.slice(0..501), Err(Error::InvalidParameter(_))));
        assert!(matches!(
            d.slice((Bound::Included(300), Bound::Excluded(200))),
            Err(Error::InvalidParameter(_))
        ));
        assert!(matches!(
            d.slice(0..9),
            Err(Error::TooFewSamples { got: 9, .. })
        ));
    }

    #[test]
    fn bad_split_fraction() {
        let d = Dataset::from_csv_path(OE_PRBS7, &Columns::default()).unwrap();
        for f in [0.0, 1.0, -0.5, 1.5, f64::NAN] {
            assert!(matches!(
                d.split_at_fraction(f),
                Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name: "fraction",
                    ..
                }))
            ));
        }
        // Valid fraction, but one part too short.
        assert!(matches!(
            d.split_at_fraction(0.99),
            Err(Error::TooFewSamples { got: 5, .. })
        ));
        assert!(matches!(
            d.split_at(5),
            Err(Error::TooFewSamples { got: 5, .. })
        ));
        assert!(matches!(
            d.split_at(1000),
            Err(Error::TooFewSamples { got: 0, .. })
        ));
    }
}
