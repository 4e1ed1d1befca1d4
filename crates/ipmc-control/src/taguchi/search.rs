//! The iterative search: [`TaguchiSearch`], its builder and its refinement loop.

use rayon::prelude::*;

use super::effects::{check_factor_count, predicted_sn};
use super::{
    Array, Evaluation, Factor, IterationRecord, LEVELS, MainEffect, SignalToNoise, TaguchiResult,
    Termination, main_effects,
};
use crate::{Error, Result};
use ipmc_plant::InvalidParameter;

/// Default number of refinement iterations of a [`TaguchiSearch`].
pub const DEFAULT_ITERATIONS: usize = 20;

/// Default shrink factor of a [`TaguchiSearch`]: the new half-width is half the current one.
pub const DEFAULT_SHRINK: f64 = 0.5;

/// Default relative tolerance of a [`TaguchiSearch`]: stop once every factor's range is
/// narrower than this fraction of its original width (on the factor's scale).
pub const DEFAULT_TOLERANCE: f64 = 1.0e-4;

/// The iterative Taguchi search, made by [`TaguchiSearch::builder`] (or
/// [`TaguchiSearch::default`]), then [`run`](TaguchiSearch::run).
///
/// Per iteration: evaluate every run of the array (in parallel, results in run order), compute
/// each run's S/N and the main effects, take each factor's best level, evaluate that
/// combination (unless it is a run already), keep the best evaluated point, then shrink every
/// range around its best level (see the [module docs](super)). Stop after the configured
/// iterations or once every range is narrower than `tolerance` × its original width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaguchiSearch {
    array: Array,
    iterations: usize,
    shrink: f64,
    sn: SignalToNoise,
    replicates: usize,
    tolerance: f64,
}

/// The settings of a [`TaguchiSearch`]: plain setters, checked by
/// [`TaguchiSearchBuilder::build`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaguchiSearchBuilder {
    search: TaguchiSearch,
}

impl Default for TaguchiSearch {
    fn default() -> Self {
        TaguchiSearch::DEFAULT
    }
}

impl TaguchiSearchBuilder {
    /// The orthogonal array (default [`Array::L9`]).
    #[must_use]
    pub const fn array(mut self, array: Array) -> Self {
        self.search.array = array;
        self
    }

    /// The most iterations to run, at least 1 (default [`DEFAULT_ITERATIONS`]).
    #[must_use]
    pub const fn iterations(mut self, iterations: usize) -> Self {
        self.search.iterations = iterations;
        self
    }

    /// The shrink factor f: the next range is the best level ± f × the current half-width,
    /// 0 < f < 1 (default [`DEFAULT_SHRINK`]).
    #[must_use]
    pub const fn shrink(mut self, shrink: f64) -> Self {
        self.search.shrink = shrink;
        self
    }

    /// The S/N ratio that ranks the runs (default [`SignalToNoise::SmallerTheBetter`]).
    #[must_use]
    pub const fn sn(mut self, sn: SignalToNoise) -> Self {
        self.search.sn = sn;
        self
    }

    /// How many replicate responses the objective returns per parameter vector (e.g. one per
    /// reference signal), at least 1 and at least 2 for nominal-the-best (default 1).
    /// [`run`](TaguchiSearch::run) checks every reply against it.
    #[must_use]
    pub const fn replicates(mut self, replicates: usize) -> Self {
        self.search.replicates = replicates;
        self
    }

    /// The relative tolerance: stop once every factor's range is narrower than this fraction
    /// of its original width (on the factor's scale), in [0, 1); 0 never stops early (default
    /// [`DEFAULT_TOLERANCE`]).
    #[must_use]
    pub const fn tolerance(mut self, tolerance: f64) -> Self {
        self.search.tolerance = tolerance;
        self
    }

    /// Checks every setting, together, once.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `iterations` or `replicates` (0), `shrink` (not in
    /// (0, 1)), `tolerance` (not in [0, 1)), or `replicates` below what the S/N ratio needs
    /// (nominal-the-best with 1).
    pub fn build(self) -> Result<TaguchiSearch> {
        let s = self.search;
        for (name, v) in [("iterations", s.iterations), ("replicates", s.replicates)] {
            if v == 0 {
                return Err(Error::InvalidParameter(InvalidParameter {
                    name,
                    value: 0.0,
                    expected: "at least 1",
                }));
            }
        }
        InvalidParameter::check("shrink", s.shrink, "in (0, 1)", |f| f > 0.0 && f < 1.0)?;
        InvalidParameter::check("tolerance", s.tolerance, "in [0, 1)", |t| {
            (0.0..1.0).contains(&t)
        })?;
        s.check_replicates()?;
        Ok(s)
    }
}

