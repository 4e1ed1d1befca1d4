//! The paper's plant, eq. (2), beside the relaxing grey-box strip: what each model implies, and
//! the voltage each needs to hold the tip at 5 mm.
//!
//! ```sh
//! cargo run --release --example paper_plant
//! ```
//!
//! The holding voltage is found by inverting the model exactly (the input that makes the output
//! follow a smooth approach to 5 mm, sample by sample). Under eq. (2) as printed it *falls*
//! over time, so the ±3 V saturation the paper reports cannot occur; under the relaxing strip it
//! grows as (r/K)(1 + t/τr) and crosses 3 V after about 12.5 s.

use ipmc::plant::{IpmcModel, PAPER_ALPHA, PAPER_LIMIT_V, TransferFunction, model};

/// The input that makes a relative-degree-1 model follow `target` exactly from sample 1 on.
fn holding_voltage(h: &TransferFunction, target: &[f64]) -> Vec<f64> {
    // y[n] + Σ a_k y[n−k] = Σ_{k≥1} b_k u[n−k]  ⇒  u[n−1] from y[n] and the past.
    let a = h.den();
    let b = h.num_padded();
    let n_ord = a.len() - 1;
    let mut u = vec![0.0; target.len()];
    for n in 1..target.len() {
        let mut acc = target[n];
        for k in 1..=n_ord {
            if n >= k {
                acc += a[k] * target[n - k];
            }
        }
        for k in 2..=n_ord {
            if n >= k {
                acc -= b[k] * u[n - k];
            }
        }
        u[n - 1] = acc / b[1];
    }
    u
}

fn describe(name: &str, h: &TransferFunction) -> Result<(), ipmc::plant::Error> {
    println!("{name}");
    println!("  num = {:?}", h.num());
    println!("  den = {:?}", h.den());
    let show = |v: &[ipmc::plant::Complex64]| {
        v.iter()
            .map(|z| format!("{:.9}{:+.6}j", z.re, z.im))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!("  poles: {}", show(&h.poles()?));
    println!("  zeros: {}", show(&h.zeros()?));
    match h.dc_gain() {
        Some(g) => println!("  DC gain: {g:.6} per volt"),
        None => println!("  DC gain: unbounded (a pole at z = 1)"),
    }
    Ok(())
}

fn main() -> Result<(), ipmc::plant::Error> {
    let ts_s = model::DEFAULT_TS_S;
    // The tip in mm: eq. (2)'s metres with the paper's α folded in.
    let paper = model::paper_model_mm(ts_s)?;
    let relaxing = IpmcModel::default().discretize(ts_s)?;
    describe("Paper eq. (2) at the assumed ts = 1 ms", &paper)?;
    let reduced = paper.cancel_pole_zero(1e-5)?;
    println!(
        "  cancelling the z = 1 pole with the zero at 0.99999905: {:.2} mm/V ({:.6} m/V before α = {PAPER_ALPHA})",
        reduced.dc_gain().unwrap_or(f64::NAN),
        reduced.dc_gain().unwrap_or(f64::NAN) / PAPER_ALPHA
    );
    describe(
        "Relaxing strip: K = 6 mm/V, τ1 = 0.114 s, β = 1, τr = 4.8 s (ZOH, 1 ms)",
        &relaxing,
    )?;

    // Hold the tip at r = 5 mm: approach with a 0.2 s time constant, then stay.
    let r_mm = 5.0;
    let n = (100.0 / ts_s) as usize;
    let target: Vec<f64> = (0..n)
        .map(|k| r_mm * (1.0 - (-(k as f64) * ts_s / 0.2).exp()))
        .collect();
    println!("\nVoltage needed to hold the tip at 5 mm (exact model inversion):");
    println!(
        "  {:>7}  {:>12}  {:>12}",
        "t (s)", "eq. (2) (V)", "relaxing (V)"
    );
    let u_paper = holding_voltage(&paper, &target);
    let u_relax = holding_voltage(&relaxing, &target);
    for t in [1.0, 5.0, 10.0, 12.3, 13.8, 20.0, 50.0, 99.0] {
        let k = (t / ts_s) as usize;
        println!("  {t:>7.1}  {:>12.4}  {:>12.4}", u_paper[k], u_relax[k]);
    }
    let cross = u_relax
        .iter()
        .position(|u| u.abs() >= PAPER_LIMIT_V)
        .map(|k| k as f64 * ts_s);
    match cross {
        Some(t) => {
            println!("  relaxing strip reaches the ±{PAPER_LIMIT_V} V limit at t = {t:.2} s")
        }
        None => println!("  relaxing strip stays within ±{PAPER_LIMIT_V} V"),
    }
    println!(
        "  eq. (2) needs {:.4} V at 1 s and {:.4} V at 99 s: a falling voltage, never the limit",
        u_paper[(1.0 / ts_s) as usize],
        u_paper[(99.0 / ts_s) as usize]
    );
    Ok(())
}
