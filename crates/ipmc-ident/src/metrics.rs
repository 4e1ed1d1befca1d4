//! Fit metrics and residual tests for validating an identified model.
//!
//! - [`mse`], [`fit_percent`] and [`vaf_percent`] compare a measured output `y` with a
//!   model output `ŷ` (`yhat`).
//! - [`residual_whiteness`] and [`input_residual_correlation`] are the classical residual
//!   tests: a good model leaves residuals that are white and uncorrelated with past inputs.
//!   Both return a [`CorrelationTest`] with the normalised correlations, the 99 % bound
//!   ([`CONFIDENCE_Z_99`]` / √N`) and the verdict.
//!
//! ```
//! use ipmc_ident::metrics::{fit_percent, mse, residual_whiteness};
//!
//! let y = [0.0, 1.0, 2.0, 3.0, 2.0, 1.0, 0.0, -1.0, -2.0, -1.0];
//! let yhat = [0.1, 0.9, 2.1, 2.9, 2.1, 0.9, 0.1, -1.1, -1.9, -1.1];
//! assert!((mse(&y, &yhat)? - 0.01).abs() < 1e-12);
//! assert!(fit_percent(&y, &yhat)? > 90.0);
//!
//! // Residuals alternating in sign are anything but white: r(1) = -0.99.
//! let residuals: Vec<f64> = (0..100).map(|n| if n % 2 == 0 { 1.0 } else { -1.0 }).collect();
//! let test = residual_whiteness(&residuals, 5)?;
//! assert!(!test.passed);
//! assert_eq!(test.worst_lag, 1);
//! # Ok::<(), ipmc_ident::Error>(())
//! ```

use crate::dataset::MIN_SAMPLES;
use crate::{Error, Result};

/// The two-sided 99 % quantile of the standard normal distribution (2.5758, rounded as is
/// customary). For white residuals each normalised correlation r(k) is approximately
/// N(0, 1/N), so |r(k)| exceeds `CONFIDENCE_Z_99 / √N` with probability 1 %.
pub const CONFIDENCE_Z_99: f64 = 2.58;

/// The result of a correlation test on residuals.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct CorrelationTest {
    /// The lags tested: `1..=max_lag` for [`residual_whiteness`], `-max_lag..=max_lag` for
    /// [`input_residual_correlation`].
    pub lags: Vec<isize>,
    /// The normalised correlation at each lag, in [−1, 1], in the order of `lags`.
    pub values: Vec<f64>,
    /// The 99 % confidence bound [`CONFIDENCE_Z_99`]` / √N`.
    pub bound: f64,
    /// `true` when every `|value| <= bound`.
    pub passed: bool,
    /// The lag of the largest `|value|` (the first one on a tie).
    pub worst_lag: isize,
    /// The correlation at `worst_lag`, with its sign.
    pub worst_value: f64,
}

/// Mean squared error, the paper's cost function, eq. (1):
/// F_cost = (1/N) Σ (y_i − ŷ_i)².
///
/// The result is in the squared unit of `y`. It is infinite only if the true value exceeds
/// `f64::MAX`: the sum is scaled internally so that extreme magnitudes do not overflow.
///
/// # Errors
///
/// - [`Error::LengthMismatch`] if the lengths differ (`u_len` is `y.len()`, `y_len` is
///   `yhat.len()`);
/// - [`Error::TooFewSamples`] if they are empty;
/// - [`Error::NonFiniteSample`] naming `"y"` or `"yhat"` and the index of the first NaN or
///   infinite sample.
pub fn mse(y: &[f64], yhat: &[f64]) -> Result<f64> {
    let s = check_pair(y, yhat)?;
    let sum: f64 = y
        .iter()
        .zip(yhat)
        .map(|(a, b)| (a / s - b / s).powi(2))
        .sum();
    Ok(sum / y.len() as f64 * s * s)
}

