//! Tests of the Taguchi search and its parts.

use super::effects::predicted_sn;
use super::*;
use crate::{Error, Result};
use approx::{assert_abs_diff_eq, assert_relative_eq};
use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};

fn is_pos_inf(x: f64) -> bool {
    x.is_infinite() && x > 0.0
}

fn is_neg_inf(x: f64) -> bool {
    x.is_infinite() && x < 0.0
}

/// Every pair of columns has every level pair, each equally often.
fn assert_orthogonal<const C: usize>(table: &[[u8; C]], levels: &[usize; C]) {
    for i in 0..C {
        for j in (i + 1)..C {
            let mut counts: HashMap<(u8, u8), usize> = HashMap::new();
            for row in table {
                *counts.entry((row[i], row[j])).or_default() += 1;
            }
            assert_eq!(counts.len(), levels[i] * levels[j], "columns {i}, {j}");
            let expected = table.len() / (levels[i] * levels[j]);
            assert!(
                counts.values().all(|&c| c == expected),
                "columns {i}, {j}: {counts:?}"
            );
        }
    }
}

#[test]
fn arrays_are_orthogonal() {
    assert_orthogonal(&L9, &[3; 4]);
    let mut l18_levels = [3; 8];
    l18_levels[0] = 2;
    assert_orthogonal(&L18, &l18_levels);
    assert_orthogonal(&L27, &[3; 13]);
}

#[test]
fn array_views_have_the_three_level_columns() {
    for array in Array::ALL {
        let rows: Vec<&[u8]> = (0..array.runs()).filter_map(|r| array.row(r)).collect();
        assert_eq!(rows.len(), array.runs(), "{array}");
        assert!(array.row(array.runs()).is_none());
        for row in &rows {
            assert_eq!(row.len(), array.columns(), "{array}");
            assert!(row.iter().all(|&l| usize::from(l) < LEVELS));
        }
        // Each level appears equally often in every column.
        for col in 0..array.columns() {
            for level in 0..3u8 {
                let n = rows.iter().filter(|r| r[col] == level).count();
                assert_eq!(n, array.runs() / 3, "{array} column {col}");
            }
        }
    }
    assert_eq!(Array::L18.row(4), Some(&L18[4][1..]));
    assert_eq!(Array::L27.to_string(), "L27");
    assert_eq!(Array::default(), Array::L9);
}

#[test]
fn l27_is_the_standard_table() {
    // Rows 4 and 10 of Taguchi's table (1-based levels).
    let row4 = [1, 2, 2, 2, 1, 1, 1, 2, 2, 2, 3, 3, 3];
    let row10 = [2, 1, 2, 3, 1, 2, 3, 1, 2, 3, 1, 2, 3];
    assert!(L27[3].iter().zip(row4).all(|(&a, b)| a + 1 == b));
    assert!(L27[9].iter().zip(row10).all(|(&a, b)| a + 1 == b));
    // The first four columns are L9, each row three times.
    for (i, row) in L27.iter().enumerate() {
        assert_eq!(row[..4], L9[i / 3], "run {i}");
    }
}

#[test]
fn factor_levels() {
    let f = Factor::linear("kp", 1.0, 3.0).unwrap();
    assert_eq!(f.name(), "kp");
    assert_eq!(f.scale(), Scale::Linear);
    let l = f.levels();
    assert_relative_eq!(l[0], 1.0);
    assert_relative_eq!(l[1], 2.0);
    assert_relative_eq!(l[2], 3.0);
    let g = Factor::log("gamma1", 1e-3, 1e3).unwrap();
    let l = g.levels();
    assert_relative_eq!(l[0], 1e-3);
    assert_relative_eq!(l[1], 1.0, max_relative = 1e-12);
    assert_relative_eq!(l[2], 1e3);
    assert_relative_eq!(g.low(), 1e-3);
    assert_relative_eq!(g.high(), 1e3);
}

