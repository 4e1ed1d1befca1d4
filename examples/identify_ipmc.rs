//! The paper's identification pipeline (its §3) on a virtual strip whose truth we know.
//!
//! ```sh
//! cargo run --release --example identify_ipmc
//! ```
//!
//! 1. Excite the 4th-order resonant IPMC (the grey-box family of ipmc-plant with a bending
//!    resonance at 8 Hz and partial back-relaxation) with a 0.5 V linear sweep 0.05–20 Hz, then a
//!    0.5 V step, at 1 kHz.
//! 2. Measure it as the paper's camera would: 0.02 mm of sensor noise, then quantisation to
//!    whole pixels of 0.09 mm.
//! 3. Identify a 4th-order model by output error (the paper's eq. 1), reduce it to 2nd order.
//! 4. Validate both on fresh experiments (a 0.1 Hz square wave, the paper's drive, and a 1 Hz
//!    sine) and compare their frequency responses with the truth below 1 Hz.

use ipmc::ident::dataset::Dataset;
use ipmc::ident::oe::{OeOptions, output_error};
use ipmc::ident::{ModelOrders, metrics, reduce};
use ipmc::plant::sensors::{GaussianNoise, Quantizer};
use ipmc::plant::signals::Signal;
use ipmc::plant::{IpmcModel, TransferFunction};

const TS_S: f64 = 1e-3;
const NOISE_MM: f64 = 0.02;
const PIXEL_MM: f64 = 0.09;

/// The truth's response to `u`, measured with noise and pixel quantisation.
fn measure(
    truth: &TransferFunction,
    u: &[f64],
    seed: u64,
) -> Result<Vec<f64>, Box<dyn std::error::Error>> {
    let mut noise = GaussianNoise::new(NOISE_MM, seed)?;
    let q = Quantizer::new(PIXEL_MM)?;
    Ok(truth
        .forced_response(u)?
        .iter()
        .map(|y| q.quantize(y + noise.sample()))
        .collect())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // The truth, in mm per volt: K·(τr s + 1 − β)/(τr s + 1) with K = 9, β = 1/3, τr = 4 s
    // (static gain 6 mm/V), τ1 = 0.114 s, resonance 8 Hz with ζ = 0.15.
    let strip = IpmcModel::builder()
        .gain(9.0)
        .tau1_s(0.114)
        .beta(1.0 / 3.0)
        .tau_r_s(4.0)
        .resonance(8.0, 0.15)
        .build()?;
    let truth = strip.discretize(TS_S)?;

    let excitation = Signal::concat(vec![
        (Signal::linear_sweep(0.05, 20.0, 10.0, 0.5)?, 10.0),
        (Signal::constant(0.5)?, 10.0),
    ])?;
    let u = excitation.sample(TS_S, 20.0)?;
    let y = measure(&truth, &u, 1)?;
    let data = Dataset::new(u, y, TS_S)?;

    let started = std::time::Instant::now();
    let fit = output_error(&data, &ModelOrders::new(4)?, &OeOptions::default())?;
    let elapsed_ms = started.elapsed().as_secs_f64() * 1e3;
    let truth_fit = metrics::fit_percent(data.y(), &truth.forced_response(data.u())?)?;
    println!(
        "Identification data: sweep 0.05-20 Hz + step, 0.5 V, 20 s at 1 kHz, noise {NOISE_MM} mm, {PIXEL_MM} mm pixels"
    );
    println!(
        "  4th order: fit {:.3} % (the true model: {truth_fit:.3} %), {} in {elapsed_ms:.1} ms",
        fit.fit_percent, fit.termination
    );
    println!("  num = {:?}\n  den = {:?}", fit.tf.num(), fit.tf.den());

    let truncated = reduce::balanced_truncation(&fit.tf, 2)?;
    let residualized = reduce::balanced_residualization(&fit.tf, 2)?;
    let modal = ipmc::ident::modal::modal_reduction(&fit.tf, 2)?;
    println!(
        "  Hankel singular values: {:?}",
        truncated.hankel_singular_values
    );
    let models: [(&str, &TransferFunction); 5] = [
        ("truth", &truth),
        ("identified 4th order", &fit.tf),
        ("2nd order, modal (slowest modes, DC)", &modal.model),
        ("2nd order, balanced truncation", &truncated.model),
        ("2nd order, balanced residualization", &residualized.model),
    ];
    println!(
        "  2nd order, modal: num = {:?}, den = {:?}",
        modal.model.num(),
        modal.model.den()
    );

    // Validation on fresh experiments with fresh noise.
    let validations = [
        ("0.1 Hz square, 0.5 V", Signal::square(0.1, 0.5)?),
        ("1 Hz sine, 0.5 V", Signal::sine(1.0, 0.5, 0.0)?),
    ];
    for (k, (name, signal)) in validations.iter().enumerate() {
        let u = signal.sample(TS_S, 20.0)?;
        let y = measure(&truth, &u, 100 + k as u64)?;
        println!("\nValidation: {name}, 20 s");
        for (label, model) in &models {
            let fit = metrics::fit_percent(&y, &model.forced_response(&u)?)?;
            println!("  {label:<38} fit {fit:>7.3} %");
        }
    }

    // Frequency responses below 1 Hz, the band the paper cares about.
    let freqs: Vec<f64> = (0..=20)
        .map(|k| 10f64.powf(-2.0 + 0.1 * k as f64))
        .collect();
    let h_true = truth.freq_response(&freqs)?;
    println!("\nFrequency response below 1 Hz: largest error relative to the truth's |H|");
    for (label, model) in &models[1..] {
        let h = model.freq_response(&freqs)?;
        let worst = h
            .iter()
            .zip(&h_true)
            .map(|(a, b)| (a - b).norm() / b.norm())
            .fold(0.0, f64::max);
        println!("  {label:<38} {:.2} %", 100.0 * worst);
    }
    Ok(())
}