impl TaguchiSearch {
    /// The defaults: [`Array::L9`], [`DEFAULT_ITERATIONS`] iterations, shrink
    /// [`DEFAULT_SHRINK`], [`SignalToNoise::SmallerTheBetter`], 1 replicate, tolerance
    /// [`DEFAULT_TOLERANCE`].
    const DEFAULT: Self = Self {
        array: Array::L9,
        iterations: DEFAULT_ITERATIONS,
        shrink: DEFAULT_SHRINK,
        sn: SignalToNoise::SmallerTheBetter,
        replicates: 1,
        tolerance: DEFAULT_TOLERANCE,
    };

    /// The settings of a search, from the defaults ([`TaguchiSearch::default`]).
    #[must_use]
    pub const fn builder() -> TaguchiSearchBuilder {
        TaguchiSearchBuilder {
            search: Self::DEFAULT,
        }
    }

    /// This search ranked by `sn` instead (what a tuning cost asks for).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `replicates` if there are fewer than `sn` needs.
    pub(crate) fn ranked_by(mut self, sn: SignalToNoise) -> Result<Self> {
        self.sn = sn;
        self.check_replicates()?;
        Ok(self)
    }

    /// The replicates against what the S/N ratio needs.
    fn check_replicates(&self) -> Result<()> {
        if self.replicates < self.sn.min_replicates() {
            return Err(Error::InvalidParameter(InvalidParameter {
                name: "replicates",
                value: self.replicates as f64,
                expected: "at least 2 for nominal-the-best",
            }));
        }
        Ok(())
    }

    /// The orthogonal array.
    #[must_use]
    pub const fn array(&self) -> Array {
        self.array
    }

    /// The most iterations.
    #[must_use]
    pub const fn iterations(&self) -> usize {
        self.iterations
    }

    /// The shrink factor.
    #[must_use]
    pub const fn shrink(&self) -> f64 {
        self.shrink
    }

    /// The S/N ratio.
    #[must_use]
    pub const fn sn(&self) -> SignalToNoise {
        self.sn
    }

    /// The replicate responses expected per evaluation.
    #[must_use]
    pub const fn replicates(&self) -> usize {
        self.replicates
    }

    /// The relative tolerance.
    #[must_use]
    pub const fn tolerance(&self) -> f64 {
        self.tolerance
    }

    /// Scores one evaluation, checking the number of responses.
    fn evaluate(
        &self,
        iteration: usize,
        run: Option<usize>,
        levels: Vec<usize>,
        parameters: Vec<f64>,
        responses: Vec<f64>,
    ) -> Result<Evaluation> {
        if responses.len() != self.replicates {
            let what =
                run.map_or_else(|| "the confirmation run".to_owned(), |r| format!("run {r}"));
            return Err(Error::Tuning {
                reason: format!(
                    "iteration {iteration}, {what}: the objective returned {} responses, \
                     expected {} (the replicates setting)",
                    responses.len(),
                    self.replicates
                ),
            });
        }
        let sn = self.sn.ratio(&responses)?;
        Ok(Evaluation {
            levels,
            parameters,
            responses,
            sn,
        })
    }