#[test]
fn bad_factors_are_typed_errors() {
    let invalid = |r: Result<Factor>, which: &str| match r {
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter { name, .. })) => {
            assert_eq!(name, which)
        }
        other => panic!("expected InvalidParameter({which}), got {other:?}"),
    };
    invalid(Factor::linear("x", f64::NAN, 1.0), "factor.low");
    invalid(Factor::linear("x", 0.0, f64::INFINITY), "factor.high");
    invalid(Factor::linear("x", 1.0, 1.0), "factor.high");
    invalid(Factor::linear("x", 2.0, 1.0), "factor.high");
    invalid(Factor::linear("x", -f64::MAX, f64::MAX), "factor.high");
    invalid(Factor::log("x", 0.0, 1.0), "factor.low");
    invalid(Factor::log("x", -1.0, 1.0), "factor.low");
    assert!(Factor::linear("x", -1.0, 1.0).is_ok());
}

#[test]
fn sn_formulas_match_hand_values() {
    // mean(y²) = 14/3
    assert_relative_eq!(
        smaller_the_better(&[1.0, 2.0, 3.0]).unwrap(),
        -10.0 * (14.0_f64 / 3.0).log10(),
        max_relative = 1e-12
    );
    assert_abs_diff_eq!(smaller_the_better(&[0.1]).unwrap(), 20.0, epsilon = 1e-12);
    assert_abs_diff_eq!(
        smaller_the_better(&[-10.0]).unwrap(),
        -20.0,
        epsilon = 1e-12
    );
    // mean(1/y²) = (1 + 1/4)/2 = 0.625
    assert_relative_eq!(
        larger_the_better(&[1.0, 2.0]).unwrap(),
        -10.0 * 0.625_f64.log10(),
        max_relative = 1e-12
    );
    assert_abs_diff_eq!(larger_the_better(&[10.0]).unwrap(), 20.0, epsilon = 1e-12);
    // ȳ = 10, s² = (1 + 0 + 1)/2 = 1 (sample variance)
    assert_abs_diff_eq!(
        nominal_the_best(&[9.0, 10.0, 11.0]).unwrap(),
        20.0,
        epsilon = 1e-12
    );
    // ȳ = 1.5, s² = 0.5
    assert_relative_eq!(
        nominal_the_best(&[1.0, 2.0]).unwrap(),
        10.0 * (2.25_f64 / 0.5).log10(),
        max_relative = 1e-12
    );
    // Scale invariance, and no overflow for huge responses.
    assert_abs_diff_eq!(
        nominal_the_best(&[9e300, 10e300, 11e300]).unwrap(),
        20.0,
        epsilon = 1e-9
    );
    assert_abs_diff_eq!(
        smaller_the_better(&[1e200]).unwrap(),
        -4000.0,
        epsilon = 1e-9
    );
    assert_abs_diff_eq!(
        larger_the_better(&[1e-200]).unwrap(),
        -4000.0,
        epsilon = 1e-9
    );
    // The enum dispatches.
    assert_abs_diff_eq!(
        SignalToNoise::NominalTheBest
            .ratio(&[9.0, 10.0, 11.0])
            .unwrap(),
        20.0,
        epsilon = 1e-12
    );
    assert_eq!(SignalToNoise::default(), SignalToNoise::SmallerTheBetter);
    assert_eq!(
        SignalToNoise::LargerTheBetter.to_string(),
        "larger-the-better"
    );
}

#[test]
fn sn_special_cases() {
    assert!(is_pos_inf(smaller_the_better(&[0.0, 0.0]).unwrap()));
    assert!(is_neg_inf(larger_the_better(&[0.0, 1.0]).unwrap()));
    assert!(is_pos_inf(nominal_the_best(&[3.0, 3.0]).unwrap()));
    assert!(is_neg_inf(nominal_the_best(&[0.0, 0.0]).unwrap()));
    assert!(is_neg_inf(nominal_the_best(&[-1.0, 1.0]).unwrap()));
    for sn in [
        SignalToNoise::SmallerTheBetter,
        SignalToNoise::LargerTheBetter,
        SignalToNoise::NominalTheBest,
    ] {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(is_neg_inf(sn.ratio(&[1.0, bad]).unwrap()), "{sn}");
        }
        assert!(matches!(
            sn.ratio(&[]),
            Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "responses.len",
                ..
            }))
        ));
    }
    // One replicate: nominal-the-best has no sample variance.
    assert!(matches!(
        nominal_the_best(&[1.0]),
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
            name: "responses.len",
            ..
        }))
    ));
    assert!(smaller_the_better(&[1.0]).is_ok());
}

