//! Taguchi tuning of the paper's PID against a closed-loop cost ([`tune_pid`], [`Cost`]).
//!
//! Every row of the orthogonal array is one closed-loop run of the paper's PID on the plant
//! (rows run in parallel); the S/N ratio of the chosen [`Cost`] ranks them, and
//! [`TaguchiSearch`] refines the gain ranges around the best levels. Gains for which the loop
//! is unstable *without* the limit ([`Pid::stabilizes`]) are rejected before they run: the
//! paper also runs its tuned loops unlimited (Figs. 6–8), and a loop kept stable only by the
//! ±3 V clamp would diverge there.

use ipmc_plant::TransferFunction;

use crate::closed_loop::{LoopOptions, simulate};
use crate::controller::Controller;
use crate::metrics::{Band, DEFAULT_DWELL_S, hold_time, summarize};
use crate::pid::{Pid, PidGains};
use crate::taguchi::{Factor, SignalToNoise, TaguchiResult, TaguchiSearch};
use crate::{Error, Result};

/// What a tuning run optimises.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cost {
    /// The mean squared error `r − y` over the run (mm²), smaller the better.
    Mse,
    /// The hold time ([`crate::metrics::hold_time`], ±2 %, 1 s dwell) in seconds, larger the
    /// better; a run that holds to the end scores its duration, one that never settles 0.
    Hold,
    /// The MSE plus `weight` × the fraction of samples at the limit (penalises riding the
    /// limit).
    MseWithSaturation {
        /// Weight of the saturated fraction, mm².
        weight: f64,
    },
}

impl Cost {
    /// The S/N ratio that matches this cost.
    pub fn signal_to_noise(&self) -> SignalToNoise {
        match self {
            Cost::Hold => SignalToNoise::LargerTheBetter,
            _ => SignalToNoise::SmallerTheBetter,
        }
    }
}

/// The outcome of [`tune_pid`].
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct PidTuning {
    /// The best gains found.
    pub gains: PidGains,
    /// Its cost (in the cost's own unit).
    pub cost: f64,
    /// The whole search, for the S/N tables.
    pub search: TaguchiResult,
}

/// The default search ranges of the paper's PID gains (V per mm, per mm·s, per mm/s):
/// `kp ∈ [1e-3, 10]` and `ki ∈ [1e-2, 1e3]` on log scales (a gain's order of magnitude is
/// what is unknown), `kd ∈ [0, 0.05]` linear (zero must be reachable).
pub fn default_pid_factors() -> Vec<Factor> {
    // Valid constants (the unit test builds them), so the checks cannot fail.
    let valid = "valid constant range";
    vec![
        Factor::log("kp", 1e-3, 10.0).expect(valid),
        Factor::log("ki", 1e-2, 1e3).expect(valid),
        Factor::linear("kd", 0.0, 0.05).expect(valid),
    ]
}

/// Refuses a reference with nothing to track: empty, or zero at every sample (every gain
/// would score the same perfect run, and the S/N table would rank noise).
fn check_reference(r: &[f64]) -> Result<()> {
    if r.iter().all(|&v| v == 0.0) {
        return Err(Error::Tuning {
            reason: format!(
                "the reference is zero at all {} samples: there is no setpoint to tune for",
                r.len()
            ),
        });
    }
    if let Some(i) = r.iter().position(|v| !v.is_finite()) {
        return Err(Error::Tuning {
            reason: format!("the reference is not finite at sample {i}"),
        });
    }
    Ok(())
}

