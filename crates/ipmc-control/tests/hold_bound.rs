//! The hold-time bound checked, not believed: against an independent LP (scipy's HiGHS) at
//! sample periods from 0.1 ms to 50 ms; its witness re-simulated and its certificate re-checked
//! here from the plant's impulse response (not through the crate's own checks); monotone in
//! the band; and never beaten by a controller of the project.

use ipmc_control::bound::{HoldBound, HoldProblem, hold_bound};
use ipmc_control::closed_loop::{LoopOptions, simulate};
use ipmc_control::metrics::{Band, held_in_band_s};
use ipmc_control::mpc::Mpc;
use ipmc_control::pid::Pid;
use ipmc_plant::{DiscreteSystem, IpmcModel, Limit, TransferFunction};
use proptest::prelude::*;

/// Band excursion (mm) a re-simulated witness may show: the simulator's rounding is ~1e-11 of
/// the output on these plants (the realisation's test), a micrometre of band is 1e-3 mm.
const WITNESS_TOL_MM: f64 = 1e-6;

fn relaxing(ts: f64) -> TransferFunction {
    IpmcModel::default().discretize(ts).unwrap()
}

fn problem(plant: &TransferFunction, r: f64, delta: f64) -> HoldProblem {
    HoldProblem::builder(plant.clone(), r)
        .band(Band::mm(delta).unwrap())
        .build()
        .unwrap()
}

/// The witness through the plant's simulator, from scratch: within the limit on every
/// sample, within the band on every held sample `first..=K`.
fn check_witness(plant: &TransferFunction, b: &HoldBound, r: f64, delta: f64, first: usize) {
    assert_eq!(b.u.len(), b.samples);
    assert!(b.u.iter().all(|u| u.abs() <= 3.0), "limit");
    let mut sim = plant.simulator();
    let mut worst = f64::NEG_INFINITY;
    for k in 0..=b.samples {
        let y = sim.output();
        if k >= first {
            worst = worst.max((y - r).abs() - delta);
        }
        if k < b.samples {
            sim.step(b.u[k]);
        }
    }
    assert!(
        worst <= WITNESS_TOL_MM,
        "witness leaves the band by {worst} mm"
    );
}

/// The certificate from scratch: `Tᵀw` by the dense convolution with the impulse response
/// (ipmc-plant's `impulse_response`), the ratio `(r·Σw − δ‖w‖₁)/‖Tᵀw‖₁` above the limit, and
/// equal to what the crate reports.
fn check_certificate(plant: &TransferFunction, b: &HoldBound, r: f64, delta: f64) {
    let c = b.certificate.as_ref().expect("a certificate");
    let k = c.samples;
    assert_eq!(k, b.samples + 1, "the certificate is for K* + 1");
    assert_eq!(c.w.len(), k + 1 - c.first_sample);
    let h: Vec<f64> = plant.impulse_response(k + 1);
    assert!(
        h[0].abs() <= f64::EPSILON,
        "strictly proper: h[0] = {}",
        h[0]
    );
    let mut den = 0.0;
    for j in 0..k {
        let g: f64 = (c.first_sample.max(j + 1)..=k)
            .map(|i| c.w[i - c.first_sample] * h[i - j])
            .sum();
        den += g.abs();
    }
    let num = r * c.w.iter().sum::<f64>() - delta * c.w.iter().map(|v| v.abs()).sum::<f64>();
    let ratio = num / den;
    assert!(ratio > 3.0, "the certificate proves only {ratio} V");
    assert!(
        (ratio - c.peak_lower_bound_v).abs() <= 1e-6 * ratio,
        "{ratio} vs reported {}",
        c.peak_lower_bound_v
    );
}