/// S/N = Σ_j table_j[level_j] for each run of `array`: an additive function of the levels.
fn additive_sn(array: Array, table: &[[f64; 3]]) -> Vec<f64> {
    (0..array.runs())
        .map(|r| {
            let row = array.row(r).unwrap();
            table.iter().zip(row).map(|(t, &l)| t[usize::from(l)]).sum()
        })
        .collect()
}

#[test]
fn main_effects_recover_a_separable_function() {
    let table = [
        [1.0, 5.0, 2.0],
        [9.0, 0.0, 3.0],
        [0.0, 0.5, 1.0],
        [-2.0, -1.0, -3.0],
        [4.0, 4.5, 0.0],
        [0.0, 0.1, 0.2],
        [7.0, 1.0, 2.0],
        [1.0, 2.0, 3.0],
        [3.0, 2.0, 1.0],
        [0.5, 8.0, 0.0],
        [2.0, 2.5, 1.5],
        [6.0, 0.0, 0.0],
        [0.0, 0.0, 0.3],
    ];
    for array in Array::ALL {
        let k = array.columns();
        let sn = additive_sn(array, &table[..k]);
        let effects = main_effects(array, k, &sn).unwrap();
        let total: f64 = sn.iter().sum::<f64>() / sn.len() as f64;
        for (j, (e, t)) in effects.iter().zip(&table).enumerate() {
            let t_mean = t.iter().sum::<f64>() / 3.0;
            for (mean, tl) in e.mean_sn.iter().zip(t) {
                // level mean = grand mean + (t[l] − mean of t): orthogonality.
                assert_abs_diff_eq!(*mean, total + tl - t_mean, epsilon = 1e-12);
            }
            let argmax = (0..3).max_by(|&a, &b| t[a].total_cmp(&t[b])).unwrap();
            assert_eq!(e.best_level, argmax, "{array} factor {j}");
            let spread = t.iter().copied().fold(f64::MIN, f64::max)
                - t.iter().copied().fold(f64::MAX, f64::min);
            assert_abs_diff_eq!(e.delta, spread, epsilon = 1e-12);
        }
        // The ranking follows the deltas.
        let order = ranking(&effects);
        for w in order.windows(2) {
            assert!(effects[w[0]].delta >= effects[w[1]].delta);
        }
        let mut ranks: Vec<usize> = effects.iter().map(|e| e.rank).collect();
        ranks.sort_unstable();
        assert_eq!(ranks, (1..=k).collect::<Vec<_>>());
        // The additive prediction is exact for an additive S/N.
        let best: f64 = table[..k]
            .iter()
            .map(|t| t.iter().copied().fold(f64::MIN, f64::max))
            .sum();
        assert_abs_diff_eq!(predicted_sn(&sn, &effects), best, epsilon = 1e-9);
    }
    // L9, 4 factors: deltas 4, 9, 1, 2 → ranks 2, 1, 4, 3.
    let effects = main_effects(Array::L9, 4, &additive_sn(Array::L9, &table[..4])).unwrap();
    let ranks: Vec<usize> = effects.iter().map(|e| e.rank).collect();
    assert_eq!(ranks, [2, 1, 4, 3]);
    assert_eq!(ranking(&effects), [1, 0, 3, 2]);
}

#[test]
fn main_effects_ties_prefer_the_middle_level() {
    let effects = main_effects(Array::L9, 2, &[0.0; 9]).unwrap();
    assert!(effects.iter().all(|e| e.best_level == 1));
    assert_abs_diff_eq!(effects[0].delta, 0.0);
}

