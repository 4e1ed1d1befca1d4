//! ipmc-control end to end: the paper's simulated findings, honestly, and the limit's
//! guarantee as a property.

use ipmc_control::closed_loop::{LoopOptions, simulate};
use ipmc_control::metrics::{Band, DEFAULT_DWELL_S, hold_time, summarize};
use ipmc_control::mrac::Mrac;
use ipmc_control::pid::Pid;
use ipmc_plant::{IpmcModel, Limit, model};
use proptest::prelude::*;

const TS: f64 = 1e-3;

/// Eq. (2) as printed: holding 5 mm needs a slowly *falling* voltage, so no limit is reached.
#[test]
fn eq2_holds_with_a_falling_voltage() {
    let plant = model::paper_model_mm(TS).unwrap();
    let mut sim = plant.fixed_simulator::<2>().unwrap();
    let mut pid = Pid::builder(TS)
        .gains(0.1, 30.0, 0.0)
        .limit(Limit::none())
        .build()
        .unwrap();
    let r = vec![5.0; 100_000];
    let config = LoopOptions::builder(TS)
        .limit(Limit::none())
        .build()
        .unwrap();
    let trace = simulate(&mut sim, &mut pid, &r, &config).unwrap();
    let (u10, u99) = (trace.u[10_000], trace.u[99_000]);
    assert!(u99 < u10, "{u10} -> {u99}");
    assert!(u10 < 1.0 && u99 > 0.5);
    let h = hold_time(&trace, Band::PAPER, DEFAULT_DWELL_S);
    assert!(h.held_to_end);
}