/// Normalised root-mean-square fit in percent:
/// 100 · (1 − ‖y − ŷ‖ / ‖y − mean(y)‖).
///
/// 100 is a perfect model, 0 one no better than the constant `mean(y)`, and the value is
/// negative (unbounded below) for a model worse than that.
///
/// `yhat` must be the model's **simulation** from zero initial state, driven by the
/// measured input alone, not its one-step-ahead prediction (which also uses past measured
/// outputs). The two differ greatly on slow plants, where even a poor model predicts one
/// step ahead almost perfectly. Simulation is the convention of the shared reference files
/// (`tests/data/*.json`) and of MATLAB's `compare`.
///
/// # Errors
///
/// As [`mse`], and [`Error::InvalidParameter`] if `y` is constant (zero variance): the
/// denominator is zero and the fit is undefined, since there is no variation to explain.
pub fn fit_percent(y: &[f64], yhat: &[f64]) -> Result<f64> {
    let s = check_pair(y, yhat)?;
    let error: f64 = y
        .iter()
        .zip(yhat)
        .map(|(a, b)| (a / s - b / s).powi(2))
        .sum();
    let spread = centered_sum_sq(y, s)?;
    Ok(100.0 * (1.0 - (error / spread).sqrt()))
}

/// Variance accounted for, in percent: 100 · (1 − var(y − ŷ) / var(y)).
///
/// Unlike [`fit_percent`] it ignores a constant offset between `y` and `ŷ` (the variance of
/// the error removes its mean), and it compares variances rather than norms, so it is
/// higher than the fit for the same model (a fit of 90 % is a VAF of about 99 %).
/// `yhat` should be a simulation, as for [`fit_percent`].
///
/// # Errors
///
/// As [`fit_percent`].
pub fn vaf_percent(y: &[f64], yhat: &[f64]) -> Result<f64> {
    let s = check_pair(y, yhat)?;
    let n = y.len() as f64;
    let error_mean = y.iter().zip(yhat).map(|(a, b)| a / s - b / s).sum::<f64>() / n;
    let error: f64 = y
        .iter()
        .zip(yhat)
        .map(|(a, b)| (a / s - b / s - error_mean).powi(2))
        .sum();
    let spread = centered_sum_sq(y, s)?;
    Ok(100.0 * (1.0 - error / spread))
}

/// Whiteness test of the residuals `e = y − ŷ`: the normalised autocorrelation
/// r(k) = R(k) / R(0) for k = 1..=`max_lag`, with the biased estimator
/// R(k) = (1/N) Σ_{t=k}^{N−1} e(t) e(t−k).
///
/// For white residuals r(k) is approximately N(0, 1/N), so the test passes when every
/// |r(k)| ≤ 2.58/√N (99 % for each lag; with many lags an occasional single excess is
/// expected even for white residuals: 1 − 0.99²⁵ ≈ 22 % for 25 lags). The mean is **not**
/// removed: a constant bias in the residuals is a model error, and it shows up here as
/// correlation at every lag.
///
/// # Errors
///
/// - [`Error::TooFewSamples`] if there are fewer than [`MIN_SAMPLES`] residuals;
/// - [`Error::NonFiniteSample`] (column `"residuals"`) for a NaN or infinite residual;
/// - [`Error::InvalidParameter`] if `max_lag` is 0 or not below N/2 (beyond that too few
///   products enter each sum), or if every residual is zero (R(0) = 0: nothing to
///   normalise by; the model reproduces the data exactly).
pub fn residual_whiteness(residuals: &[f64], max_lag: usize) -> Result<CorrelationTest> {
    let s_e = check_series("residuals", residuals)?;
    check_max_lag(max_lag, residuals.len())?;
    // The 1/N of the estimator cancels in the ratio and is left out.
    let r0 = lagged_sum(residuals, residuals, 0, s_e, s_e);
    if r0 <= 0.0 {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "residual variance",
            value: r0,
            expected: "> 0: all-zero residuals have no correlation to test",
        }));
    }
    // max_lag < N/2 <= isize::MAX, so the casts cannot wrap.
    let lags: Vec<isize> = (1..=max_lag as isize).collect();
    let values = lags
        .iter()
        .map(|&k| lagged_sum(residuals, residuals, k.unsigned_abs(), s_e, s_e) / r0)
        .collect();
    Ok(verdict(lags, values, residuals.len()))
}

