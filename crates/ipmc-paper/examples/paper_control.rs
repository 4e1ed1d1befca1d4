//! The paper's simulated control results (its Figs. 6–14), reproduced honestly.
//!
//! ```sh
//! cargo run --release -p ipmc-paper --example paper_control
//! ```
//!
//! 1. Eq. (2) as printed: a Taguchi-tuned PID holds 5 mm with a voltage that *falls* over
//!    time — the saturation the paper reports cannot happen under that model.
//! 2. The relaxing strip of ipmc-plant (β = 1: the tip relaxes back under a constant voltage):
//!    holding needs u(t) ≈ (r/K)(1 + t/τr). τr is calibrated so that the Taguchi-tuned PID holds
//!    12.3 s (the paper's Fig. 9); then the same plant, without a limit for 100 s, shows the
//!    voltage climb the paper describes.
//!
//! Every run is also drawn as the paper does — displacement, error, applied voltage — to
//! `target/paper_control/figNN_*.png` and `.svg`.
//!
//! Assumptions (the paper is silent): ts = 1 ms, r = 5 mm, band ±2 % held ≥ 1 s, tuning cost
//! = the hold time of a 20 s run with the ±3 V limit (larger the better: the paper's aim
//! "to extend the period during which the IPMC actuator can be effectively controlled").

use ipmc_control::closed_loop::{LoopOptions, Trace, simulate};
use ipmc_control::metrics::{Band, DEFAULT_DWELL_S, hold_time, summarize};
use ipmc_control::mrac::Mrac;
use ipmc_control::pid::{Pid, PidGains};
use ipmc_control::taguchi::TaguchiSearch;
use ipmc_control::tune::{Cost, default_mrac_factors, default_pid_factors, tune_mrac, tune_pid};
use ipmc_paper::figure::{Figure, Panel, Series};
use ipmc_plant::{IpmcModel, Limit, TransferFunction, model};

const TS_S: f64 = 1e-3;
const R_MM: f64 = 5.0;

type Res<T> = Result<T, Box<dyn std::error::Error>>;

fn tuned_pid(plant: &TransferFunction) -> Res<PidGains> {
    let r = vec![R_MM; (20.0 / TS_S) as usize];
    let config = LoopOptions::new(TS_S)?;
    let search = TaguchiSearch::builder().iterations(8).build()?;
    Ok(tune_pid(
        plant,
        &r,
        &config,
        &default_pid_factors(),
        Cost::Hold,
        &search,
    )?
    .gains)
}

/// Hold time of a PID on `plant` over `duration_s` with or without the limit.
fn run(
    plant: &TransferFunction,
    gains: PidGains,
    duration_s: f64,
    limit: Limit,
) -> Res<ipmc_control::closed_loop::Trace> {
    let r = vec![R_MM; (duration_s / TS_S) as usize];
    let mut pid = Pid::builder(TS_S)
        .gains(gains.kp, gains.ki, gains.kd)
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

/// Draws a run as the paper does: displacement, error and applied voltage over time.
fn draw(name: &str, title: &str, trace: &Trace) -> Res<()> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/paper_control");
    std::fs::create_dir_all(&dir)?;
    let ym = trace.y.clone();
    let fig = Figure::new(title, "time (s)")
        .panel(
            Panel::new("displacement (mm)")
                .series(Series::new("tip", trace.t_s.clone(), ym))
                .series(Series::new("r", trace.t_s.clone(), trace.r.clone())),
        )
        .panel(Panel::new("error r − y (mm)").series(Series::new(
            "e",
            trace.t_s.clone(),
            trace.e.clone(),
        )))
        .panel(Panel::new("applied voltage (V)").series(Series::new(
            "u",
            trace.t_s.clone(),
            trace.u.clone(),
        )));
    fig.write_png(dir.join(format!("{name}.png")))?;
    fig.write_svg(dir.join(format!("{name}.svg")))?;
    Ok(())
}

fn hold_of(plant: &TransferFunction) -> Res<(f64, PidGains)> {
    let gains = tuned_pid(plant)?;
    let trace = run(plant, gains, 20.0, Limit::default())?;
    // Never settled counts as no hold; held to the end as the whole run.
    let hold = hold_time(&trace, Band::PAPER, DEFAULT_DWELL_S).seconds(20.0);
    Ok((hold, gains))
}

