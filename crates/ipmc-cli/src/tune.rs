//! `ipmc tune`: the PID's or the MRAC's gains by the Taguchi method.

use clap::ValueEnum;
use ipmc::control::{self, closed_loop};
use ipmc::plant::{Num, model, signals::Signal};

use crate::CliError;
use crate::flags::{self, ControllerKind, ModelKind, MracGammas, check_samples};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum TuneMethod {
    /// Orthogonal arrays with S/N ratios and iterative range refinement.
    Taguchi,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ArrayKind {
    /// L9(3⁴): 9 runs per round.
    L9,
    /// L18(2¹×3⁷): 18 runs per round (its 3-level columns).
    L18,
    /// L27(3¹³): 27 runs per round.
    L27,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum CostKind {
    /// Mean squared error of r − α·y (smaller the better).
    Mse,
    /// Hold time within ±2 % (larger the better).
    Hold,
}

#[derive(Debug, clap::Args)]
pub(crate) struct TuneArgs {
    /// The controller to tune.
    #[arg(long, value_enum, default_value = "pid")]
    controller: ControllerKind,
    /// The tuning method.
    #[arg(long, value_enum, default_value = "taguchi")]
    method: TuneMethod,
    /// The orthogonal array.
    #[arg(long, value_enum, default_value = "l9")]
    array: ArrayKind,
    /// What to optimise.
    #[arg(long, value_enum, default_value = "hold")]
    cost: CostKind,
    /// Refinement rounds.
    #[arg(long, default_value_t = 8)]
    iterations: usize,
    /// Plant model.
    #[arg(long, value_enum, default_value = "relaxing")]
    plant: ModelKind,
    /// Sample period in seconds.
    #[arg(long, default_value_t = model::DEFAULT_TS_S)]
    ts: f64,
    /// Reference, e.g. `step:5` (mm).
    #[arg(long, default_value = "step:5")]
    reference: String,
    /// Simulated time of each run, seconds.
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

/// Most Taguchi refinement rounds.
const MAX_TUNE_ITERATIONS: usize = 1000;

pub(crate) fn run(args: &TuneArgs) -> Result<(), CliError> {
    use control::taguchi::{Array, TaguchiSearch};
    let TuneMethod::Taguchi = args.method;
    let tf = flags::plant_tf(args.plant, None, args.ts)?;
    check_samples(args.duration, args.ts)?;
    if args.iterations > MAX_TUNE_ITERATIONS {
        return Err(CliError::Message(format!(
            "--iterations {}: over the limit of {MAX_TUNE_ITERATIONS} rounds",
            args.iterations
        )));
    }
    let r = args
        .reference
        .parse::<Signal>()?
        .sample(args.ts, args.duration)?;
    let array = match args.array {
        ArrayKind::L9 => Array::L9,
        ArrayKind::L18 => Array::L18,
        ArrayKind::L27 => Array::L27,
    };
    let search = TaguchiSearch::builder()
        .array(array)
        .iterations(args.iterations)
        .build()?;
    eprintln!(
        "ipmc tune: {} rounds of {} runs of {} s",
        args.iterations,
        array.runs(),
        args.duration
    );
    let started = std::time::Instant::now();
    let tuned = tune_controller(args, &tf, &r, &search)?;
    let seconds = started.elapsed().as_secs_f64();
    let result = &tuned.result;
    if !result.best_sn.is_finite() {
        return Err(CliError::Message(format!(
            "tune: none of the {} runs gave a usable {:?} cost (S/N {} dB: every run failed, \
             e.g. never held the band): no gains to choose; try more --iterations, a longer \
             --duration or another --reference",
            result.evaluations,
            args.cost,
            Num(result.best_sn)
        )));
    }
    if args.json {
        print_json(&tuned, seconds);
    } else {
        print_table(args, &tuned, seconds);
    }
    Ok(())
}

/// What a tuning found: the gains' names and values, their cost and the whole search.
struct Tuned {
    names: Vec<&'static str>,
    best: Vec<f64>,
    cost: f64,
    result: control::taguchi::TaguchiResult,
}

/// The controller of `args` tuned on `tf` over `r` by `search`.
fn tune_controller(
    args: &TuneArgs,
    tf: &ipmc::plant::TransferFunction,
    r: &[f64],
    search: &control::taguchi::TaguchiSearch,
) -> Result<Tuned, CliError> {
    use control::tune;
    let config = closed_loop::LoopOptions::new(args.ts)?;
    let cost = match args.cost {
        CostKind::Mse => tune::Cost::Mse,
        CostKind::Hold => tune::Cost::Hold,
    };
    Ok(match args.controller {
        ControllerKind::Mpc => {
            return Err(CliError::Message(
                "ipmc tune tunes the PID and the MRAC; the MPC needs no tuning (its cost is the \
                 voltage, its constraint the band): use `ipmc simulate --controller mpc`"
                    .into(),
            ));
        }
        ControllerKind::Pid => {
            let t = tune::tune_pid(tf, r, &config, &tune::default_pid_factors(), cost, search)?;
            let (names, best) = flags::named(&t.gains).into_iter().unzip();
            Tuned {
                names,
                best,
                cost: t.cost,
                result: t.search,
            }
        }
        ControllerKind::Mrac => {
            let t = tune::tune_mrac(
                tf,
                r,
                &config,
                &control::mrac::Mrac::builder(args.ts),
                &tune::default_mrac_factors(),
                cost,
                search,
            )?;
            let (names, best) = MracGammas(t.gammas).named().into_iter().unzip();
            Tuned {
                names,
                best,
                cost: t.cost,
                result: t.search,
            }
        }
    })
}

/// `--json`: the gains, the cost and the last round's S/N table, one object on stdout.
fn print_json(tuned: &Tuned, seconds: f64) {
    let (names, best, result) = (&tuned.names, &tuned.best, &tuned.result);
    let gains: serde_json::Map<String, serde_json::Value> = names
        .iter()
        .zip(best)
        .map(|(n, v)| (n.to_string(), serde_json::json!(v)))
        .collect();
    let sn_table: Vec<serde_json::Value> = result
        .history
        .last()
        .map(|rec| {
            rec.effects
                .iter()
                .zip(names)
                .map(|(e, n)| {
                    serde_json::json!({
                        "factor": n,
                        "mean_sn_db": e.finite_mean_sn,
                        "failed_runs": e.failed_runs,
                        "runs": e.runs,
                        "best_level": e.best_level,
                        "delta_db": shown_delta(e),
                        "rank": e.rank,
                    })
                })
                .collect()
        })
        .unwrap_or_default();
    let out = serde_json::json!({
        "gains": gains,
        "cost": tuned.cost,
        "sn_db": result.best_sn,
        "evaluations": result.evaluations,
        "iterations": result.iterations,
        "seconds": seconds,
        "sn_table": sn_table,
    });
    println!("{out}");
}

/// The gains, the cost and the last round's S/N table for a reader.
fn print_table(args: &TuneArgs, tuned: &Tuned, seconds: f64) {
    let Tuned {
        names,
        best,
        cost,
        result,
    } = tuned;
    for (n, v) in names.iter().zip(best) {
        println!("{n} = {v:.6e}");
    }
    println!(
        "cost ({:?}) = {cost:.6}, S/N {:.3} dB, {} runs in {:.0} ms",
        args.cost,
        result.best_sn,
        result.evaluations,
        seconds * 1e3
    );
    let Some(rec) = result.history.last() else {
        return;
    };
    println!("S/N table of the last round (mean S/N in dB per level):");
    println!(
        "  {:<8} {:>12} {:>12} {:>12} {:>8} {:>5}",
        "factor", "level 0", "level 1", "level 2", "delta", "rank"
    );
    let mut any_failed = false;
    for (e, n) in rec.effects.iter().zip(names) {
        let cells: [String; 3] =
            std::array::from_fn(
                |level| match (e.failed_runs[level], e.finite_mean_sn[level]) {
                    (0, Some(m)) => format!("{m:.4}"),
                    (0, None) => "+inf".to_string(),
                    (k, _) => {
                        any_failed = true;
                        format!("{k}/{} failed", e.runs[level])
                    }
                },
            );
        let delta = shown_delta(e).map_or_else(|| "—".to_string(), |d| format!("{d:.4}"));
        println!(
            "  {n:<8} {:>12} {:>12} {:>12} {delta:>8} {:>5}",
            cells[0], cells[1], cells[2], e.rank
        );
    }
    if any_failed {
        println!(
            "  (\"k/n failed\": k of the level's n runs gave no usable cost, S/N −∞; the \
             level ranks below every level without failures)"
        );
    }
}

/// A factor's spread of S/N to show: `None` when a level holds a failed or a perfect run,
/// where the ranking's spread is a score, not a number of dB.
fn shown_delta(e: &control::taguchi::MainEffect) -> Option<f64> {
    let all_finite =
        e.failed_runs.iter().all(|&k| k == 0) && e.finite_mean_sn.iter().all(Option::is_some);
    (all_finite && e.delta.is_finite()).then_some(e.delta)
}