/// The relaxing strip reproduces the phenomenon: held, then lost when the drive saturates.
#[test]
fn relaxing_strip_is_held_until_the_drive_saturates() {
    let plant = IpmcModel::builder()
        .tau_r_s(4.64)
        .build()
        .unwrap()
        .discretize(TS)
        .unwrap();
    let r = vec![5.0; 20_000];
    let config = LoopOptions::new(TS).unwrap();
    let mut sim = plant.fixed_simulator::<2>().unwrap();
    let mut pid = Pid::paper(0.0032, 11.14, 0.00625, TS).unwrap();
    let trace = simulate(&mut sim, &mut pid, &r, &config).unwrap();
    let h = hold_time(&trace, Band::PAPER, DEFAULT_DWELL_S);
    let (hold, sat) = (h.hold_time_s.unwrap(), h.saturation_time_s.unwrap());
    // The paper's 12.3 s, within the calibration's reach; saturation comes first.
    assert!((hold - 12.2).abs() < 0.5, "hold {hold}");
    assert!(sat <= hold);
    // An MRAC on the same plant holds about as long: tracking quality cannot buy time when
    // the plant dictates the holding voltage (r/K)(1 + t/τr).
    let mut sim = plant.fixed_simulator::<2>().unwrap();
    let mut mrac = Mrac::builder(TS).gammas([1e-5; 4]).build().unwrap();
    let trace = simulate(&mut sim, &mut mrac, &r, &config).unwrap();
    let mrac_hold = hold_time(&trace, Band::PAPER, DEFAULT_DWELL_S)
        .hold_time_s
        .unwrap();
    assert!(
        (mrac_hold - hold).abs() < 1.0,
        "MRAC {mrac_hold} vs PID {hold}"
    );
    // Without the limit the voltage climbs towards 20 V in 100 s (the paper's Fig. 13).
    let mut sim = plant.fixed_simulator::<2>().unwrap();
    let mut pid = Pid::builder(TS)
        .gains(0.0032, 11.14, 0.00625)
        .limit(Limit::none())
        .build()
        .unwrap();
    let free = simulate(
        &mut sim,
        &mut pid,
        &vec![5.0; 100_000],
        &LoopOptions::builder(TS)
            .limit(Limit::none())
            .build()
            .unwrap(),
    )
    .unwrap();
    let peak = summarize(&free).peak_voltage_v;
    assert!(peak > 15.0 && peak < 22.0, "{peak}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Whatever the gains and the reference, the applied voltage never leaves the limits.
    #[test]
    fn applied_voltage_never_leaves_the_limits(
        kp in -100.0..100.0f64,
        ki in -1e3..1e3f64,
        kd in -1.0..1.0f64,
        level in -20.0..20.0f64,
        limit in 0.1..10.0f64,
    ) {
        let plant = model::paper_model_mm(TS).unwrap();
        let mut sim = plant.fixed_simulator::<2>().unwrap();
        let sat = Limit::symmetric(limit).unwrap();
        let mut pid = Pid::builder(TS).gains(kp, ki, kd).limit(sat).build().unwrap();
        let config = LoopOptions::builder(TS).limit(sat).build().unwrap();
        let r = vec![level; 2000];
        // A diverging loop is an error, not a limit violation; otherwise check every sample.
        if let Ok(trace) = simulate(&mut sim, &mut pid, &r, &config) {
            prop_assert!(trace.u.iter().all(|u| u.abs() <= limit));
        }
        let mut sim = plant.fixed_simulator::<2>().unwrap();
        let mut mrac = Mrac::builder(TS).gammas([kp.abs(); 4]).limit(sat).build().unwrap();
        if let Ok(trace) = simulate(&mut sim, &mut mrac, &r, &config) {
            prop_assert!(trace.u.iter().all(|u| u.abs() <= limit));
        }
    }
}

/// The hold-time bound against scipy's HiGHS on the same problem (tests/data/gen_hold_bound.py,
/// bisection to the exact 10 ms sample): every case's K*, and our optimal input re-simulated
/// stays within the limit and the band from the settling instant to T*.
#[test]
fn hold_bound_matches_highs() {
    use ipmc_control::bound::{HoldProblem, hold_bound};
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/hold_bound_highs.json"
    ))
    .expect("reference file");
    let reference: serde_json::Value = serde_json::from_str(&text).expect("json");
    let p = &reference["plant"];
    let plant = IpmcModel::builder()
        // The reference is in metres with y_mm = alpha·y: its plant in mm.
        .gain(p["gain_m_per_v"].as_f64().unwrap() * p["alpha"].as_f64().unwrap())
        .tau1_s(p["tau1_s"].as_f64().unwrap())
        .beta(p["beta"].as_f64().unwrap())
        .tau_r_s(p["tau_r_s"].as_f64().unwrap())
        .build()
        .unwrap()
        .discretize(p["ts_s"].as_f64().unwrap())
        .unwrap();
    let cases = reference["cases"].as_array().unwrap();
    assert!(cases.len() >= 6);
    for case in cases {
        let f = |k: &str| case[k].as_f64().unwrap();
        let problem = HoldProblem::builder(plant.clone(), f("r_mm"))
            .band(Band::mm(f("delta_mm")).unwrap())
            .settle_s(f("settle_s"))
            .limit(Limit::symmetric(f("limit_v")).unwrap())
            .build()
            .unwrap();
        let b = hold_bound(&problem).unwrap();
        let name = case["name"].as_str().unwrap();
        match case["bound_samples"].as_u64() {
            None => assert_eq!(b.bound_s, None, "{name}"),
            Some(k) => {
                assert_eq!(b.samples as u64, k, "{name}: K*");
                approx::assert_abs_diff_eq!(b.bound_s.unwrap(), f("bound_s"), epsilon = 1e-9);
                // Our own optimum, re-simulated: in the limit (to the solver's 1e-7) and the
                // band (to 1e-6 mm) on every held sample.
                assert!(b.u.iter().all(|u| u.abs() <= 3.0 + 1e-6), "{name}");
                let k_s = case["first_constrained_sample"].as_u64().unwrap() as usize;
                let mut sim = plant.simulator();
                for (i, &u) in b.u.iter().enumerate() {
                    let y = ipmc_plant::DiscreteSystem::output(&sim);
                    if i >= k_s {
                        assert!(
                            (y - f("r_mm")).abs() <= f("delta_mm") + 1e-6,
                            "{name}: y[{i}] = {y}"
                        );
                    }
                    ipmc_plant::DiscreteSystem::step(&mut sim, u.clamp(-3.0, 3.0));
                }
            }
        }
    }
}