/// Cross-correlation test between the input `u` and the residuals `e`: the normalised
/// r_ue(k) = R_ue(k) / √(R_uu(0) · R_ee(0)) for k = −`max_lag`..=`max_lag`, with the biased
/// estimator R_ue(k) = (1/N) Σ_t e(t) u(t−k) over the t where both indices are in range.
///
/// A significant value at a positive lag k means the residuals still depend on the input
/// k samples earlier: the model misses dynamics or has the wrong delay. At a negative lag
/// it means they depend on future inputs, a sign of feedback in the experiment.
///
/// The bound 2.58/√N is exact when `u` or `e` is white (for independent signals the
/// variance of r_ue(k) is then 1/N). For coloured inputs, such as a sweep or a step, the
/// variance is larger and the bound is only indicative: treat a narrow excess with care.
///
/// # Errors
///
/// As [`residual_whiteness`] (for `u` the column is `"u"`, and a zero input is rejected
/// like zero residuals), and [`Error::LengthMismatch`] (`u_len` is `u.len()`, `y_len` is
/// `residuals.len()`) if the lengths differ.
pub fn input_residual_correlation(
    u: &[f64],
    residuals: &[f64],
    max_lag: usize,
) -> Result<CorrelationTest> {
    if u.len() != residuals.len() {
        return Err(Error::LengthMismatch {
            u_len: u.len(),
            y_len: residuals.len(),
        });
    }
    let s_u = check_series("u", u)?;
    let s_e = check_series("residuals", residuals)?;
    check_max_lag(max_lag, u.len())?;
    let ruu = lagged_sum(u, u, 0, s_u, s_u);
    if ruu <= 0.0 {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "input variance",
            value: ruu,
            expected: "> 0: an all-zero input has no correlation to test",
        }));
    }
    let ree = lagged_sum(residuals, residuals, 0, s_e, s_e);
    if ree <= 0.0 {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "residual variance",
            value: ree,
            expected: "> 0: all-zero residuals have no correlation to test",
        }));
    }
    let norm = (ruu * ree).sqrt();
    // max_lag < N/2 <= isize::MAX, so the casts cannot wrap.
    let m = max_lag as isize;
    let lags: Vec<isize> = (-m..=m).collect();
    let values = lags
        .iter()
        .map(|&k| {
            let lag = k.unsigned_abs();
            // Σ_t e(t) u(t−k); for k < 0 that is Σ_t u(t) e(t−|k|).
            let sum = if k >= 0 {
                lagged_sum(residuals, u, lag, s_e, s_u)
            } else {
                lagged_sum(u, residuals, lag, s_u, s_e)
            };
            sum / norm
        })
        .collect();
    Ok(verdict(lags, values, u.len()))
}

/// Σ_{t=k}^{N−1} (a(t)/s_a) (b(t−k)/s_b); `a` and `b` have the same length.
fn lagged_sum(a: &[f64], b: &[f64], k: usize, s_a: f64, s_b: f64) -> f64 {
    a.iter()
        .skip(k)
        .zip(b)
        .map(|(x, y)| (x / s_a) * (y / s_b))
        .sum()
}

/// Applies the 99 % bound to normalised correlations from `n` samples.
fn verdict(lags: Vec<isize>, values: Vec<f64>, n: usize) -> CorrelationTest {
    let bound = CONFIDENCE_Z_99 / (n as f64).sqrt();
    let (mut worst_lag, mut worst_value) = (lags[0], values[0]);
    for (&lag, &value) in lags.iter().zip(&values) {
        if value.abs() > worst_value.abs() {
            (worst_lag, worst_value) = (lag, value);
        }
    }
    CorrelationTest {
        passed: worst_value.abs() <= bound,
        lags,
        values,
        bound,
        worst_lag,
        worst_value,
    }
}

/// Checks `max_lag` in 1..N/2 (real division: 2 · max_lag < N).
fn check_max_lag(max_lag: usize, n: usize) -> Result<()> {
    if max_lag >= 1 && max_lag < n.div_ceil(2) {
        Ok(())
    } else {
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "max_lag",
            value: max_lag as f64,
            expected: ">= 1 and < N/2, half the number of samples",
        }))
    }
}

/// Checks a series for a correlation test (long enough, finite); returns its scale.
fn check_series(column: &'static str, values: &[f64]) -> Result<f64> {
    if values.len() < MIN_SAMPLES {
        return Err(Error::TooFewSamples {
            what: "a correlation test",
            needed: MIN_SAMPLES,
            got: values.len(),
        });
    }
    Ok(scale(max_abs(column, values)?))
}

/// Checks `y` and `yhat` (same length, not empty, finite); returns their common scale.
fn check_pair(y: &[f64], yhat: &[f64]) -> Result<f64> {
    if y.len() != yhat.len() {
        return Err(Error::LengthMismatch {
            u_len: y.len(),
            y_len: yhat.len(),
        });
    }
    if y.is_empty() {
        return Err(Error::TooFewSamples {
            what: "a fit metric",
            needed: 1,
            got: 0,
        });
    }
    Ok(scale(max_abs("y", y)?.max(max_abs("yhat", yhat)?)))
}

