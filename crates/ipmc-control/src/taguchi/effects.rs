//! The main-effects (response) table: each factor's mean S/N per level, its best level,
//! the ranking, and the additive model's predicted S/N.

use super::sn::capped;
use super::{Array, LEVELS, SN_CAP_DB};
use crate::{Error, Result};

/// One factor's row of the main-effects (response) table.
///
/// [`mean_sn`](Self::mean_sn) and [`delta`](Self::delta) are the ranking's scores, in which a
/// failed run counts as −[`SN_CAP_DB`]; what a table shows is
/// [`failed_runs`](Self::failed_runs) and [`finite_mean_sn`](Self::finite_mean_sn), which hold
/// no such sentinel.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct MainEffect {
    /// The mean S/N (dB) over the runs at level 0, 1, 2, each S/N clamped to ±[`SN_CAP_DB`]
    /// (so a level with a failed run scores about −10⁶/(runs per level) dB): the score that
    /// ranks the levels.
    pub mean_sn: [f64; LEVELS],
    /// The runs at each level that failed (S/N NaN or −∞: no usable cost).
    pub failed_runs: [usize; LEVELS],
    /// The runs at each level (the array's runs over 3).
    pub runs: [usize; LEVELS],
    /// The mean S/N (dB) over each level's finite runs; `None` where none is finite (every
    /// run failed, or was perfect: S/N +∞).
    pub finite_mean_sn: [Option<f64>; LEVELS],
    /// The level with the highest mean S/N (ties: the middle level first, then the lower).
    pub best_level: usize,
    /// The spread max − min of `mean_sn`: how much the factor matters.
    pub delta: f64,
    /// The factor's place in the delta ranking: 1 for the largest delta (ties: the earlier
    /// factor ranks first).
    pub rank: usize,
}

/// Checks that `factors` factors fit the 3-level columns of `array`.
pub(super) fn check_factor_count(array: Array, factors: usize) -> Result<()> {
    if factors == 0 {
        Err(Error::Tuning {
            reason: "no factors to tune".to_owned(),
        })
    } else if factors > array.columns() {
        Err(Error::Tuning {
            reason: format!(
                "{factors} factors do not fit the {} three-level columns of {array}",
                array.columns()
            ),
        })
    } else {
        Ok(())
    }
}

/// The main-effects table of `factors` factors assigned to the first 3-level columns of
/// `array`, from the S/N of each run (`sn[i]` for run `i`, in dB).
///
/// For each factor and level, the mean S/N over the runs at that level (each S/N clamped to
/// ±[`SN_CAP_DB`] first; NaN counts as −[`SN_CAP_DB`], the worst); the best level is the one
/// with the highest mean; the delta (max − min) ranks the factors ([`ranking`]).
///
/// # Errors
/// [`Error::Tuning`] if `factors` is 0 or exceeds [`Array::columns`], or `sn` does not have
/// one value per run.
pub fn main_effects(array: Array, factors: usize, sn: &[f64]) -> Result<Vec<MainEffect>> {
    check_factor_count(array, factors)?;
    if sn.len() != array.runs() {
        return Err(Error::Tuning {
            reason: format!(
                "{array} has {} runs but {} S/N values were given",
                array.runs(),
                sn.len()
            ),
        });
    }
    let mut effects: Vec<MainEffect> = (0..factors)
        .map(|column| {
            let mut sum = [0.0; LEVELS];
            let mut count = [0_usize; LEVELS];
            let mut failed_runs = [0_usize; LEVELS];
            let mut finite_sum = [0.0; LEVELS];
            let mut finite_count = [0_usize; LEVELS];
            for (run, &value) in sn.iter().enumerate() {
                if let Some(&level) = array.row(run).and_then(|row| row.get(column)) {
                    let level = usize::from(level);
                    sum[level] += capped(value);
                    count[level] += 1;
                    if value.is_nan() || value == f64::NEG_INFINITY {
                        failed_runs[level] += 1;
                    } else if value.is_finite() {
                        finite_sum[level] += value;
                        finite_count[level] += 1;
                    }
                }
            }
            let mut mean_sn = [0.0; LEVELS];
            for ((mean, s), c) in mean_sn.iter_mut().zip(sum).zip(count) {
                *mean = if c > 0 { s / c as f64 } else { -SN_CAP_DB };
            }
            let finite_mean_sn: [Option<f64>; LEVELS] = std::array::from_fn(|level| {
                (finite_count[level] > 0).then(|| finite_sum[level] / finite_count[level] as f64)
            });
            let mut best_level = 1;
            for level in [0, 2] {
                if mean_sn[level] > mean_sn[best_level] {
                    best_level = level;
                }
            }
            let max = mean_sn.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let min = mean_sn.iter().copied().fold(f64::INFINITY, f64::min);
            MainEffect {
                mean_sn,
                failed_runs,
                runs: count,
                finite_mean_sn,
                best_level,
                delta: max - min,
                rank: 0,
            }
        })
        .collect();
    let mut order: Vec<usize> = (0..factors).collect();
    order.sort_by(|&a, &b| effects[b].delta.total_cmp(&effects[a].delta));
    for (place, &factor) in order.iter().enumerate() {
        effects[factor].rank = place + 1;
    }
    Ok(effects)
}

/// The factor indices from the most to the least influential (by [`MainEffect::rank`]).
#[must_use]
pub fn ranking(effects: &[MainEffect]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..effects.len()).collect();
    order.sort_by_key(|&i| effects[i].rank);
    order
}

/// The additive-model prediction of the S/N at the best levels:
/// T + Σ (mean S/N at the best level − T), with T the mean (clamped) S/N of all runs.
pub(super) fn predicted_sn(sn: &[f64], effects: &[MainEffect]) -> f64 {
    let n = sn.len().max(1) as f64;
    let total = sn.iter().map(|&v| capped(v)).sum::<f64>() / n;
    total
        + effects
            .iter()
            .map(|e| e.mean_sn[e.best_level] - total)
            .sum::<f64>()
}