#[test]
fn main_effects_rank_failed_runs_worst() {
    // Factor 0 alone would be best at level 2 (60 dB); but run 0 (levels 0, 0) and run 8
    // (levels 2, 2) failed, so its levels 0 and 2 each hold a failure: level 1 wins.
    let mut sn = additive_sn(Array::L9, &[[50.0, 0.0, 60.0], [0.0; 3]]);
    sn[0] = f64::NAN;
    sn[8] = f64::NEG_INFINITY;
    let effects = main_effects(Array::L9, 2, &sn).unwrap();
    assert_eq!(effects[0].best_level, 1);
    assert!(
        effects
            .iter()
            .all(|e| e.mean_sn.iter().all(|v| v.is_finite()))
    );
    assert!(effects.iter().all(|e| e.delta.is_finite()));
    assert!(effects[0].mean_sn[0] < -SN_CAP_DB / 4.0);
    // What a table shows: the failures counted, the means over the finite runs.
    assert_eq!(effects[0].runs, [3, 3, 3]);
    assert_eq!(effects[0].failed_runs, [1, 0, 1]);
    assert_eq!(effects[1].failed_runs, [1, 0, 1]);
    // Factor 0's level 0 kept runs 1 and 2 (50 dB each, factor 1 adds 0).
    assert_abs_diff_eq!(effects[0].finite_mean_sn[0].unwrap(), 50.0, epsilon = 1e-9);
    assert_abs_diff_eq!(effects[0].finite_mean_sn[1].unwrap(), 0.0, epsilon = 1e-9);
    assert_abs_diff_eq!(effects[0].finite_mean_sn[2].unwrap(), 60.0, epsilon = 1e-9);
    // +∞ (a perfect run) is capped, not NaN.
    let mut sn = vec![0.0; 9];
    sn[4] = f64::INFINITY;
    let effects = main_effects(Array::L9, 4, &sn).unwrap();
    assert_eq!(effects[0].best_level, 1);
    assert!(effects.iter().all(|e| e.delta.is_finite()));
}

#[test]
fn main_effects_check_sizes() {
    assert!(matches!(
        main_effects(Array::L9, 5, &[0.0; 9]),
        Err(Error::Tuning { .. })
    ));
    assert!(matches!(
        main_effects(Array::L9, 0, &[0.0; 9]),
        Err(Error::Tuning { .. })
    ));
    assert!(matches!(
        main_effects(Array::L9, 2, &[0.0; 8]),
        Err(Error::Tuning { .. })
    ));
    assert!(main_effects(Array::L18, 7, &[0.0; 18]).is_ok());
}

fn bowl(p: &[f64]) -> Vec<f64> {
    vec![(p[0] - 2.0).powi(2) + (p[1] + 1.0).powi(2)]
}

fn bowl_factors() -> [Factor; 2] {
    [
        Factor::linear("x", -5.0, 5.0).unwrap(),
        Factor::linear("y", -5.0, 5.0).unwrap(),
    ]
}

#[test]
fn refinement_converges_on_a_bowl() {
    for array in Array::ALL {
        let result = TaguchiSearch::builder()
            .array(array)
            .iterations(40)
            .build()
            .unwrap()
            .run(&bowl_factors(), bowl)
            .unwrap();
        assert_abs_diff_eq!(result.best[0], 2.0, epsilon = 1e-3);
        assert_abs_diff_eq!(result.best[1], -1.0, epsilon = 1e-3);
        assert!(
            result.best_response < 1e-6,
            "{array}: {}",
            result.best_response
        );
        assert_eq!(result.termination, Termination::Converged, "{array}");
        assert_eq!(result.iterations, result.history.len());
        // 0.5ⁿ < 1e-4 first at n = 14.
        assert_eq!(result.iterations, 14, "{array}");
        let expected: usize = result
            .history
            .iter()
            .map(|h| array.runs() + usize::from(h.confirmation_row.is_none()))
            .sum();
        assert_eq!(result.evaluations, expected);
        // The levels stay inside the original range, and each iteration's best level is
        // consistent with its effects.
        for h in &result.history {
            assert_eq!(h.rows.len(), array.runs());
            assert_eq!(h.levels.len(), 2);
            for l in &h.levels {
                assert!(l[0] >= -5.0 && l[2] <= 5.0 && l[0] <= l[1] && l[1] <= l[2]);
            }
            assert_eq!(h.confirmation.levels, h.best_levels);
            assert_eq!(h.ranking().len(), 2);
        }
        // The best S/N is the best of everything evaluated.
        let top = result
            .history
            .iter()
            .flat_map(|h| h.rows.iter().chain(std::iter::once(&h.confirmation)))
            .map(|e| e.sn)
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(result.best_sn >= top);
    }
}

