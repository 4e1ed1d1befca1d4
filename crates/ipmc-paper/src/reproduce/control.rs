//! The simulated control results (Figs. 6–14).

use ipmc_control::closed_loop::{LoopOptions, simulate};
use ipmc_control::metrics::{Band, DEFAULT_DWELL_S, summarize};
use ipmc_control::mrac::Mrac;
use ipmc_control::taguchi::TaguchiSearch;
use ipmc_control::tune::{Cost, default_mrac_factors, tune_mrac};
use ipmc_plant::signals::Signal;
use ipmc_plant::{IpmcModel, Limit, Num, TransferFunction, model};

use super::report::Row;
use super::sim::{TARGET_PID_HOLD_S, calibrate_tau_r, hold_s, pid_run, strip, tuned_pid};
use super::{CALIBRATED_TAU_R_S, Context, R_MM, TS_S};
use crate::Result;

/// The simulated control results (Figs. 6–14): eq. (2) as printed, then the relaxing strip
/// calibrated so the tuned PID holds as long as the paper's.
pub(super) fn control_simulations(cx: &mut Context) -> Result<Vec<Row>> {
    let iterations = cx.iterations();
    let long_s = if cx.quick { 30.0 } else { 100.0 };
    let mut rows = vec![eq2_under_the_pid(cx, iterations)?];
    let relaxing = strip(calibrated_tau_r(cx, iterations)?)?;
    let plant = relaxing.discretize(TS_S)?;
    rows.extend(pid_on_the_strip(cx, &relaxing, &plant, iterations, long_s)?);
    let (mrac_rows, gammas) = mrac_on_the_strip(cx, &plant, long_s)?;
    rows.extend(mrac_rows);
    cx.strip = Some(relaxing);
    cx.mrac_gammas = gammas;
    Ok(rows)
}

/// Eq. (2) as printed under the tuned PID: its holding voltage falls, it cannot saturate.
fn eq2_under_the_pid(cx: &mut Context, iterations: usize) -> Result<Row> {
    let paper = model::paper_model_mm(TS_S)?;
    let g_paper = tuned_pid(&paper, iterations)?;
    let step = Signal::constant(R_MM)?;
    let free = pid_run(
        &paper,
        g_paper,
        if cx.quick { 30.0 } else { 100.0 },
        Limit::none(),
        &step,
    )?;
    let u_start = free.u[(1.0 / TS_S) as usize];
    let u_end = free.u[free.u.len() - 1];
    cx.out.trace(
        "eq2_pid_step_nolimit",
        "Eq. (2) as printed: PID step, no limit — the voltage falls",
        &free,
        None,
    )?;
    Ok(Row {
        quantity: "eq. (2) under the PID".into(),
        paper: "saturates at ±3 V (Fig. 9)".into(),
        ours: format!("cannot saturate: the holding voltage falls, {u_start:.3} → {u_end:.3} V"),
        figure: Some("eq2_pid_step_nolimit".into()),
    })
}

/// τr of the relaxing strip: calibrated to the paper's PID hold (fixed in `--quick`), with
/// the assumptions it rests on.
fn calibrated_tau_r(cx: &mut Context, iterations: usize) -> Result<f64> {
    let tau_r = if cx.quick {
        CALIBRATED_TAU_R_S
    } else {
        calibrate_tau_r(iterations)?
    };
    cx.headline.tau_r_s = tau_r;
    let relaxing = strip(tau_r)?;
    cx.assumptions.push(format!(
        "Setpoint {} mm; hold = the time the tip stays within {} after settling ≥ {} s; plant and controllers at {} ms.",
        Num(R_MM),
        Band::PAPER,
        Num(DEFAULT_DWELL_S),
        Num(TS_S * 1e3)
    ));
    cx.assumptions.push(format!(
        "The simulated strip: K = {} mm/V, τ1 = {} s, β = {} with τr calibrated so the Taguchi-tuned PID holds {} s; eq. (2) as printed cannot saturate, so it is shown but not used for hold times.",
        Num(relaxing.gain()),
        Num(relaxing.tau1_s()),
        Num(relaxing.beta()),
        Num(TARGET_PID_HOLD_S)
    ));
    cx.assumptions.push(format!(
        "Tuning: Taguchi L9 with iterative refinement ({iterations} rounds), the cost = the hold time of a 20 s run."
    ));
    Ok(tau_r)
}