/// Every case of `hold_bound_highs_ts.json` (gen_hold_bound_ts.py: HiGHS on scipy's own
/// discretisation, ts = 0.1 ms … 50 ms): K* to the sample (±1: two discretisations and two
/// solvers' tolerances), the witness re-simulated and the certificate re-checked.
#[test]
fn hold_bound_matches_highs_at_every_sample_period() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/hold_bound_highs_ts.json"
    ))
    .expect("reference file");
    let reference: serde_json::Value = serde_json::from_str(&text).expect("json");
    let p = &reference["plant"];
    let model = IpmcModel::builder()
        // The reference is in metres with y_mm = alpha·y: its plant in mm.
        .gain(p["gain_m_per_v"].as_f64().unwrap() * p["alpha"].as_f64().unwrap())
        .tau1_s(p["tau1_s"].as_f64().unwrap())
        .beta(p["beta"].as_f64().unwrap())
        .tau_r_s(p["tau_r_s"].as_f64().unwrap())
        .build()
        .unwrap();
    let cases = reference["cases"].as_array().unwrap();
    for case in cases {
        let f = |k: &str| case[k].as_f64().unwrap();
        let (ts, r, delta) = (f("ts_s"), f("r_mm"), f("delta_mm"));
        let name = format!("{} at {ts} s", case["name"].as_str().unwrap());
        let plant = model.discretize(ts).unwrap();
        let p = HoldProblem::builder(plant.clone(), r)
            .band(Band::mm(delta).unwrap())
            .settle_s(f("settle_s"))
            .limit(Limit::symmetric(f("limit_v")).unwrap())
            .build()
            .unwrap();
        let b = hold_bound(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
        let first = case["first_constrained_sample"].as_u64().unwrap() as usize;
        match case["bound_samples"].as_u64() {
            None => {
                assert_eq!(b.bound_s, None, "{name}");
                assert!(b.certificate.is_some(), "{name}");
            }
            Some(k) => {
                let ours = b.samples as i64;
                eprintln!("{name}: K* = {ours} (HiGHS {k})");
                assert!(
                    (ours - k as i64).abs() <= 1,
                    "{name}: K* = {ours}, HiGHS {k}"
                );
                assert!(!b.held_to_horizon, "{name}");
                check_witness(&plant, &b, r, delta, first);
                check_certificate(&plant, &b, r, delta);
            }
        }
    }
    let mut sample_periods: Vec<f64> = cases.iter().map(|c| c["ts_s"].as_f64().unwrap()).collect();
    sample_periods.dedup();
    for ts in [1e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2, 5e-2] {
        assert!(sample_periods.contains(&ts), "no reference at ts = {ts}");
    }
}