#[test]
fn first_iteration_is_the_textbook_experiment() {
    let result = TaguchiSearch::builder()
        .iterations(1)
        .build()
        .unwrap()
        .run(&bowl_factors(), bowl)
        .unwrap();
    assert_eq!(result.termination, Termination::MaxIterations);
    let h = &result.history[0];
    assert_eq!(h.levels, vec![[-5.0, 0.0, 5.0], [-5.0, 0.0, 5.0]]);
    for (run, e) in h.rows.iter().enumerate() {
        let row = L9[run];
        let p = [
            h.levels[0][usize::from(row[0])],
            h.levels[1][usize::from(row[1])],
        ];
        assert_eq!(e.parameters, p);
        assert_eq!(e.responses, bowl(&p));
        assert_abs_diff_eq!(e.sn, -10.0 * (bowl(&p)[0].powi(2)).log10(), epsilon = 1e-9);
    }
    // x: level 0 (x = 0) is nearest 2; y: level 1 (y = 0) is nearest −1.
    assert_eq!(h.best_levels, [1, 1]);
    // (0, 0) is run 4 of the first two L9 columns (levels 1, 1): reused, not repeated.
    assert_eq!(h.confirmation_row, Some(4));
    assert_eq!(result.evaluations, 9);
    assert_eq!(result.best, [0.0, 0.0]);
    assert_abs_diff_eq!(result.best_response, 5.0);
}

#[test]
fn refinement_converges_with_log_factors() {
    let target = [0.02_f64, 50.0, 3.0];
    let factors = [
        Factor::log("kp", 1e-3, 1e3).unwrap(),
        Factor::log("ki", 1e-3, 1e3).unwrap(),
        Factor::log("kd", 1e-3, 1e3).unwrap(),
    ];
    let objective = |p: &[f64]| {
        vec![
            p.iter()
                .zip(target)
                .map(|(x, t)| (x / t).ln().powi(2))
                .sum::<f64>(),
        ]
    };
    let result = TaguchiSearch::builder()
        .iterations(40)
        .tolerance(1e-6)
        .build()
        .unwrap()
        .run(&factors, objective)
        .unwrap();
    assert_eq!(result.termination, Termination::Converged);
    for (x, t) in result.best.iter().zip(target) {
        assert_relative_eq!(*x, t, max_relative = 1e-4);
    }
    for h in &result.history {
        for l in &h.levels {
            assert!(l[0] >= 1e-3 && l[2] <= 1e3 && l[0] > 0.0);
        }
    }
}

#[test]
fn ranges_are_clamped_to_the_original_range() {
    // The optimum (x = 10) lies outside 0..=1: the search ends at the boundary.
    let factors = [Factor::linear("x", 0.0, 1.0).unwrap()];
    let result = TaguchiSearch::default()
        .run(&factors, |p| vec![(p[0] - 10.0).abs()])
        .unwrap();
    assert_abs_diff_eq!(result.best[0], 1.0);
    for h in &result.history {
        assert!(h.levels[0][0] >= 0.0 && h.levels[0][2] <= 1.0);
        assert_eq!(h.best_levels, [2]);
    }
    // The width still shrinks by the factor each iteration (the window is translated).
    let w = |h: &IterationRecord| h.levels[0][2] - h.levels[0][0];
    assert_abs_diff_eq!(w(&result.history[1]), 0.5, epsilon = 1e-15);
    assert_abs_diff_eq!(w(&result.history[2]), 0.25, epsilon = 1e-15);
}

#[test]
fn larger_the_better_and_replicates() {
    // Maximise a bump, two replicates per point (e.g. two reference signals).
    let factors = bowl_factors();
    let result = TaguchiSearch::builder()
        .sn(SignalToNoise::LargerTheBetter)
        .replicates(2)
        .build()
        .unwrap()
        .run(&factors, |p| {
            let b = 1.0 / (1.0 + bowl(p)[0]);
            vec![b, 2.0 * b]
        })
        .unwrap();
    assert_abs_diff_eq!(result.best[0], 2.0, epsilon = 1e-3);
    assert_abs_diff_eq!(result.best[1], -1.0, epsilon = 1e-3);
    assert_abs_diff_eq!(result.best_response, 1.5, epsilon = 1e-5);
    assert!(
        result
            .history
            .iter()
            .all(|h| h.rows.iter().all(|r| r.responses.len() == 2))
    );
}