/// The largest magnitude in `values`, or the first non-finite one as an error.
fn max_abs(column: &'static str, values: &[f64]) -> Result<f64> {
    let mut m = 0.0_f64;
    for (index, &value) in values.iter().enumerate() {
        if !value.is_finite() {
            return Err(Error::NonFiniteSample {
                column,
                index,
                value,
            });
        }
        m = m.max(value.abs());
    }
    Ok(m)
}

/// A power of two to divide by so that squares and sums neither overflow nor underflow.
///
/// 1 for ordinary magnitudes, so that results are bit-for-bit the unscaled ones; dividing
/// by a power of two is exact otherwise too (outside the subnormal range).
fn scale(max_abs: f64) -> f64 {
    const LIMIT: f64 = 1e100;
    if max_abs > LIMIT || (max_abs > 0.0 && max_abs < 1.0 / LIMIT) {
        max_abs.log2().floor().exp2()
    } else {
        1.0
    }
}

/// Σ (y/s − mean(y/s))², or the zero-variance error when `y` is constant.
fn centered_sum_sq(y: &[f64], s: f64) -> Result<f64> {
    let n = y.len() as f64;
    let mean = y.iter().map(|v| v / s).sum::<f64>() / n;
    let sum: f64 = y.iter().map(|v| (v / s - mean).powi(2)).sum();
    let (lo, hi) = y
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    // A constant y can leave a rounding residue in `sum`: test the samples themselves.
    if hi <= lo || sum <= 0.0 {
        return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "variance of y",
            value: 0.0,
            expected: "> 0: a constant output has no variation for a model to explain, so \
                       the normalised fit is 0/0",
        }));
    }
    Ok(sum)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{Columns, Dataset};
    use approx::{assert_abs_diff_eq, assert_relative_eq};
    use ipmc_plant::sensors::GaussianNoise;

    fn white(n: usize, seed: u64) -> Vec<f64> {
        let mut g = GaussianNoise::new(1.0, seed).unwrap();
        (0..n).map(|_| g.sample()).collect()
    }

    fn signal() -> Vec<f64> {
        (0..50)
            .map(|n| (0.3 * n as f64).sin() + 0.1 * n as f64)
            .collect()
    }

    #[test]
    fn perfect_model() {
        let y = signal();
        assert_abs_diff_eq!(mse(&y, &y).unwrap(), 0.0);
        assert_relative_eq!(fit_percent(&y, &y).unwrap(), 100.0);
        assert_relative_eq!(vaf_percent(&y, &y).unwrap(), 100.0);
    }

    #[test]
    fn mean_model_scores_zero() {
        let y = signal();
        let m = y.iter().sum::<f64>() / y.len() as f64;
        let yhat = vec![m; y.len()];
        assert_abs_diff_eq!(fit_percent(&y, &yhat).unwrap(), 0.0, epsilon = 1e-10);
        assert_abs_diff_eq!(vaf_percent(&y, &yhat).unwrap(), 0.0, epsilon = 1e-10);
    }

    #[test]
    fn constant_offset() {
        let y = signal();
        let yhat: Vec<f64> = y.iter().map(|v| v + 0.5).collect();
        assert_relative_eq!(mse(&y, &yhat).unwrap(), 0.25, max_relative = 1e-12);
        // VAF ignores the offset; the fit does not.
        assert_relative_eq!(vaf_percent(&y, &yhat).unwrap(), 100.0, max_relative = 1e-12);
        assert!(fit_percent(&y, &yhat).unwrap() < 100.0);
    }

    #[test]
    fn fit_by_hand_and_worse_than_mean() {
        // ‖y − ȳ‖ = √2, ‖y − ŷ‖ = 1 → fit = 100 (1 − 1/√2).
        let y = [1.0, -1.0];
        let yhat = [1.0, 0.0];
        assert_relative_eq!(
            fit_percent(&y, &yhat).unwrap(),
            100.0 * (1.0 - 0.5_f64.sqrt()),
            max_relative = 1e-12
        );
        assert_relative_eq!(mse(&y, &yhat).unwrap(), 0.5);
        // ŷ = −y: ‖y − ŷ‖ = 2‖y‖ → fit = −100.
        assert_relative_eq!(fit_percent(&y, &[-1.0, 1.0]).unwrap(), -100.0);
    }

    #[test]
    fn extreme_magnitudes_do_not_overflow() {
        let y: Vec<f64> = signal().iter().map(|v| v * 1e300).collect();
        let yhat: Vec<f64> = y.iter().map(|v| v * 0.9).collect();
        let small: Vec<f64> = signal().iter().map(|v| v * 1e-300).collect();
        let small_hat: Vec<f64> = small.iter().map(|v| v * 0.9).collect();
        let big = fit_percent(&y, &yhat).unwrap();
        assert!(big.is_finite());
        assert_relative_eq!(
            big,
            fit_percent(&small, &small_hat).unwrap(),
            max_relative = 1e-9
        );
        assert_relative_eq!(
            big,
            fit_percent(
                &signal(),
                &signal().iter().map(|v| v * 0.9).collect::<Vec<_>>()
            )
            .unwrap(),
            max_relative = 1e-9
        );
        assert!(vaf_percent(&y, &yhat).unwrap().is_finite());
        assert!(mse(&y, &yhat).unwrap().is_infinite()); // truly beyond f64::MAX
        assert!(residual_whiteness(&y, 3).unwrap().values[0].is_finite());
    }

    #[test]
    fn fit_matches_reference_file() {
        // The true OE model of tests/data/oe_prbs7.json, simulated from rest.
        let dir = env!("CARGO_MANIFEST_DIR");
        let d = Dataset::from_csv_path(
            format!("{dir}/tests/data/oe_prbs7.csv"),
            &Columns::default(),
        )
        .unwrap();
        let json: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(format!("{dir}/tests/data/oe_prbs7.json")).unwrap(),
        )
        .unwrap();
        let truth = &json["truth"];
        let coef = |key: &str| -> Vec<f64> {
            truth[key]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        };
        let (b, f) = (coef("b"), coef("f"));
        let u = d.u();
        let mut yhat = vec![0.0; u.len()];
        for n in 0..u.len() {
            let mut acc = 0.0;
            for i in 0..b.len().min(n) {
                acc += b[i] * u[n - 1 - i] - f[i] * yhat[n - 1 - i];
            }
            yhat[n] = acc;
        }
        let expected = truth["fit_percent"].as_f64().unwrap();
        // The CSV is printed to 10 significant digits.
        assert_relative_eq!(
            fit_percent(d.y(), &yhat).unwrap(),
            expected,
            max_relative = 1e-8
        );
    }

    #[test]
    fn fit_metric_bad_inputs() {
        let y = signal();
        for metric in [mse, fit_percent, vaf_percent] {
            assert_eq!(
                metric(&y, &y[1..]),
                Err(Error::LengthMismatch {
                    u_len: 50,
                    y_len: 49
                })
            );
            assert!(matches!(
                metric(&[], &[]),
                Err(Error::TooFewSamples { got: 0, .. })
            ));
            let mut bad = y.clone();
            bad[7] = f64::NAN;
            assert!(matches!(
                metric(&bad, &y),
                Err(Error::NonFiniteSample {
                    column: "y",
                    index: 7,
                    ..
                })
            ));
            bad[7] = f64::INFINITY;
            assert!(matches!(
                metric(&y, &bad),
                Err(Error::NonFiniteSample {
                    column: "yhat",
                    index: 7,
                    ..
                })
            ));
        }
    }

    #[test]
    fn constant_output_has_no_fit() {
        // 0.1 is not exact in binary: the computed mean leaves a rounding residue.
        let y = vec![0.1; 30];
        let yhat = vec![0.2; 30];
        for metric in [fit_percent, vaf_percent] {
            assert!(matches!(
                metric(&y, &yhat),
                Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name: "variance of y",
                    ..
                }))
            ));
        }
        // The MSE is defined for a constant output.
        assert_relative_eq!(mse(&y, &yhat).unwrap(), 0.01, max_relative = 1e-12);
    }

    #[test]
    fn white_noise_passes_whiteness() {
        let e = white(2000, 42);
        let test = residual_whiteness(&e, 20).unwrap();
        assert_eq!(test.lags, (1..=20).collect::<Vec<_>>());
        assert_eq!(test.values.len(), 20);
        assert_relative_eq!(test.bound, 2.58 / 2000_f64.sqrt());
        assert!(test.passed, "{test:?}");
        assert!(test.worst_value.abs() <= test.bound);
        assert!(test.lags.contains(&test.worst_lag));
    }

    #[test]
    fn coloured_noise_fails_whiteness() {
        // First-order low-pass of white noise, pole 0.9: r(k) ≈ 0.9^k.
        let mut state = 0.0;
        let e: Vec<f64> = white(2000, 42)
            .into_iter()
            .map(|w| {
                state = 0.9 * state + w;
                state
            })
            .collect();
        let test = residual_whiteness(&e, 20).unwrap();
        assert!(!test.passed);
        assert_eq!(test.worst_lag, 1);
        assert_abs_diff_eq!(test.worst_value, 0.9, epsilon = 0.05);
        assert_abs_diff_eq!(test.values[1], 0.81, epsilon = 0.07);
    }

    #[test]
    fn autocorrelation_by_hand() {
        // r(2) = Σ e(t) e(t−2) / Σ e(t)², written out.
        let e = [1.0, -1.0, 2.0, 0.0, 1.0, -2.0, 1.0, 0.5, -0.5, 1.0];
        let r0: f64 = e.iter().map(|v| v * v).sum();
        let r2: f64 = (2..e.len()).map(|t| e[t] * e[t - 2]).sum();
        let test = residual_whiteness(&e, 4).unwrap();
        assert_relative_eq!(test.values[1], r2 / r0, max_relative = 1e-12);
    }

    #[test]
    fn cross_correlation_finds_the_delay() {
        let u = white(1000, 7);
        let noise = white(1000, 8);
        // Residuals holding the input of 3 samples earlier: missed dynamics.
        let e: Vec<f64> = (0..u.len())
            .map(|t| 0.1 * noise[t] + if t >= 3 { u[t - 3] } else { 0.0 })
            .collect();
        let test = input_residual_correlation(&u, &e, 10).unwrap();
        assert_eq!(test.lags, (-10..=10).collect::<Vec<_>>());
        assert!(!test.passed);
        assert_eq!(test.worst_lag, 3);
        assert!(test.worst_value > 0.9, "{test:?}");
        // Residuals leading the input by 2 samples (feedback) show at lag −2.
        let e: Vec<f64> = (0..u.len())
            .map(|t| 0.1 * noise[t] - u.get(t + 2).copied().unwrap_or(0.0))
            .collect();
        let test = input_residual_correlation(&u, &e, 10).unwrap();
        assert_eq!(test.worst_lag, -2);
        assert!(test.worst_value < -0.9);
        // Independent residuals pass.
        let test = input_residual_correlation(&u, &noise, 10).unwrap();
        assert!(test.passed, "{test:?}");
    }

    #[test]
    fn correlation_bad_inputs() {
        let e = white(100, 3);
        for lag in [0, 50, 1000, usize::MAX] {
            assert!(matches!(
                residual_whiteness(&e, lag),
                Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name: "max_lag",
                    ..
                }))
            ));
            assert!(matches!(
                input_residual_correlation(&e, &e, lag),
                Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                    name: "max_lag",
                    ..
                }))
            ));
        }
        assert!(residual_whiteness(&e, 49).is_ok());
        assert!(residual_whiteness(&e[..99], 49).is_ok());
        assert!(residual_whiteness(&e[..98], 49).is_err());
        assert!(matches!(
            residual_whiteness(&e[..5], 1),
            Err(Error::TooFewSamples { got: 5, .. })
        ));
        assert!(matches!(
            residual_whiteness(&[0.0; 20], 3),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "residual variance",
                ..
            }))
        ));
        assert!(matches!(
            input_residual_correlation(&[0.0; 100], &e, 3),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "input variance",
                ..
            }))
        ));
        assert!(matches!(
            input_residual_correlation(&e, &[0.0; 100], 3),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "residual variance",
                ..
            }))
        ));
        assert_eq!(
            input_residual_correlation(&e, &e[1..], 3),
            Err(Error::LengthMismatch {
                u_len: 100,
                y_len: 99
            })
        );
        let mut bad = e.clone();
        bad[9] = f64::NAN;
        assert!(matches!(
            residual_whiteness(&bad, 3),
            Err(Error::NonFiniteSample {
                column: "residuals",
                index: 9,
                ..
            })
        ));
        assert!(matches!(
            input_residual_correlation(&bad, &e, 3),
            Err(Error::NonFiniteSample {
                column: "u",
                index: 9,
                ..
            })
        ));
    }
}