/// Monotone in the band, on a sweep of bands for three setpoints (a wider band admits every
/// input a narrower one does): the r = 1 mm gave 88.67 s at ±1 % and 59.31 s at ±5 %.
#[test]
fn the_bound_grows_with_the_band() {
    let plant = relaxing(0.01);
    for r in [1.0, 5.0, 12.0] {
        let mut last = 0;
        for percent in [0.5, 1.0, 2.0, 3.0, 5.0, 8.0] {
            let b = hold_bound(&problem(&plant, r, percent / 100.0 * r)).unwrap();
            assert!(
                b.samples >= last,
                "r = {r}: ±{percent} % gives {} < {last}",
                b.samples
            );
            last = b.samples;
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]
    /// Monotone in the band for any setpoint and pair of bands (at 20 ms, to keep it quick).
    #[test]
    fn a_wider_band_never_shortens_the_bound(
        r in 2.0..17.0f64,
        narrow in 0.2..5.0f64,
        extra in 0.0..5.0f64,
    ) {
        let plant = relaxing(0.02);
        let a = hold_bound(&problem(&plant, r, narrow / 100.0 * r)).unwrap();
        let b = hold_bound(&problem(&plant, r, (narrow + extra) / 100.0 * r)).unwrap();
        prop_assert!(a.samples <= b.samples, "{} > {}", a.samples, b.samples);
    }
}

/// The case at 10 ms: r = 1 mm, ±2 % was reported as 74.88 s with a peak of 2.69 V
/// (the search stopped below the limit). The witness's peak must be at the limit's edge (the
/// next sample needs more than the limit, certified), and HiGHS's K* is 8990 (in the
/// reference file, checked above).
#[test]
fn a_small_setpoint_is_searched_to_the_limit() {
    let plant = relaxing(0.01);
    let b = hold_bound(&problem(&plant, 1.0, 0.02)).unwrap();
    assert!(b.witness_peak_v > 2.99, "peak {}", b.witness_peak_v);
    check_certificate(&plant, &b, 1.0, 0.02);
    check_witness(&plant, &b, 1.0, 0.02, 50);
}

/// The hold of a controller on `plant`, measured like the bound.
fn hold_of(
    plant: &TransferFunction,
    c: &mut dyn ipmc_control::Controller,
    r: f64,
    delta: f64,
    run_s: f64,
) -> f64 {
    let ts = plant.ts_s();
    let reference = vec![r; (run_s / ts).ceil() as usize];
    let trace = simulate(
        &mut plant.simulator(),
        c,
        &reference,
        &LoopOptions::new(ts).unwrap(),
    )
    .unwrap();
    held_in_band_s(&trace, Band::mm(delta).unwrap(), 0.5)
}

/// No controller of the project holds longer than the bound: the paper's PID (at 1 ms, where
/// the old bound said 1.93 s and the PID held 12.6 s, and at 10 ms) and the MPC (at 10 ms),
/// over setpoints and bands.
#[test]
fn no_controller_beats_the_bound() {
    for (ts, cases) in [
        // (r, band %, also the MPC)
        (1e-3, vec![(5.0, 2.0, false), (8.0, 5.0, false)]),
        (
            1e-2,
            vec![
                (3.0, 1.0, true),
                (5.0, 2.0, false),
                (8.0, 5.0, true),
                (12.0, 2.0, false),
            ],
        ),
    ] {
        let plant = relaxing(ts);
        for (r, percent, with_mpc) in cases {
            let delta = percent / 100.0 * r;
            let bound = hold_bound(&problem(&plant, r, delta)).unwrap();
            let t = bound.bound_s.unwrap();
            let mut pid = Pid::paper(0.0032, 11.14, 0.00625, ts).unwrap();
            let pid_hold = hold_of(&plant, &mut pid, r, delta, t + 3.0);
            assert!(
                pid_hold <= t + 1e-9,
                "ts {ts}, r {r}, ±{percent} %: PID {pid_hold} > bound {t}"
            );
            if with_mpc {
                let mut mpc = Mpc::builder(plant.clone())
                    .band(Band::mm(delta).unwrap())
                    .build()
                    .unwrap();
                let mpc_hold = hold_of(&plant, &mut mpc, r, delta, t + 3.0);
                assert!(
                    mpc_hold <= t + 1e-9,
                    "ts {ts}, r {r}, ±{percent} %: MPC {mpc_hold} > bound {t}"
                );
                assert_eq!(mpc.solve_counts().1, 0, "MPC solver failures");
            }
        }
    }
}

/// The hold-map cell: r = 1 mm, ±5 % at 10 ms, where the MPC held 62.30 s beyond a
/// "bound" of 59.31 s.
#[test]
fn the_mpc_does_not_beat_the_bound_at_a_small_setpoint() {
    let plant = relaxing(0.01);
    let delta = 0.05;
    let t = hold_bound(&problem(&plant, 1.0, delta))
        .unwrap()
        .bound_s
        .unwrap();
    let mut mpc = Mpc::builder(plant.clone())
        .band(Band::mm(delta).unwrap())
        .build()
        .unwrap();
    let hold = hold_of(&plant, &mut mpc, 1.0, delta, t + 3.0);
    assert!(hold <= t + 1e-9, "MPC {hold} > bound {t}");
}

/// A certificate altered by the caller no longer proves anything beyond what it shows.
#[test]
fn a_tampered_certificate_does_not_check() {
    use ipmc_control::bound::certified_peak_v;
    let plant = relaxing(0.01);
    let p = problem(&plant, 5.0, 0.1);
    let b = hold_bound(&p).unwrap();
    let mut c = b.certificate.unwrap();
    assert!(certified_peak_v(&p, &c) > 3.0);
    c.w.pop();
    assert!(certified_peak_v(&p, &c) <= 0.0);
    c.w.push(0.0);
    c.w.iter_mut().for_each(|v| *v = -*v);
    assert!(certified_peak_v(&p, &c) <= 3.0);
}

/// The MPC at the plant's 1 kHz (its internal model in the delta-operator basis): every QP
/// solved, and the simulated output in the band from the settling instant to the run's end.
#[test]
fn the_mpc_at_one_kilohertz_solves_every_qp_and_holds() {
    let ts = 1e-3;
    let plant = relaxing(ts);
    let mut mpc = Mpc::builder(plant.clone())
        .horizon_s(1.0)
        .band(Band::mm(0.1).unwrap())
        .build()
        .unwrap();
    let hold = hold_of(&plant, &mut mpc, 5.0, 0.1, 2.0);
    let (solved, failed) = mpc.solve_counts();
    assert_eq!((solved, failed), (2000, 0));
    approx::assert_abs_diff_eq!(hold, 1.999, epsilon = 1e-9);
}
