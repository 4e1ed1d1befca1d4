//! What a [`TaguchiSearch`](super::TaguchiSearch) returns: every [`Evaluation`], one
//! [`IterationRecord`] per iteration, the [`TaguchiResult`] and why it stopped.

use super::sn::all_finite;
use super::{LEVELS, MainEffect, ranking};

/// Why a [`TaguchiSearch`](super::TaguchiSearch) stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum Termination {
    /// It ran the configured number of iterations.
    MaxIterations,
    /// Every factor's range shrank below the relative tolerance.
    Converged,
}

/// One evaluated parameter vector: a run of the array or a confirmation run.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Evaluation {
    /// The level (0, 1, 2) of each factor.
    pub levels: Vec<usize>,
    /// The parameter vector given to the objective (one value per factor).
    pub parameters: Vec<f64>,
    /// The replicate responses the objective returned.
    pub responses: Vec<f64>,
    /// Their S/N in dB (−∞ if a response is not finite).
    pub sn: f64,
}

impl Evaluation {
    /// The mean of the replicate responses (not finite if a response is not).
    #[must_use]
    pub fn mean_response(&self) -> f64 {
        self.responses.iter().sum::<f64>() / self.responses.len().max(1) as f64
    }

    /// Whether every response is finite (a failed run is not).
    #[must_use]
    pub fn is_finite(&self) -> bool {
        all_finite(&self.responses)
    }
}

/// One iteration of a [`TaguchiSearch`](super::TaguchiSearch): everything needed to print its S/N table.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct IterationRecord {
    /// The iteration number, from 1.
    pub iteration: usize,
    /// The three levels (low, middle, high) of each factor in this iteration.
    pub levels: Vec<[f64; LEVELS]>,
    /// One evaluation per run of the array, in run order.
    pub rows: Vec<Evaluation>,
    /// The main-effects table, one entry per factor.
    pub effects: Vec<MainEffect>,
    /// The best level of each factor (from `effects`).
    pub best_levels: Vec<usize>,
    /// The additive-model S/N predicted at `best_levels`, in dB.
    pub predicted_sn: f64,
    /// The evaluation at `best_levels` (the confirmation run).
    pub confirmation: Evaluation,
    /// The run of the array that already had `best_levels`, if any: its evaluation was reused
    /// rather than repeated.
    pub confirmation_row: Option<usize>,
}

impl IterationRecord {
    /// The factor indices from the most to the least influential in this iteration.
    #[must_use]
    pub fn ranking(&self) -> Vec<usize> {
        ranking(&self.effects)
    }
}

/// The outcome of [`TaguchiSearch::run`](super::TaguchiSearch::run).
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct TaguchiResult {
    /// The evaluated parameter vector with the highest S/N.
    pub best: Vec<f64>,
    /// The mean of its replicate responses.
    pub best_response: f64,
    /// Its S/N in dB.
    pub best_sn: f64,
    /// How many times the objective was called.
    pub evaluations: usize,
    /// How many iterations ran.
    pub iterations: usize,
    /// One record per iteration.
    pub history: Vec<IterationRecord>,
    /// Why the search stopped.
    pub termination: Termination,
}