/// Scores one closed-loop run; `None` when the gains do not stabilise the loop without the
/// limit, or the run fails.
fn score(
    plant: &TransferFunction,
    controller: &mut dyn Controller,
    r: &[f64],
    config: &LoopOptions,
    cost: Cost,
) -> Option<f64> {
    let mut sim = plant.simulator();
    let trace = simulate(&mut sim, controller, r, config).ok()?;
    Some(match cost {
        Cost::Mse => summarize(&trace).mse,
        Cost::Hold => {
            hold_time(&trace, Band::PAPER, DEFAULT_DWELL_S).seconds(r.len() as f64 * config.ts_s())
        }
        Cost::MseWithSaturation { weight } => {
            let saturated = trace.saturated.iter().filter(|&&s| s).count() as f64;
            summarize(&trace).mse + weight * saturated / r.len() as f64
        }
    })
}

/// Tunes the paper's PID (limit and sample period from `config`) on `plant` over the
/// reference `r` by the Taguchi method.
///
/// # Errors
/// [`Error::Tuning`] when `factors` is not three gains, the reference is zero everywhere or
/// not finite, or every run fails; errors of the search settings.
pub fn tune_pid(
    plant: &TransferFunction,
    r: &[f64],
    config: &LoopOptions,
    factors: &[Factor],
    cost: Cost,
    search: &TaguchiSearch,
) -> Result<PidTuning> {
    if factors.len() != 3 {
        return Err(Error::Tuning {
            reason: format!(
                "a PID has 3 gains (kp, ki, kd), {} factors given",
                factors.len()
            ),
        });
    }
    check_reference(r)?;
    let search = search.ranked_by(cost.signal_to_noise())?;
    let objective = |g: &[f64]| {
        let value = Pid::builder(config.ts_s())
            .gains(g[0], g[1], g[2])
            .limit(config.limit())
            .build()
            .ok()
            .filter(|pid| pid.stabilizes(plant).unwrap_or(false))
            .and_then(|mut pid| score(plant, &mut pid, r, config, cost));
        // A failed run is ranked worst by the search (NaN).
        vec![value.unwrap_or(f64::NAN)]
    };
    let result = search.run(factors, objective)?;
    Ok(PidTuning {
        gains: PidGains {
            kp: result.best[0],
            ki: result.best[1],
            kd: result.best[2],
        },
        cost: result.best_response,
        search: result,
    })
}

/// The outcome of [`tune_mrac`].
#[derive(Debug, Clone)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[non_exhaustive]
pub struct MracTuning {
    /// The best `γ1..γ4` found.
    pub gammas: [f64; 4],
    /// Its cost (in the cost's own unit).
    pub cost: f64,
    /// The whole search, for the S/N tables.
    pub search: TaguchiResult,
}

/// The default search ranges of the MRAC's adaptation gains: each `γ ∈ [1e-5, 1e-1]` on a log
/// scale (the MIT rule overshoots the strip's 5 mm step from about 1e-2, see [`crate::mrac`]).
pub fn default_mrac_factors() -> Vec<Factor> {
    // Valid constants (the unit test builds them), so the check cannot fail.
    (1..=4)
        .map(|i| Factor::log(format!("gamma{i}"), 1e-5, 1e-1).expect("valid constant range"))
        .collect()
}