#[test]
fn nominal_the_best_search() {
    // Replicates y·(1 ± 0.1) plus a noise term that vanishes at x = 1: S/N is best there.
    let factors = [Factor::linear("x", -3.0, 3.0).unwrap()];
    let result = TaguchiSearch::builder()
        .sn(SignalToNoise::NominalTheBest)
        .replicates(3)
        .build()
        .unwrap()
        .run(&factors, |p| {
            let spread = 0.1 + (p[0] - 1.0).powi(2);
            vec![10.0 - spread, 10.0, 10.0 + spread]
        })
        .unwrap();
    assert_abs_diff_eq!(result.best[0], 1.0, epsilon = 1e-3);
}

#[test]
fn the_search_is_deterministic_and_ordered() {
    let factors = [
        Factor::linear("a", -1.0, 4.0).unwrap(),
        Factor::log("b", 1e-2, 1e2).unwrap(),
        Factor::linear("c", 0.0, 1.0).unwrap(),
    ];
    let objective = |p: &[f64]| {
        // Uneven work per call, to scramble the completion order across threads.
        let spin = (p[0].abs() * 1e4) as usize % 2000;
        let mut acc = 0.0_f64;
        for i in 0..spin {
            acc += (i as f64).sqrt();
        }
        std::hint::black_box(acc);
        vec![(p[0] - 1.3).powi(2) + (p[1].ln() - 0.7).powi(2) + (p[2] - 0.25).powi(2)]
    };
    let search = TaguchiSearch::builder().array(Array::L27).build().unwrap();
    let a = search.run(&factors, objective).unwrap();
    let b = search.run(&factors, objective).unwrap();
    assert_eq!(a, b);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let c = pool.install(|| search.run(&factors, objective)).unwrap();
    assert_eq!(a, c);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.best), bits(&c.best));
    // Every run's responses belong to its own parameters, in run order.
    for h in &a.history {
        for (run, e) in h.rows.iter().enumerate() {
            let levels: Vec<usize> = Array::L27.row(run).unwrap()[..3]
                .iter()
                .map(|&l| usize::from(l))
                .collect();
            assert_eq!(e.levels, levels);
            assert_eq!(e.responses, objective(&e.parameters));
        }
    }
}

#[test]
fn the_objective_is_called_once_per_evaluation() {
    let calls = AtomicUsize::new(0);
    let result = TaguchiSearch::builder()
        .iterations(5)
        .build()
        .unwrap()
        .run(&bowl_factors(), |p| {
            calls.fetch_add(1, Ordering::Relaxed);
            bowl(p)
        })
        .unwrap();
    assert_eq!(calls.load(Ordering::Relaxed), result.evaluations);
    assert_eq!(result.iterations, 5);
    assert_eq!(result.termination, Termination::MaxIterations);
}

#[test]
fn nan_responses_are_ranked_worst() {
    // The loop "diverges" (NaN, or +∞) for x > 2.5; the optimum x = 2.4 is near the edge.
    let factors = [
        Factor::linear("x", -5.0, 5.0).unwrap(),
        Factor::linear("y", -5.0, 5.0).unwrap(),
    ];
    let objective = |p: &[f64]| {
        if p[0] > 2.5 {
            vec![if p[1] > 0.0 { f64::NAN } else { f64::INFINITY }]
        } else {
            vec![(p[0] - 2.4).powi(2) + (p[1] + 1.0).powi(2)]
        }
    };
    let result = TaguchiSearch::builder()
        .iterations(40)
        .build()
        .unwrap()
        .run(&factors, objective)
        .unwrap();
    assert!(result.best_response.is_finite());
    assert!(result.best[0] <= 2.5);
    assert_abs_diff_eq!(result.best[1], -1.0, epsilon = 1e-3);
    let h0 = &result.history[0];
    // x = 5 runs failed: their S/N is −∞, level 2 of x is never chosen in iteration 1.
    for e in &h0.rows {
        if e.parameters[0] > 2.5 {
            assert!(is_neg_inf(e.sn));
            assert!(!e.is_finite());
        }
    }
    assert_ne!(h0.best_levels[0], 2);
    for h in &result.history {
        assert!(h.effects.iter().all(|e| e.delta.is_finite()));
        assert!(
            h.effects
                .iter()
                .all(|e| e.mean_sn.iter().all(|v| v.is_finite()))
        );
    }
}

