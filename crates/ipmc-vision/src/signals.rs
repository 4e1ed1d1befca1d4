//! The drive signals recorded beside the frames: `signals.csv`.
//!
//! A lab rig that films the strip also logs, once per frame, the time, the voltage applied to
//! the strip and the current it draws. [`Signals`] holds those three columns (time in s,
//! voltage in V, current in mA) as slices the tracker can zip with its tip positions;
//! [`SignalRow`] is one row. [`Signals::read_csv`] and [`Signals::write_csv`] move them to and
//! from CSV, and [`Signals::check_frames`] checks that there is one row per frame, taken at the
//! frame's time.
//!
//! The file has a header naming at least `t_s`, `voltage_v` and `current_ma`, in any order
//! (other columns are ignored), then one row per frame; every cell is a finite number and `t_s`
//! strictly increases.
//!
//! ```
//! use ipmc_vision::signals::Signals;
//! use ipmc_vision::source::Timestamps;
//!
//! let dir = std::env::temp_dir().join(format!("ipmc-vision-doc-signals-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("signals.csv");
//!
//! // Three frames at 60 fps, driven at 1 V.
//! let frames_s = Timestamps::from_fps(60.0, 3)?;
//! let signals = Signals::from_columns(
//!     frames_s.t_s().to_vec(),
//!     vec![1.0, 1.0, 1.0],
//!     vec![12.5, 11.0, 10.2],
//! )?;
//! signals.write_csv(&path)?;
//!
//! let back = Signals::read_csv(&path)?;
//! assert_eq!(back, signals);
//! back.check_frames(&path, frames_s.t_s())?;
//! assert_eq!(back.current_ma()[1], 11.0);
//! # std::fs::remove_dir_all(&dir).unwrap();
//! # Ok::<(), ipmc_vision::Error>(())
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::csv_io::{CsvFile, check_row_count, read_timed_columns};
use crate::{Error, Result};

/// The column names of `signals.csv`, in the order [`Signals::write_csv`] writes them.
pub const SIGNAL_COLUMNS: [&str; 3] = ["t_s", "voltage_v", "current_ma"];

/// One row of `signals.csv`: the drive at one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SignalRow {
    /// Time (s).
    pub t_s: f64,
    /// Voltage applied across the strip (V).
    pub voltage_v: f64,
    /// Current drawn by the strip (mA).
    pub current_ma: f64,
}

/// The drive signals of a recording, stored as columns of equal length.
///
/// Invariant: every value is finite and `t_s` strictly increases (so a `Signals` always
/// satisfies what [`Signals::read_csv`] checks). It may be empty.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Signals {
    t_s: Vec<f64>,
    voltage_v: Vec<f64>,
    current_ma: Vec<f64>,
}

