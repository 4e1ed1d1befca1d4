//! The simulations the steps share: the PID runs, the tuning and the calibrated strip.

use ipmc_control::closed_loop::{LoopOptions, Trace, simulate};
use ipmc_control::metrics::{Band, DEFAULT_DWELL_S, hold_time};
use ipmc_control::pid::{Pid, PidGains};
use ipmc_control::taguchi::TaguchiSearch;
use ipmc_control::tune::{Cost, default_pid_factors, tune_pid};
use ipmc_plant::signals::Signal;
use ipmc_plant::{IpmcModel, Limit, TransferFunction, model};

use super::{R_MM, TS_S};
use crate::Result;

/// What the controller read over a run, in mm.
pub(super) fn measured_mm(trace: &Trace) -> Vec<f64> {
    trace.measured.clone()
}

pub(super) fn hold_s(trace: &Trace, run_s: f64) -> f64 {
    hold_time(trace, Band::PAPER, DEFAULT_DWELL_S).seconds(run_s)
}

pub(super) fn pid_run(
    plant: &TransferFunction,
    g: PidGains,
    duration_s: f64,
    limit: Limit,
    r: &Signal,
) -> Result<Trace> {
    let r = r.sample(TS_S, duration_s)?;
    let mut pid = Pid::builder(TS_S)
        .gains(g.kp, g.ki, g.kd)
        .limit(limit)
        .build()?;
    let mut sim = plant.simulator();
    Ok(simulate(
        &mut sim,
        &mut pid,
        &r,
        &LoopOptions::builder(TS_S).limit(limit).build()?,
    )?)
}

/// The paper's PID hold (Fig. 9) that [`calibrate_tau_r`] calibrates the strip to (s).
pub const TARGET_PID_HOLD_S: f64 = 12.3;

/// The relaxing strip's τr (K = 6 mm/V, τ1 = 0.114 s, β = 1, at 1 ms) calibrated so that the
/// Taguchi-tuned PID (`iterations` rounds, hold cost) holds 5 mm within ±2 % for
/// [`TARGET_PID_HOLD_S`] under ±3 V: two rounds of tuning at τr, then bisecting τr on
/// [0.5, 20] s (22 steps) with those gains fixed. `ipmc reproduce` and
/// `examples/paper_control` both use it, so that they report the same τr and hold (the
/// `--quick` reproduction skips it and uses a fixed τr near what it gives, with 3 tuning rounds
/// instead of 8).
///
/// # Errors
/// The errors of tuning and simulating.
pub fn calibrate_tau_r(iterations: usize) -> Result<f64> {
    let step = Signal::constant(R_MM)?;
    let mut tau_r = model::DEFAULT_TAU_R_S;
    for _ in 0..2 {
        let g = tuned_pid(&strip(tau_r)?.discretize(TS_S)?, iterations)?;
        let (mut lo, mut hi) = (0.5, 20.0);
        for _ in 0..22 {
            let mid = 0.5 * (lo + hi);
            let trace = pid_run(
                &strip(mid)?.discretize(TS_S)?,
                g,
                20.0,
                Limit::default(),
                &step,
            )?;
            if hold_s(&trace, 20.0) < TARGET_PID_HOLD_S {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        tau_r = 0.5 * (lo + hi);
    }
    Ok(tau_r)
}

pub(super) fn tuned_pid(plant: &TransferFunction, iterations: usize) -> Result<PidGains> {
    let r = vec![R_MM; (20.0 / TS_S) as usize];
    let search = TaguchiSearch::builder().iterations(iterations).build()?;
    Ok(tune_pid(
        plant,
        &r,
        &LoopOptions::new(TS_S)?,
        &default_pid_factors(),
        Cost::Hold,
        &search,
    )?
    .gains)
}

/// Gain ranges for the camera loop, a decade narrower than [`default_pid_factors`]: with a
/// frame of delay the wide ranges' upper levels (kp = 10, ki = 1000, kd = 0.05) destabilise
/// the loop, every row of the first L9 round fails, and the search has nothing to rank.
pub(super) fn camera_pid_factors() -> Result<Vec<ipmc_control::taguchi::Factor>> {
    use ipmc_control::taguchi::Factor;
    Ok(vec![
        Factor::log("kp", 1e-3, 1.0)?,
        Factor::log("ki", 0.1, 30.0)?,
        Factor::linear("kd", 0.0, 0.002)?,
    ])
}

pub(super) fn strip(tau_r_s: f64) -> Result<IpmcModel> {
    Ok(IpmcModel::builder().tau_r_s(tau_r_s).build()?)
}
