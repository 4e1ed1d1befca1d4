//! The one error type of `ipmc-ident`.

use std::path::PathBuf;

/// Everything that can go wrong in `ipmc-ident`. Every variant names the offending file, line,
/// column, sample or parameter, so that a caller can report it without guessing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An error from the plant layer (an invalid model or parameter).
    #[error(transparent)]
    Plant {
        /// The underlying `ipmc-plant` error.
        #[from]
        source: ipmc_plant::Error,
    },
    /// A file could not be opened or read. Displays as the path and the operating system's
    /// message; the `io::Error` is the `source()`.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error (the operating system's).
        #[source]
        source: ipmc_plant::IoError,
    },
    /// A required column is not in the CSV header.
    #[error("column {name:?} not found; the header has {available:?}")]
    MissingColumn {
        /// The column asked for.
        name: String,
        /// The columns the header has.
        available: Vec<String>,
    },
    /// A CSV cell could not be read as a number, or a record is malformed.
    #[error("line {line}, column {column:?}: {message}")]
    Csv {
        /// 1-based line in the file (the header is line 1).
        line: usize,
        /// The column name (empty for a malformed record).
        column: String,
        /// What is wrong, including the offending text.
        message: String,
    },
    /// A sample is NaN or infinite.
    #[error("{column}[{index}] is not finite ({})", ipmc_plant::Num(*value))]
    NonFiniteSample {
        /// `"u"`, `"y"` or `"t_s"`.
        column: &'static str,
        /// 0-based sample index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// Input and output have different lengths.
    #[error("input has {u_len} samples but output has {y_len}")]
    LengthMismatch {
        /// Samples of the input.
        u_len: usize,
        /// Samples of the output.
        y_len: usize,
    },
    /// The time stamps are not uniformly spaced.
    #[error(
        "non-uniform sampling at sample {index} (t = {t_s} s): step {dt_s} s, expected {expected_s} s"
    )]
    NonUniformSampling {
        /// 0-based sample index where the step differs.
        index: usize,
        /// The time stamp there, in seconds.
        t_s: f64,
        /// The step found, in seconds.
        dt_s: f64,
        /// The nominal step (the median step), in seconds.
        expected_s: f64,
    },
    /// Not enough samples for what was asked.
    #[error("{what} needs at least {needed} samples, got {got}")]
    TooFewSamples {
        /// What needed them.
        what: &'static str,
        /// The minimum.
        needed: usize,
        /// What there was.
        got: usize,
    },
    /// A model order (or delay) that is zero or absurdly high.
    #[error("{name} = {value} is invalid: {reason}")]
    InvalidOrder {
        /// `"order"`, `"nb"`, `"delay"`, `"reduced order"`…
        name: &'static str,
        /// The value given.
        value: usize,
        /// The allowed range in words.
        reason: &'static str,
    },
    /// A scalar setting outside its allowed range.
    #[error(transparent)]
    InvalidParameter(#[from] ipmc_plant::InvalidParameter),
    /// The input does not excite the requested order: the regression is rank deficient.
    #[error(
        "the input is not persistently exciting of order {order}: the regressor matrix has \
         numerical rank {rank} of {columns} (a constant or too-simple input cannot identify this \
         many parameters)"
    )]
    NotPersistentlyExciting {
        /// The model order asked for.
        order: usize,
        /// The numerical rank found.
        rank: usize,
        /// The number of parameters.
        columns: usize,
    },
    /// A fitted parameter the recording cannot resolve (e.g. a resonance above its Nyquist
    /// frequency): a number that would look like an answer and is not one.
    #[error(
        "{parameter} = {} is beyond what the recording resolves: {reason} (limit {})",
        ipmc_plant::Num(*value),
        ipmc_plant::Num(*limit)
    )]
    Unresolved {
        /// The parameter.
        parameter: &'static str,
        /// Its fitted value.
        value: f64,
        /// The limit it passed.
        limit: f64,
        /// Why the limit is one.
        reason: &'static str,
    },
    /// The data do not determine the model's parameters (locally): the output-error Jacobian
    /// (the simulated output's sensitivity to the parameters), its columns scaled to unit
    /// norm, is conditioned beyond the bound at the optimum.
    #[error(
        "the data do not determine {combination}: the output-error Jacobian's condition number \
         is {condition:.3e}, above the bound {bound:.0e} (excite more, or fit fewer parameters)"
    )]
    NotIdentifiable {
        /// The parameter, or the combination of parameters, that the data leave free (the
        /// weakest direction of the Jacobian).
        combination: String,
        /// The condition number found (∞ for a parameter with no effect at all).
        condition: f64,
        /// The bound ([`crate::identifiability::CONDITION_BOUND`]).
        bound: f64,
    },
    /// A model cannot be reduced as asked.
    #[error("cannot reduce: {reason}")]
    Unreducible {
        /// Why, in words (e.g. which poles are unstable).
        reason: String,
    },
    /// A spectral segment length that does not fit the record or the bounds.
    #[error("segment length {segment_len} is invalid for {samples} samples: {reason}")]
    SegmentLength {
        /// The segment length asked for.
        segment_len: usize,
        /// The samples in the record.
        samples: usize,
        /// What is wrong, in words.
        reason: &'static str,
    },
    /// The input carries no power where it is needed: nothing to relate the output to.
    #[error("{what} has no power: a constant or zero input cannot give a frequency response")]
    NoInputPower {
        /// Where (the input, the frequencies selected for a fit).
        what: &'static str,
    },
    /// A frequency band that is empty, inverted, outside (0, Nyquist) or without a line of
    /// the grid in it.
    #[error(
        "band {} .. {} Hz is invalid: {reason}",
        ipmc_plant::Num(*f_lo_hz),
        ipmc_plant::Num(*f_hi_hz)
    )]
    InvalidBand {
        /// The lower edge (Hz).
        f_lo_hz: f64,
        /// The upper edge (Hz).
        f_hi_hz: f64,
        /// What is wrong, with the limits that apply.
        reason: String,
    },
    /// Two of the columns to read are one column of the file (the output named as the input,
    /// say): a fit of a signal to itself, refused before it starts.
    #[error(
        "the {first} and the {second} are the same column {name:?}: name two different columns"
    )]
    SameColumn {
        /// The first role (`"time"`, `"input"`).
        first: &'static str,
        /// The second role (`"input"`, `"output"`).
        second: &'static str,
        /// The column both name.
        name: String,
    },
    /// The output repeats the input sample for sample: a column written twice, not a
    /// response, refused before any fit.
    #[error(
        "the output column {output:?} equals the input column {input:?} at every sample: \
         that is the drive written twice, not the strip's response"
    )]
    OutputIsInput {
        /// The input column.
        input: String,
        /// The output column.
        output: String,
    },
    /// A numerical routine failed or produced a non-finite result.
    #[error("numerical failure in {what}")]
    Numerical {
        /// The routine.
        what: &'static str,
    },
}

/// `Result` with [`Error`] as the error type.
pub type Result<T> = std::result::Result<T, Error>;

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn io_error_keeps_its_source() {
        let err = crate::dataset::Dataset::from_csv_path(
            "/nonexistent/ipmc-ident-test.csv",
            &crate::dataset::Columns::default(),
        )
        .expect_err("no such file");
        assert!(matches!(err, Error::Io { .. }), "{err:?}");
        let source = err.source().expect("the I/O error is the source");
        let io = source
            .downcast_ref::<ipmc_plant::IoError>()
            .expect("an io::Error");
        assert_eq!(io.kind(), std::io::ErrorKind::NotFound);
        assert_eq!(
            err.to_string(),
            format!("/nonexistent/ipmc-ident-test.csv: {io}")
        );
    }
}