impl Signals {
    /// Builds the signals from three columns: time (s), voltage (V) and current (mA).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if the lengths differ, a value is not finite, or `t_s` does
    /// not strictly increase.
    pub fn from_columns(t_s: Vec<f64>, voltage_v: Vec<f64>, current_ma: Vec<f64>) -> Result<Self> {
        for (name, len) in [
            ("voltage_v.len()", voltage_v.len()),
            ("current_ma.len()", current_ma.len()),
        ] {
            if len != t_s.len() {
                return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name,
                    value: len as f64,
                    expected: "as many values as t_s",
                }));
            }
        }
        for (name, column) in [
            ("t_s", &t_s),
            ("voltage_v", &voltage_v),
            ("current_ma", &current_ma),
        ] {
            if let Some(&value) = column.iter().find(|v| !v.is_finite()) {
                return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name,
                    value,
                    expected: "finite values",
                }));
            }
        }
        if let Some(w) = t_s.windows(2).find(|w| w[1] <= w[0]) {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "t_s",
                value: w[1],
                expected: "strictly increasing times (s)",
            }));
        }
        Ok(Self {
            t_s,
            voltage_v,
            current_ma,
        })
    }

    /// Builds the signals from rows; the same checks as [`Signals::from_columns`].
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if a value is not finite or `t_s` does not strictly increase.
    pub fn from_rows(rows: impl IntoIterator<Item = SignalRow>) -> Result<Self> {
        let (mut t_s, mut voltage_v, mut current_ma) = (Vec::new(), Vec::new(), Vec::new());
        for row in rows {
            t_s.push(row.t_s);
            voltage_v.push(row.voltage_v);
            current_ma.push(row.current_ma);
        }
        Self::from_columns(t_s, voltage_v, current_ma)
    }

    /// Reads `signals.csv`: a header with `t_s`, `voltage_v` and `current_ma` (any order, other
    /// columns ignored), then one row per frame.
    ///
    /// # Errors
    /// [`Error::Io`] if the file cannot be read; [`Error::Csv`] naming the line (the header is
    /// line 1) for a missing column, a malformed row, a cell that is not a finite number
    /// (naming the column) or a `t_s` that does not exceed the previous one.
    pub fn read_csv(path: impl AsRef<Path>) -> Result<Self> {
        let [t_s, voltage_v, current_ma] = read_timed_columns(path.as_ref(), SIGNAL_COLUMNS)?;
        Ok(Self {
            t_s,
            voltage_v,
            current_ma,
        })
    }

    /// Writes the signals as CSV with the header `t_s,voltage_v,current_ma`; the numbers are
    /// written in their shortest form that reads back to the same `f64`.
    ///
    /// # Errors
    /// [`Error::Io`] if the file cannot be created or written.
    pub fn write_csv(&self, path: impl AsRef<Path>) -> Result<()> {
        let mut file = CsvFile::create(path.as_ref())?;
        // Serialising the struct writes the header from its field names.
        if self.is_empty() {
            file.write_record(SIGNAL_COLUMNS)?;
        }
        for row in self.rows() {
            file.serialize(row)?;
        }
        file.commit()
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Times (s), strictly increasing.
    pub fn t_s(&self) -> &[f64] {
        &self.t_s
    }

    /// Voltages across the strip (V).
    pub fn voltage_v(&self) -> &[f64] {
        &self.voltage_v
    }

    /// Currents drawn by the strip (mA).
    pub fn current_ma(&self) -> &[f64] {
        &self.current_ma
    }

    /// Row `index` (0-based), if there is one.
    pub fn row(&self, index: usize) -> Option<SignalRow> {
        Some(SignalRow {
            t_s: *self.t_s.get(index)?,
            voltage_v: *self.voltage_v.get(index)?,
            current_ma: *self.current_ma.get(index)?,
        })
    }

    /// The rows in order.
    pub fn rows(&self) -> impl ExactSizeIterator<Item = SignalRow> + '_ {
        (0..self.len()).map(|i| SignalRow {
            t_s: self.t_s[i],
            voltage_v: self.voltage_v[i],
            current_ma: self.current_ma[i],
        })
    }

    /// Checks the signals against the frames they were recorded with: one row per frame, and
    /// each row's `t_s` within a quarter of the median frame period of its frame's time
    /// (`frame_times_s`, s). With fewer than two frames there is no period and only the count is
    /// checked. `path` names the signals file in errors.
    ///
    /// Line numbers in messages count the header as line 1 and one line per row, as
    /// [`Signals::write_csv`] writes them.
    ///
    /// # Errors
    /// [`Error::FramesMismatch`] if the counts differ (“signals.csv has 599 rows for 600
    /// frames”) or naming the first row whose time is off; [`Error::InvalidParameter`] if
    /// `frame_times_s` holds a non-finite value or does not strictly increase.
    pub fn check_frames(&self, path: &Path, frame_times_s: &[f64]) -> Result<()> {
        check_row_count(path, self.len(), frame_times_s.len())?;
        let Some(period_s) = median_period_s(frame_times_s)? else {
            return Ok(());
        };
        let tolerance_s = 0.25 * period_s;
        let bad = self
            .t_s
            .iter()
            .zip(frame_times_s)
            .position(|(t, f)| (t - f).abs() > tolerance_s);
        match bad {
            None => Ok(()),
            Some(i) => Err(Error::FramesMismatch {
                path: path.to_path_buf(),
                message: format!(
                    "row {} (line {}) has t_s = {} s, but its frame (index {i}) is at {} s; \
                     the tolerance is ±{tolerance_s} s, a quarter of the median frame period",
                    i + 1,
                    i + 2,
                    self.t_s[i],
                    frame_times_s[i],
                ),
            }),
        }
    }
}

