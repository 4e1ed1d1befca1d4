//! ipmc-control end to end: the paper's simulated findings, honestly, and the limit's
//! guarantee as a property.

use ipmc_control::closed_loop::{LoopConfig, simulate};
use ipmc_control::metrics::{DEFAULT_BAND, DEFAULT_DWELL_S, hold_time, summarize};
use ipmc_control::mrac::Mrac;
use ipmc_control::pid::Pid;
use ipmc_plant::{IpmcModel, Saturation, model};
use proptest::prelude::*;

const TS: f64 = 1e-3;

/// Eq. (2) as printed: holding 5 mm needs a slowly *falling* voltage, so no limit is reached.
#[test]
fn eq2_holds_with_a_falling_voltage() {
    let plant = model::paper_model(TS).unwrap();
    let mut sim = plant.fixed_simulator::<2>().unwrap();
    let mut pid = Pid::builder(TS)
        .gains(0.1, 30.0, 0.0)
        .limit(Saturation::none())
        .build()
        .unwrap();
    let r = vec![5.0; 100_000];
    let config = LoopConfig::new(TS).unwrap().with_limit(Saturation::none());
    let trace = simulate(&mut sim, &mut pid, &r, &config).unwrap();
    let (u10, u99) = (trace.u[10_000], trace.u[99_000]);
    assert!(u99 < u10, "{u10} -> {u99}");
    assert!(u10 < 1.0 && u99 > 0.5);
    let h = hold_time(&trace, DEFAULT_BAND, DEFAULT_DWELL_S);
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
    let config = LoopConfig::new(TS).unwrap();
    let mut sim = plant.fixed_simulator::<2>().unwrap();
    let mut pid = Pid::paper(0.0032, 11.14, 0.00625, TS).unwrap();
    let trace = simulate(&mut sim, &mut pid, &r, &config).unwrap();
    let h = hold_time(&trace, DEFAULT_BAND, DEFAULT_DWELL_S);
    let (hold, sat) = (h.hold_time_s.unwrap(), h.saturation_time_s.unwrap());
    // The paper's 12.3 s, within the calibration's reach; saturation comes first.
    assert!((hold - 12.2).abs() < 0.5, "hold {hold}");
    assert!(sat <= hold);
    // An MRAC on the same plant holds about as long: tracking quality cannot buy time when
    // the plant dictates the holding voltage (r/K)(1 + t/τr).
    let mut sim = plant.fixed_simulator::<2>().unwrap();
    let mut mrac = Mrac::builder(TS).gammas([1e-5; 4]).build().unwrap();
    let trace = simulate(&mut sim, &mut mrac, &r, &config).unwrap();
    let mrac_hold = hold_time(&trace, DEFAULT_BAND, DEFAULT_DWELL_S)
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
        .limit(Saturation::none())
        .build()
        .unwrap();
    let free = simulate(
        &mut sim,
        &mut pid,
        &vec![5.0; 100_000],
        &LoopConfig::new(TS).unwrap().with_limit(Saturation::none()),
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
        let plant = model::paper_model(TS).unwrap();
        let mut sim = plant.fixed_simulator::<2>().unwrap();
        let sat = Saturation::symmetric(limit).unwrap();
        let mut pid = Pid::builder(TS).gains(kp, ki, kd).limit(sat).build().unwrap();
        let config = LoopConfig::new(TS).unwrap().with_limit(sat);
        let r = vec![level; 2000];
        // A diverging loop is an error, not a limit violation; otherwise check every sample.
        if let Ok(trace) = simulate(&mut sim, &mut pid, &r, &config) {
            prop_assert!(trace.u.iter().all(|u| u.abs() <= limit));
        }
        let mut sim = plant.fixed_simulator::<2>().unwrap();
        let mut mrac = Mrac::builder(TS).gammas([kp.abs(); 4]).saturation(sat).build().unwrap();
        if let Ok(trace) = simulate(&mut sim, &mut mrac, &r, &config) {
            prop_assert!(trace.u.iter().all(|u| u.abs() <= limit));
        }
    }
}