/// A case with an answer in closed form: exact tracking of the fully relaxing strip from t = 0
/// needs u(t) = (r/K)(1 + t/τr), 3 V at τr(L·K/r − 1) = 12.48 s; the optimum, free to pre-bias
/// the slow relaxation during the settling window, must do at least that well, and a vanishing
/// band cannot beat a ±2 % one.
#[test]
fn hold_bound_beats_exact_tracking_and_grows_with_the_band() {
    use ipmc_control::bound::{HoldProblem, hold_bound};
    let plant = IpmcModel::default().discretize(0.01).unwrap();
    let at = |band: f64| {
        let p = HoldProblem::builder(plant.clone(), 5.0)
            .band(Band::mm(band).unwrap())
            .build()
            .unwrap();
        hold_bound(&p).unwrap().bound_s.unwrap()
    };
    let (tight, two, five) = (at(1e-4), at(0.1), at(0.25));
    assert!(tight >= 4.8 * (3.0 * 6.0 / 5.0 - 1.0), "{tight}");
    assert!(tight <= two && two <= five, "{tight} {two} {five}");
}

/// The MPC on the calibrated relaxing strip at the camera rate holds within 1 % of the bound
/// computed for the same plant, setpoint, band and settling allowance.
#[test]
fn mpc_reaches_the_hold_bound() {
    use ipmc_control::bound::{HoldProblem, hold_bound};
    use ipmc_control::mpc::Mpc;
    let ts = 1.0 / 60.0;
    let plant = IpmcModel::builder()
        .tau_r_s(4.64)
        .build()
        .unwrap()
        .discretize(ts)
        .unwrap();
    let bound = hold_bound(
        &HoldProblem::builder(plant.clone(), 5.0)
            .band(Band::mm(0.1).unwrap())
            .build()
            .unwrap(),
    )
    .unwrap()
    .bound_s
    .unwrap();
    let mut mpc = Mpc::builder(plant.clone())
        .band(Band::mm(0.1).unwrap())
        .build()
        .unwrap();
    let r = vec![5.0; (16.0 / ts) as usize];
    let trace = simulate(
        &mut plant.simulator(),
        &mut mpc,
        &r,
        &LoopOptions::new(ts).unwrap(),
    )
    .unwrap();
    // The bound's definition: in the band from the settling instant (0.5 s) to T.
    let k_s = (0.5 / ts).ceil() as usize;
    let first_out = (k_s..trace.e.len())
        .find(|&k| trace.e[k].abs() > 0.1)
        .expect("the hold ends within the run");
    let hold = (first_out - 1) as f64 * ts;
    assert!(
        hold >= 0.99 * bound,
        "MPC holds {hold} s, the bound is {bound} s"
    );
    assert!(hold <= bound + 1e-9, "{hold} > {bound}: the bound is wrong");
    assert_eq!(mpc.solve_counts().1, 0);
}

/// Closed form: a strip that does not relax (β = 0, static gain K = 6 mm/V) holds r for ever
/// iff r − δ ≤ K·L (it needs u → (r − δ)/K at the band's lower edge); just above that it
/// cannot be held at all, just below it holds to the horizon (±0.2 mm, 1 % of the edge: the
/// interior-point solver answers to ~1e-7, but a margin of 0.01 mm leaves 1.7 mV to spare).
#[test]
fn hold_bound_closed_form_threshold_of_a_non_relaxing_strip() {
    use ipmc_control::bound::{HoldProblem, hold_bound};
    let plant = IpmcModel::builder()
        .beta(0.0)
        .build()
        .unwrap()
        .discretize(0.02)
        .unwrap();
    let (k_mm_per_v, limit, delta) = (6.0, 3.0, 0.1);
    let edge = k_mm_per_v * limit + delta; // 18.1 mm
    let run = |r: f64| {
        let p = HoldProblem::builder(plant.clone(), r)
            .band(Band::mm(delta).unwrap())
            .settle_s(2.0)
            .max_horizon_s(30.0)
            .build()
            .unwrap();
        hold_bound(&p).unwrap()
    };
    let below = run(edge - 0.2);
    assert!(below.held_to_horizon, "{below:?}");
    let above = run(edge + 0.2);
    assert_eq!(above.bound_s, None);
}