/// The median step of `t_s` (s), or `None` for fewer than two times.
fn median_period_s(t_s: &[f64]) -> Result<Option<f64>> {
    if let Some(&value) = t_s.iter().find(|v| !v.is_finite()) {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "frame_times_s",
            value,
            expected: "finite times (s)",
        }));
    }
    let mut steps: Vec<f64> = t_s.windows(2).map(|w| w[1] - w[0]).collect();
    if let Some(&value) = steps.iter().find(|&&d| d <= 0.0) {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "frame_times_s step",
            value,
            expected: "strictly increasing times (s)",
        }));
    }
    if steps.is_empty() {
        return Ok(None);
    }
    steps.sort_unstable_by(f64::total_cmp);
    let mid = steps.len() / 2;
    Ok(Some(if steps.len().is_multiple_of(2) {
        0.5 * (steps[mid - 1] + steps[mid])
    } else {
        steps[mid]
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A file path in a fresh temporary directory, removed on drop.
    struct TempFile {
        dir: PathBuf,
        path: PathBuf,
    }

    impl TempFile {
        fn new(tag: &str, contents: Option<&str>) -> Self {
            static NEXT: AtomicUsize = AtomicUsize::new(0);
            let n = NEXT.fetch_add(1, Ordering::Relaxed);
            let dir = std::env::temp_dir().join(format!(
                "ipmc-vision-test-signals-{tag}-{}-{n}",
                std::process::id()
            ));
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join("signals.csv");
            if let Some(text) = contents {
                std::fs::write(&path, text).unwrap();
            }
            Self { dir, path }
        }
    }

    impl Drop for TempFile {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }

    fn csv_err(text: &str) -> (usize, String) {
        let file = TempFile::new("err", Some(text));
        match Signals::read_csv(&file.path) {
            Err(Error::Csv {
                path,
                line,
                message,
            }) => {
                assert_eq!(path, file.path);
                (line, message)
            }
            other => panic!("expected a Csv error, got {other:?}"),
        }
    }

    fn sixty_fps(n: usize) -> Vec<f64> {
        (0..n).map(|i| i as f64 / 60.0).collect()
    }

    #[test]
    fn reads_columns_in_any_order_and_ignores_extras() {
        let file = TempFile::new(
            "order",
            Some("current_ma, note ,t_s,voltage_v\n1.5,a,0,0.5\n2.5,b,0.1,-1e-3\n"),
        );
        let s = Signals::read_csv(&file.path).unwrap();
        assert_eq!(s.t_s(), [0.0, 0.1]);
        assert_eq!(s.voltage_v(), [0.5, -1e-3]);
        assert_eq!(s.current_ma(), [1.5, 2.5]);
        assert_eq!(
            s.row(1),
            Some(SignalRow {
                t_s: 0.1,
                voltage_v: -1e-3,
                current_ma: 2.5
            })
        );
        assert_eq!(s.row(2), None);
    }

    #[test]
    fn write_read_round_trip_is_exact() {
        let t: Vec<f64> = (0..50).map(|i| i as f64 / 59.94 + 1e-9).collect();
        let v: Vec<f64> = (0..50).map(|i| (i as f64 * 0.37).sin() * 3.0).collect();
        let c: Vec<f64> = (0..50).map(|i| 1.0 / (i as f64 + 3.0) - 1e-300).collect();
        let s = Signals::from_columns(t, v, c).unwrap();
        let file = TempFile::new("roundtrip", None);
        s.write_csv(&file.path).unwrap();
        let text = std::fs::read_to_string(&file.path).unwrap();
        assert!(text.starts_with("t_s,voltage_v,current_ma\n"), "{text}");
        assert_eq!(Signals::read_csv(&file.path).unwrap(), s);

        let empty = Signals::default();
        empty.write_csv(&file.path).unwrap();
        assert_eq!(
            std::fs::read_to_string(&file.path).unwrap(),
            "t_s,voltage_v,current_ma\n"
        );
        assert!(Signals::read_csv(&file.path).unwrap().is_empty());
    }

    #[test]
    fn missing_file_is_io() {
        let file = TempFile::new("missing", None);
        assert!(matches!(
            Signals::read_csv(&file.path),
            Err(Error::Io { path, .. }) if path == file.path
        ));
    }

    #[test]
    fn unwritable_path_is_io() {
        let file = TempFile::new("unwritable", None);
        let s = Signals::default();
        // A directory cannot be created as a file.
        assert!(matches!(s.write_csv(&file.dir), Err(Error::Io { .. })));
    }

    #[test]
    fn missing_column_is_line_1() {
        let (line, message) = csv_err("t_s,voltage_v\n0,1\n");
        assert_eq!(line, 1);
        assert!(message.contains("current_ma"), "{message}");
        let (line, message) = csv_err("");
        assert_eq!(line, 1);
        assert!(message.contains("t_s"), "{message}");
    }

    #[test]
    fn non_numeric_cell_names_line_and_column() {
        let (line, message) = csv_err("t_s,voltage_v,current_ma\n0,1,2\n0.1,x,2\n");
        assert_eq!(line, 3);
        assert!(
            message.contains("voltage_v") && message.contains("\"x\""),
            "{message}"
        );
        let (line, message) = csv_err("t_s,voltage_v,current_ma\n0,1,\n");
        assert_eq!(line, 2);
        assert!(message.contains("current_ma"), "{message}");
    }

    #[test]
    fn non_finite_cells_are_rejected() {
        for cell in ["NaN", "inf", "-inf"] {
            let (line, message) =
                csv_err(&format!("t_s,voltage_v,current_ma\n0,1,2\n0.1,1,{cell}\n"));
            assert_eq!(line, 3);
            assert!(
                message.contains("current_ma") && message.contains("finite"),
                "{message}"
            );
        }
    }

    #[test]
    fn non_increasing_time_is_rejected() {
        let (line, message) = csv_err("t_s,voltage_v,current_ma\n0,1,2\n0.1,1,2\n0.1,1,2\n");
        assert_eq!(line, 4);
        assert!(
            message.contains("t_s") && message.contains("previous"),
            "{message}"
        );
        let (line, _) = csv_err("t_s,voltage_v,current_ma\n0.2,1,2\n0.1,1,2\n");
        assert_eq!(line, 3);
    }

    #[test]
    fn ragged_row_is_rejected() {
        let (line, message) = csv_err("t_s,voltage_v,current_ma\n0,1,2\n0.1,1\n");
        assert_eq!(line, 3);
        assert!(message.contains("fields"), "{message}");
    }

    #[test]
    fn from_columns_checks() {
        let ok = Signals::from_columns(vec![0.0, 1.0], vec![0.0; 2], vec![0.0; 2]).unwrap();
        assert_eq!(ok.len(), 2);
        let len = Signals::from_columns(vec![0.0, 1.0], vec![0.0; 2], vec![0.0; 3]);
        assert!(matches!(
            len,
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "current_ma.len()",
                ..
            }))
        ));
        let nan = Signals::from_columns(vec![0.0, 1.0], vec![0.0, f64::NAN], vec![0.0; 2]);
        assert!(matches!(
            nan,
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "voltage_v",
                ..
            }))
        ));
        let order = Signals::from_columns(vec![1.0, 1.0], vec![0.0; 2], vec![0.0; 2]);
        assert!(matches!(
            order,
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "t_s",
                ..
            }))
        ));
        let rows = Signals::from_rows(ok.rows()).unwrap();
        assert_eq!(rows, ok);
    }

    #[test]
    fn check_frames_accepts_matching_times() {
        let frames = sixty_fps(600);
        // Jitter well inside a quarter period.
        let t: Vec<f64> = frames
            .iter()
            .enumerate()
            .map(|(i, f)| f + if i % 2 == 0 { 0.002 } else { -0.002 })
            .collect();
        let s = Signals::from_columns(t, vec![0.0; 600], vec![0.0; 600]).unwrap();
        s.check_frames(Path::new("signals.csv"), &frames).unwrap();
    }

    #[test]
    fn check_frames_counts_rows() {
        let frames = sixty_fps(600);
        let s =
            Signals::from_columns(frames[..599].to_vec(), vec![0.0; 599], vec![0.0; 599]).unwrap();
        let err = s
            .check_frames(Path::new("/data/run1/signals.csv"), &frames)
            .unwrap_err();
        match err {
            Error::FramesMismatch { path, message } => {
                assert_eq!(path, Path::new("/data/run1/signals.csv"));
                assert_eq!(message, "signals.csv has 599 rows for 600 frames");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn check_frames_names_first_late_row() {
        let frames = sixty_fps(10);
        let mut t = frames.clone();
        t[4] += 0.005; // more than 1/240 s late
        t[7] += 0.006;
        let s = Signals::from_columns(t, vec![0.0; 10], vec![0.0; 10]).unwrap();
        match s.check_frames(Path::new("signals.csv"), &frames) {
            Err(Error::FramesMismatch { message, .. }) => {
                assert!(message.contains("row 5 (line 6)"), "{message}");
                assert!(message.contains("index 4"), "{message}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn check_frames_with_one_frame_checks_only_the_count() {
        let s = Signals::from_columns(vec![5.0], vec![0.0], vec![0.0]).unwrap();
        s.check_frames(Path::new("signals.csv"), &[0.0]).unwrap();
    }

    #[test]
    fn check_frames_rejects_bad_frame_times() {
        let s = Signals::from_columns(vec![0.0, 1.0], vec![0.0; 2], vec![0.0; 2]).unwrap();
        assert!(matches!(
            s.check_frames(Path::new("s.csv"), &[0.0, f64::NAN]),
            Err(Error::InvalidParameter(_))
        ));
        assert!(matches!(
            s.check_frames(Path::new("s.csv"), &[1.0, 0.0]),
            Err(Error::InvalidParameter(_))
        ));
    }

    #[test]
    fn median_period_is_robust_to_one_dropped_frame() {
        let t = [0.0, 1.0, 2.0, 4.0, 5.0];
        assert_eq!(median_period_s(&t).unwrap(), Some(1.0));
        assert_eq!(median_period_s(&[0.0, 1.0, 3.0, 4.0]).unwrap(), Some(1.0));
        assert_eq!(median_period_s(&[]).unwrap(), None);
    }
}