#[test]
fn all_failed_is_an_error() {
    let r = TaguchiSearch::builder()
        .iterations(2)
        .build()
        .unwrap()
        .run(&bowl_factors(), |_| vec![f64::NAN]);
    match r {
        Err(Error::Tuning { reason }) => assert!(reason.contains("18 evaluations"), "{reason}"),
        other => panic!("expected Tuning, got {other:?}"),
    }
}

#[test]
fn bad_settings_are_typed_errors() {
    // Checked once, by `build`.
    let s = TaguchiSearch::builder();
    let name_of = |s: TaguchiSearchBuilder| match s.build() {
        Err(Error::InvalidParameter(ipmc_plant::InvalidParameter { name, .. })) => name,
        other => panic!("expected InvalidParameter, got {other:?}"),
    };
    assert_eq!(name_of(s.iterations(0)), "iterations");
    assert_eq!(name_of(s.replicates(0)), "replicates");
    for bad in [0.0, 1.0, -0.5, 1.5, f64::NAN, f64::INFINITY] {
        assert_eq!(name_of(s.shrink(bad)), "shrink");
    }
    for bad in [1.0, -1e-9, f64::NAN] {
        assert_eq!(name_of(s.tolerance(bad)), "tolerance");
    }
    // Nominal-the-best with one replicate.
    assert_eq!(name_of(s.sn(SignalToNoise::NominalTheBest)), "replicates");
    // Good settings are kept.
    let s = s
        .iterations(7)
        .shrink(0.7)
        .replicates(3)
        .tolerance(0.0)
        .sn(SignalToNoise::NominalTheBest)
        .array(Array::L18)
        .build()
        .unwrap();
    assert_eq!(s.iterations(), 7);
    assert_abs_diff_eq!(s.shrink(), 0.7);
    assert_eq!(s.replicates(), 3);
    assert_abs_diff_eq!(s.tolerance(), 0.0);
    assert_eq!(s.sn(), SignalToNoise::NominalTheBest);
    assert_eq!(s.array(), Array::L18);
    assert_eq!(
        TaguchiSearch::default(),
        TaguchiSearch::builder().build().unwrap()
    );
}

#[test]
fn bad_runs_are_typed_errors() {
    let x = Factor::linear("x", 0.0, 1.0).unwrap();
    let five = vec![x.clone(); 5];
    match TaguchiSearch::default().run(&five, |_| vec![1.0]) {
        Err(Error::Tuning { reason }) => {
            assert!(reason.contains('5') && reason.contains('4') && reason.contains("L9"));
        }
        other => panic!("expected Tuning, got {other:?}"),
    }
    assert!(
        TaguchiSearch::builder()
            .array(Array::L18)
            .build()
            .unwrap()
            .run(&five, |_| vec![1.0])
            .is_ok()
    );
    let fourteen = vec![x.clone(); 14];
    assert!(matches!(
        TaguchiSearch::builder()
            .array(Array::L27)
            .build()
            .unwrap()
            .run(&fourteen, |_| vec![1.0]),
        Err(Error::Tuning { .. })
    ));
    assert!(matches!(
        TaguchiSearch::default().run(&[], |_| vec![1.0]),
        Err(Error::Tuning { .. })
    ));
    // Nominal-the-best with one replicate: refused by build (bad_settings_are_typed_errors).
    // The objective returns the wrong number of responses.
    for reply in [vec![], vec![1.0, 2.0]] {
        match TaguchiSearch::default().run(std::slice::from_ref(&x), |_| reply.clone()) {
            Err(Error::Tuning { reason }) => assert!(reason.contains("responses"), "{reason}"),
            other => panic!("expected Tuning, got {other:?}"),
        }
    }
}