    /// Runs the search over `factors` (assigned to the array's first columns, in order).
    /// `objective` returns the replicate responses for one parameter vector (one value per
    /// factor, in the order of `factors`); it is called from several threads at once.
    ///
    /// # Errors
    /// [`Error::Tuning`] if `factors` is empty or has more entries than the array has
    /// 3-level columns, if the objective returns a number of responses other than the
    /// replicates setting, or if every evaluation failed (no finite responses at all).
    pub fn run<F>(&self, factors: &[Factor], objective: F) -> Result<TaguchiResult>
    where
        F: Fn(&[f64]) -> Vec<f64> + Sync,
    {
        let k = factors.len();
        check_factor_count(self.array, k)?;
        // Level indices of each run for the k factors.
        let design: Vec<Vec<usize>> = (0..self.array.runs())
            .filter_map(|run| self.array.row(run))
            .map(|row| row.iter().take(k).map(|&l| usize::from(l)).collect())
            .collect();
        let mut ranges: Vec<(f64, f64)> = factors.iter().map(|f| (f.low(), f.high())).collect();
        let mut best = Best::default();
        let mut evaluations = 0;
        let mut history = Vec::new();
        let mut termination = Termination::MaxIterations;
        for iteration in 1..=self.iterations {
            let record = self.iteration(
                iteration,
                factors,
                &design,
                &ranges,
                &objective,
                &mut evaluations,
            )?;
            for candidate in record
                .rows
                .iter()
                .chain(std::iter::once(&record.confirmation))
            {
                best.offer(candidate);
            }
            // Shrink every range around its best level, translated into the original range.
            let mut converged = true;
            for (((f, range), values), &b) in factors
                .iter()
                .zip(ranges.iter_mut())
                .zip(&record.levels)
                .zip(&record.best_levels)
            {
                let (next, narrow) = f.refine(*range, values[b], self.shrink, self.tolerance);
                *range = next;
                converged &= narrow;
            }
            history.push(record);
            if converged {
                termination = Termination::Converged;
                break;
            }
        }
        let (best, best_response, best_sn) = best.0.ok_or_else(|| Error::Tuning {
            reason: format!(
                "all {evaluations} evaluations returned non-finite responses (diverged?)"
            ),
        })?;
        Ok(TaguchiResult {
            best,
            best_response,
            best_sn,
            evaluations,
            iterations: history.len(),
            history,
            termination,
        })
    }

    /// One iteration over `ranges`: every run of the array, the main effects, the
    /// confirmation run at the best levels; `evaluations` counts the objective's calls.
    fn iteration<F>(
        &self,
        iteration: usize,
        factors: &[Factor],
        design: &[Vec<usize>],
        ranges: &[(f64, f64)],
        objective: &F,
        evaluations: &mut usize,
    ) -> Result<IterationRecord>
    where
        F: Fn(&[f64]) -> Vec<f64> + Sync,
    {
        let levels: Vec<[f64; LEVELS]> = factors
            .iter()
            .zip(ranges)
            .map(|(f, &(lo, hi))| f.scale().levels(lo, hi))
            .collect();
        let at = |run_levels: &[usize]| -> Vec<f64> {
            run_levels
                .iter()
                .zip(&levels)
                .map(|(&l, values)| values[l])
                .collect()
        };
        let parameters: Vec<Vec<f64>> = design.iter().map(|run| at(run)).collect();
        let responses: Vec<Vec<f64>> = parameters.par_iter().map(|p| objective(p)).collect();
        *evaluations += parameters.len();
        let rows = design
            .iter()
            .zip(parameters)
            .zip(responses)
            .enumerate()
            .map(|(run, ((lv, p), y))| self.evaluate(iteration, Some(run), lv.clone(), p, y))
            .collect::<Result<Vec<_>>>()?;
        let sn: Vec<f64> = rows.iter().map(|r| r.sn).collect();
        let effects: Vec<MainEffect> = main_effects(self.array, factors.len(), &sn)?;
        let best_levels: Vec<usize> = effects.iter().map(|e| e.best_level).collect();
        let predicted = predicted_sn(&sn, &effects);
        let confirmation_row = design.iter().position(|run| *run == best_levels);
        let confirmation = match confirmation_row.and_then(|run| rows.get(run)) {
            Some(row) => row.clone(),
            None => {
                let p = at(&best_levels);
                let y = objective(&p);
                *evaluations += 1;
                self.evaluate(iteration, None, best_levels.clone(), p, y)?
            }
        };
        Ok(IterationRecord {
            iteration,
            levels,
            rows,
            effects,
            best_levels,
            predicted_sn: predicted,
            confirmation,
            confirmation_row,
        })
    }
}

/// The best evaluated point so far: its parameters, mean response and S/N.
#[derive(Default)]
struct Best(Option<(Vec<f64>, f64, f64)>);

impl Best {
    /// Keeps `candidate` if it is finite and its S/N beats the best (ties: the first).
    fn offer(&mut self, candidate: &Evaluation) {
        let better =
            candidate.is_finite() && self.0.as_ref().is_none_or(|(_, _, sn)| candidate.sn > *sn);
        if better {
            self.0 = Some((
                candidate.parameters.clone(),
                candidate.mean_response(),
                candidate.sn,
            ));
        }
    }
}