/// The PID on the calibrated strip (Figs. 6–11).
fn pid_on_the_strip(
    cx: &mut Context,
    relaxing: &IpmcModel,
    plant: &TransferFunction,
    iterations: usize,
    long_s: f64,
) -> Result<Vec<Row>> {
    let tau_r = cx.headline.tau_r_s;
    let step = Signal::constant(R_MM)?;
    let mut rows = Vec::new();
    let g = tuned_pid(plant, iterations)?;
    let fig9 = pid_run(plant, g, 20.0, Limit::default(), &step)?;
    cx.headline.pid_hold_s = hold_s(&fig9, 20.0);
    cx.out.trace(
        "fig09_pid_step_limit",
        "Fig. 9: PID step, ±3 V (relaxing strip)",
        &fig9,
        None,
    )?;
    cx.out.trace(
        "fig06_pid_step_nolimit",
        "Fig. 6: PID step, no limit (relaxing strip)",
        &pid_run(plant, g, long_s, Limit::none(), &step)?,
        None,
    )?;
    cx.out.trace(
        "fig07_pid_step_1s_nolimit",
        "Fig. 7: PID step, first second, no limit",
        &pid_run(plant, g, 1.0, Limit::none(), &step)?,
        None,
    )?;
    let sq = Signal::square(0.1, R_MM)?;
    cx.out.trace(
        "fig08_pid_square_nolimit",
        "Fig. 8: PID, 100 mHz square, no limit",
        &pid_run(plant, g, 20.0, Limit::none(), &sq)?,
        None,
    )?;
    cx.out.trace(
        "fig10_pid_square_limit",
        "Fig. 10: PID, 100 mHz square, ±3 V",
        &pid_run(plant, g, 20.0, Limit::default(), &sq)?,
        None,
    )?;
    let sine_trace = pid_run(
        plant,
        g,
        20.0,
        Limit::default(),
        &Signal::sine(1.0, R_MM, 0.0)?,
    )?;
    let sine_sat =
        sine_trace.saturated.iter().filter(|&&s| s).count() as f64 / sine_trace.u.len() as f64;
    cx.out.trace(
        "fig11_pid_sine_limit",
        "Fig. 11: PID, 1 Hz sine, ±3 V",
        &sine_trace,
        None,
    )?;
    rows.push(Row {
        quantity: "PID hold, simulated (Fig. 9)".into(),
        paper: "12.3 s".into(),
        ours: format!(
            "{:.2} s (relaxing strip K = {} mm/V, τ1 = {} s, β = {}, τr {} {tau_r:.3} s; kp {:.3}, ki {:.2}, kd {:.4})",
            cx.headline.pid_hold_s,
            Num(relaxing.gain()),
            Num(relaxing.tau1_s()),
            Num(relaxing.beta()),
            if cx.quick {
                "= (fixed in --quick, which does not calibrate; fewer tuning rounds)"
            } else {
                "calibrated to"
            },
            g.kp,
            g.ki,
            g.kd
        ),
        figure: Some("fig09_pid_step_limit".into()),
    });
    rows.push(Row {
        quantity: "1 Hz sine under ±3 V (Fig. 11)".into(),
        paper: "tracked without saturating".into(),
        ours: format!("{:.1} % of samples at the limit", 100.0 * sine_sat),
        figure: Some("fig11_pid_sine_limit".into()),
    });

    Ok(rows)
}

/// The MRAC on the calibrated strip, tuned the same way (Figs. 13–14), and its gains.
fn mrac_on_the_strip(
    cx: &mut Context,
    plant: &TransferFunction,
    long_s: f64,
) -> Result<(Vec<Row>, [f64; 4])> {
    let mut rows = Vec::new();
    let r20 = vec![R_MM; (20.0 / TS_S) as usize];
    let mrac_search = TaguchiSearch::builder()
        .iterations(if cx.quick { 2 } else { 6 })
        .build()?;
    let tuned = tune_mrac(
        plant,
        &r20,
        &LoopOptions::new(TS_S)?,
        &Mrac::builder(TS_S),
        &default_mrac_factors(),
        Cost::Hold,
        &mrac_search,
    )?;
    let mut mrac = Mrac::builder(TS_S).gammas(tuned.gammas).build()?;
    let fig14 = simulate(
        &mut plant.simulator(),
        &mut mrac,
        &r20,
        &LoopOptions::new(TS_S)?,
    )?;
    cx.headline.mrac_hold_s = hold_s(&fig14, 20.0);
    cx.out.trace(
        "fig14_mrac_step_limit",
        "Fig. 14: MRAC step, ±3 V (relaxing strip)",
        &fig14,
        None,
    )?;
    let mut mrac_free = Mrac::builder(TS_S)
        .gammas(tuned.gammas)
        .limit(Limit::none())
        .build()?;
    let r_long = vec![R_MM; (long_s / TS_S) as usize];
    let fig13 = simulate(
        &mut plant.simulator(),
        &mut mrac_free,
        &r_long,
        &LoopOptions::builder(TS_S).limit(Limit::none()).build()?,
    )?;
    cx.headline.mrac_unlimited_peak_v = summarize(&fig13).peak_voltage_v;
    cx.out.trace(
        "fig13_mrac_step_nolimit",
        "Fig. 13: MRAC step, no limit",
        &fig13,
        None,
    )?;
    rows.push(Row {
        quantity: "MRAC hold, simulated (Fig. 14)".into(),
        paper: "13.8 s".into(),
        ours: format!(
            "{:.2} s on the same strip (γ {:.1e}, {:.1e}, {:.1e}, {:.1e}): both controllers track almost exactly, and a fully relaxing strip needs (r/K)(1 + t/τr) to stay put whatever computes it",
            cx.headline.mrac_hold_s, tuned.gammas[0], tuned.gammas[1], tuned.gammas[2], tuned.gammas[3]
        ),
        figure: Some("fig14_mrac_step_limit".into()),
    });
    rows.push(Row {
        quantity: format!("MRAC without limit, peak voltage in {long_s:.0} s (Fig. 13)"),
        paper: "up to ~20 V in 100 s".into(),
        ours: format!("{:.1} V", cx.headline.mrac_unlimited_peak_v),
        figure: Some("fig13_mrac_step_nolimit".into()),
    });

    Ok((rows, tuned.gammas))
}