fn main() -> Res<()> {
    // 1. Eq. (2) as printed.
    let paper = model::paper_model_mm(TS_S)?;
    let started = std::time::Instant::now();
    let g = tuned_pid(&paper)?;
    println!(
        "Eq. (2): Taguchi-tuned PID kp = {:.4}, ki = {:.4}, kd = {:.5} (tuned in {:.0} ms)",
        g.kp,
        g.ki,
        g.kd,
        started.elapsed().as_secs_f64() * 1e3
    );
    let free = run(&paper, g, 100.0, Limit::none())?;
    let at = |t: f64| free.u[((t / TS_S) as usize).min(free.u.len() - 1)];
    let (paper_u1, paper_u100) = (at(1.0), at(99.999));
    draw(
        "eq2_pid_step_100s_nolimit",
        "Eq. (2) as printed: PID step, 100 s, no limit — the voltage falls",
        &free,
    )?;
    println!(
        "  without the limit, 100 s: u = {:.4} V at 1 s, {:.4} V at 10 s, {:.4} V at 50 s, {:.4} V at 100 s (falling)",
        at(1.0),
        at(10.0),
        at(50.0),
        at(99.999)
    );
    let limited = run(&paper, g, 20.0, Limit::default())?;
    let h = hold_time(&limited, Band::PAPER, DEFAULT_DWELL_S);
    println!(
        "  with ±3 V, 20 s: held to the end: {}, saturated: {}",
        h.held_to_end,
        h.saturation_time_s
            .map_or("never".into(), |t| format!("at {t:.2} s"))
    );

    // 2. The relaxing strip, τr calibrated to the paper's 12.3 s PID hold, by the same
    // procedure (and so to the same value) as `ipmc reproduce`: tuning and calibration
    // alternate, tune at τr, then bisect τr with those gains fixed.
    let strip = |tau_r: f64| -> Res<TransferFunction> {
        Ok(IpmcModel::builder()
            .tau_r_s(tau_r)
            .build()?
            .discretize(TS_S)?)
    };
    let tau_r = ipmc_paper::reproduce::calibrate_tau_r(8)?;
    let plant = strip(tau_r)?;
    let (hold, g) = hold_of(&plant)?;
    println!("\nRelaxing strip (K = 6 mm/V, τ1 = 0.114 s, β = 1): τr calibrated to {tau_r:.3} s");
    println!(
        "  Taguchi-tuned PID kp = {:.4}, ki = {:.4}, kd = {:.5}: hold {hold:.2} s (paper, Fig. 9: 12.3 s)",
        g.kp, g.ki, g.kd
    );
    let free = run(&plant, g, 100.0, Limit::none())?;
    draw(
        "fig06_pid_step_100s_nolimit",
        "Fig. 6: PID step, 100 s, no limit (relaxing strip)",
        &free,
    )?;
    draw(
        "fig07_pid_step_1s_nolimit",
        "Fig. 7: PID step, 1 s, no limit (relaxing strip)",
        &run(&plant, g, 1.0, Limit::none())?,
    )?;
    let s = summarize(&free);
    println!(
        "  without the limit, 100 s: the voltage climbs to {:.1} V (paper, Fig. 13 for MRAC: ~20 V)",
        s.peak_voltage_v
    );
    let limited = run(&plant, g, 20.0, Limit::default())?;
    draw(
        "fig09_pid_step_20s_limit",
        "Fig. 9: PID step, 20 s, ±3 V (relaxing strip)",
        &limited,
    )?;
    let h = hold_time(&limited, Band::PAPER, DEFAULT_DWELL_S);
    println!(
        "  with ±3 V: the command first reaches the limit at {} s",
        h.saturation_time_s
            .map_or("never".into(), |t| format!("{t:.2}"))
    );

    // 3. The MRAC on the same calibrated plant, tuned the same way, no further fitting.
    let r = vec![R_MM; (20.0 / TS_S) as usize];
    let config = LoopOptions::new(TS_S)?;
    let search = TaguchiSearch::builder().iterations(6).build()?;
    let tuned = tune_mrac(
        &plant,
        &r,
        &config,
        &Mrac::builder(TS_S),
        &default_mrac_factors(),
        Cost::Hold,
        &search,
    )?;
    let mut mrac = Mrac::builder(TS_S).gammas(tuned.gammas).build()?;
    let mut sim = plant.simulator();
    let trace = simulate(&mut sim, &mut mrac, &r, &config)?;
    draw(
        "fig14_mrac_step_20s_limit",
        "Fig. 14: MRAC step, 20 s, ±3 V (relaxing strip)",
        &trace,
    )?;
    let mrac_hold = hold_time(&trace, Band::PAPER, DEFAULT_DWELL_S)
        .hold_time_s
        .unwrap_or(f64::NAN);
    let mut mrac = Mrac::builder(TS_S)
        .gammas(tuned.gammas)
        .limit(Limit::none())
        .build()?;
    let mut sim = plant.simulator();
    let free_r = vec![R_MM; (100.0 / TS_S) as usize];
    let unlimited = LoopOptions::builder(TS_S).limit(Limit::none()).build()?;
    let mrac_free = simulate(&mut sim, &mut mrac, &free_r, &unlimited)?;
    draw(
        "fig13_mrac_step_100s_nolimit",
        "Fig. 13: MRAC step, 100 s, no limit (relaxing strip)",
        &mrac_free,
    )?;
    let mrac_peak = summarize(&mrac_free).peak_voltage_v;
    println!(
        "  Taguchi-tuned MRAC γ = {:.2e}, {:.2e}, {:.2e}, {:.2e}: hold {mrac_hold:.2} s (paper, Fig. 14: 13.8 s); unlimited, 100 s: {mrac_peak:.1} V",
        tuned.gammas[0], tuned.gammas[1], tuned.gammas[2], tuned.gammas[3]
    );

    // Figs. 8, 10, 11: the PID on periodic references, same plant and gains.
    println!("\nPeriodic references (PID, calibrated strip, 20 s):");
    for (name, label, spec, limit) in [
        (
            "fig08_pid_square_nolimit",
            "100 mHz square, no limit (Fig. 8)",
            "square:0.1:5",
            Limit::none(),
        ),
        (
            "fig10_pid_square_limit",
            "100 mHz square, ±3 V (Fig. 10)",
            "square:0.1:5",
            Limit::default(),
        ),
        (
            "fig11_pid_sine_limit",
            "1 Hz sine, ±3 V (Fig. 11)",
            "sine:1:5",
            Limit::default(),
        ),
    ] {
        let r = spec
            .parse::<ipmc_plant::signals::Signal>()?
            .sample(TS_S, 20.0)?;
        let mut pid = Pid::builder(TS_S)
            .gains(g.kp, g.ki, g.kd)
            .limit(limit)
            .build()?;
        let mut sim = plant.simulator();
        let trace = simulate(
            &mut sim,
            &mut pid,
            &r,
            &LoopOptions::builder(TS_S).limit(limit).build()?,
        )?;
        draw(name, &format!("PID, {label}, relaxing strip"), &trace)?;
        let s = summarize(&trace);
        let saturated = trace.saturated.iter().filter(|&&x| x).count() as f64 / r.len() as f64;
        println!(
            "  {label:<36} peak |u| {:>6.2} V, at the limit {:>5.1} % of the time, RMS error {:.3} mm",
            s.peak_voltage_v,
            100.0 * saturated,
            s.mse.sqrt()
        );
    }

    println!(
        "\nWhy the MRAC does not reach the paper's 13.8 s here: both controllers track the 5 mm \
         setpoint almost exactly, and a strip that relaxes fully needs u(t) ≈ (r/K)(1 + t/τr) to \
         stay there whatever computes it, so both reach 3 V at nearly the same instant (the tuned \
         γ sit at the bottom of their range: adaptation cannot buy time). A longer hold needs the \
         output to sit low in the ±2 % band, spending less voltage — the hold-time bound of the \
         'beyond the paper' issue. The paper's 1.5 s gap must come from how its loops sit in the \
         band, which its figures do not resolve."
    );
    println!("\nFigures: target/paper_control/*.png and *.svg");
    println!("\n| paper (simulated) | ours |");
    println!("|---|---|");
    println!("| PID holds 12.3 s (Fig. 9) | {hold:.2} s (τr calibrated to {tau_r:.2} s) |");
    println!(
        "| MRAC holds 13.8 s (Fig. 14) | {mrac_hold:.2} s on the same plant, no further fitting |"
    );
    println!("| MRAC without limit: up to 20 V in 100 s (Fig. 13) | {mrac_peak:.1} V |");
    println!(
        "| eq. (2) as printed saturates (Fig. 9) | it cannot: its holding voltage falls, {:.3} → {:.3} V over 100 s |",
        paper_u1, paper_u100
    );
    Ok(())
}