/// Tunes the four adaptation gains of [`crate::mrac::Mrac`] (its other settings from `template`, which
/// must use the loop's sample period and limit) on `plant` over `r` by the Taguchi method.
/// Runs that diverge are ranked worst.
///
/// # Errors
/// [`Error::Tuning`] when `factors` is not four gains, the reference is zero everywhere or
/// not finite, or every run fails.
pub fn tune_mrac(
    plant: &TransferFunction,
    r: &[f64],
    config: &LoopOptions,
    template: &crate::mrac::MracBuilder,
    factors: &[Factor],
    cost: Cost,
    search: &TaguchiSearch,
) -> Result<MracTuning> {
    if factors.len() != 4 {
        return Err(Error::Tuning {
            reason: format!(
                "an MRAC has 4 adaptation gains, {} factors given",
                factors.len()
            ),
        });
    }
    check_reference(r)?;
    let search = search.ranked_by(cost.signal_to_noise())?;
    let objective = |g: &[f64]| {
        let value = template
            .clone()
            .gammas([g[0], g[1], g[2], g[3]])
            .build()
            .ok()
            .and_then(|mut mrac| score(plant, &mut mrac, r, config, cost));
        vec![value.unwrap_or(f64::NAN)]
    };
    let result = search.run(factors, objective)?;
    Ok(MracTuning {
        gammas: [
            result.best[0],
            result.best[1],
            result.best[2],
            result.best[3],
        ],
        cost: result.best_response,
        search: result,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mrac::Mrac;
    use ipmc_plant::{IpmcModel, model};

    #[test]
    fn tunes_a_pid_that_tracks_the_paper_plant() {
        let ts = 1e-3;
        let plant = model::paper_model_mm(ts).unwrap();
        let r = vec![1.0; 3000];
        let config = LoopOptions::new(ts).unwrap();
        let search = TaguchiSearch::builder().iterations(6).build().unwrap();
        let t = tune_pid(
            &plant,
            &r,
            &config,
            &default_pid_factors(),
            Cost::Mse,
            &search,
        )
        .unwrap();
        // A 1 mm step: the tuned loop's mean squared error over 3 s is small.
        assert!(t.cost < 0.01, "cost {}", t.cost);
        assert!(t.search.evaluations > 9);
    }

    #[test]
    fn hold_cost_prefers_holding_longer() {
        let ts = 1e-3;
        let plant = IpmcModel::default().discretize(ts).unwrap();
        let r = vec![5.0; 20_000];
        let config = LoopOptions::new(ts).unwrap();
        let search = TaguchiSearch::builder().iterations(4).build().unwrap();
        let t = tune_pid(
            &plant,
            &r,
            &config,
            &default_pid_factors(),
            Cost::Hold,
            &search,
        )
        .unwrap();
        assert!(t.cost > 10.0, "hold {}", t.cost);
        assert!(
            tune_pid(
                &plant,
                &r,
                &config,
                &default_pid_factors()[..2],
                Cost::Mse,
                &search
            )
            .is_err()
        );
    }

    #[test]
    fn a_reference_with_no_setpoint_is_refused_before_any_run() {
        let ts = 1e-3;
        let plant = model::paper_model_mm(ts).unwrap();
        let config = LoopOptions::new(ts).unwrap();
        let search = TaguchiSearch::builder().iterations(1).build().unwrap();
        for r in [vec![0.0; 100], vec![1.0, f64::NAN, 1.0]] {
            let pid = tune_pid(
                &plant,
                &r,
                &config,
                &default_pid_factors(),
                Cost::Mse,
                &search,
            );
            assert!(matches!(pid, Err(Error::Tuning { .. })), "{pid:?}");
            let mrac = tune_mrac(
                &plant,
                &r,
                &config,
                &Mrac::builder(ts),
                &default_mrac_factors(),
                Cost::Hold,
                &search,
            );
            assert!(matches!(mrac, Err(Error::Tuning { .. })), "{mrac:?}");
        }
    }

    #[test]
    fn tunes_the_mrac_gains() {
        let ts = 1e-3;
        let plant = IpmcModel::default().discretize(ts).unwrap();
        let r = vec![5.0; 20_000];
        let config = LoopOptions::new(ts).unwrap();
        let search = TaguchiSearch::builder().iterations(3).build().unwrap();
        let factors = default_mrac_factors();
        let t = tune_mrac(
            &plant,
            &r,
            &config,
            &Mrac::builder(ts),
            &factors,
            Cost::Hold,
            &search,
        )
        .unwrap();
        assert!(t.cost > 10.0, "hold {}", t.cost);
        assert!(t.gammas.iter().all(|g| (1e-5..=1e-1).contains(g)));
        assert!(
            tune_mrac(
                &plant,
                &r,
                &config,
                &Mrac::builder(ts),
                &factors[..3],
                Cost::Hold,
                &search
            )
            .is_err()
        );
    }
}
