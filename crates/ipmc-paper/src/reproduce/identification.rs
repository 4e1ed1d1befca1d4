//! The paper's §3: identification (Fig. 4), and the empirical frequency response.

use ipmc_ident::dataset::Dataset;
use ipmc_ident::oe::{OeOptions, output_error};
use ipmc_ident::{ModelOrders, metrics};
use ipmc_plant::sensors::{GaussianNoise, Quantizer};
use ipmc_plant::signals::Signal;
use ipmc_plant::{IpmcModel, Num, TransferFunction};

use super::report::{Row, fmt_poly};
use super::{Context, TS_S};
use crate::Result;
use crate::figure::{Figure, Panel, Series};

/// §3: a sweep + step on a resonant, partly relaxing strip measured with camera-like noise
/// and pixels; 4th order by eq. (1), then 2nd order (Fig. 4).
pub(super) fn identification(cx: &mut Context) -> Result<Vec<Row>> {
    let quick = cx.quick;
    let mut rows = Vec::new();
    let (beta, resonance_hz, noise_mm, quantum_mm) = (1.0 / 3.0, 8.0, 0.02, 0.09);
    let truth = IpmcModel::builder()
        .gain(9.0)
        .tau1_s(0.114)
        .beta(beta)
        .tau_r_s(4.0)
        .resonance(resonance_hz, 0.15)
        .build()?
        .discretize(TS_S)?;
    cx.assumptions.push(format!(
        "Identification (§3): a resonant, partly relaxing strip ({} Hz, β = {beta:.3}) measured with {} mm noise and {} mm pixels; from the camera, the calibrated strip filmed at the camera's rate.",
        Num(resonance_hz),
        Num(noise_mm),
        Num(quantum_mm)
    ));
    let ident_s = if quick { 10.0 } else { 20.0 };
    let excitation = Signal::concat(vec![
        (
            Signal::linear_sweep(0.05, 20.0, 0.5 * ident_s, 0.5)?,
            0.5 * ident_s,
        ),
        (Signal::constant(0.5)?, 0.5 * ident_s),
    ])?;
    let measure = |u: &[f64], seed: u64| -> Result<Vec<f64>> {
        let mut noise = GaussianNoise::new(noise_mm, seed)?;
        let q = Quantizer::new(quantum_mm)?;
        Ok(truth
            .forced_response(u)?
            .iter()
            .map(|y| q.quantize(y + noise.sample()))
            .collect())
    };
    let u = excitation.sample(TS_S, ident_s)?;
    let y = measure(&u, 1)?;
    let data = Dataset::new(u.clone(), y.clone(), TS_S)?;
    let fit = output_error(&data, &ModelOrders::new(4)?, &OeOptions::default())?;
    let second = ipmc_ident::modal::modal_reduction(&fit.tf, 2)?;
    let t: Vec<f64> = (0..u.len()).map(|i| i as f64 * TS_S).collect();
    let y4 = fit.tf.forced_response(&u)?;
    let y2 = second.model.forced_response(&u)?;
    let square = Signal::square(0.1, 0.5)?.sample(TS_S, 20.0)?;
    let y_val = measure(&square, 100)?;
    let fit2_val = metrics::fit_percent(&y_val, &second.model.forced_response(&square)?)?;
    cx.headline.ident_fit_4th_percent = fit.fit_percent;
    cx.headline.ident_fit_2nd_validation_percent = fit2_val;
    cx.out.figure(
        "fig04_identification",
        &Figure::new(
            "Identification: sweep + step, measured vs models",
            "time (s)",
        )
        .panel(
            Panel::new("displacement (mm)")
                .series(Series::new("measured", t.clone(), y.clone()))
                .series(Series::new("4th order", t.clone(), y4.clone()))
                .series(Series::new("2nd order", t.clone(), y2.clone())),
        )
        .panel(Panel::new("drive (V)").series(Series::new("u", t.clone(), u.clone()))),
    )?;
    cx.out.csv(
        "fig04_identification",
        &[
            ("t_s", &t),
            ("u_v", &u),
            ("y_mm", &y),
            ("y4_mm", &y4),
            ("y2_mm", &y2),
        ],
    )?;
    rows.push(Row {
        quantity: "identified model (§3)".into(),
        paper: "4th-order TF from sweep + step by eq. (1), reduced to 2nd order (eq. 2)".into(),
        ours: format!(
            "4th order fit {:.2} %; 2nd order (modal) {:.1} % on a fresh 0.1 Hz square; den {}",
            fit.fit_percent,
            fit2_val,
            fmt_poly(second.model.den())
        ),
        figure: Some("fig04_identification".into()),
    });
    rows.push(frf_bode(
        cx,
        &u[..u.len() / 2],
        &y[..y.len() / 2],
        &fit.tf,
        &second.model,
    )?);

    Ok(rows)
}

/// Beyond the paper: the empirical frequency response of the identification's sweep (Welch)
/// with the identified models' Bode over it (`figures/frf_bode`).
pub(super) fn frf_bode(
    cx: &mut Context,
    u: &[f64],
    y: &[f64],
    fourth: &TransferFunction,
    second: &TransferFunction,
) -> Result<Row> {
    use ipmc_ident::frf::{WelchOptions, welch_frf};
    let frf = welch_frf(
        &Dataset::new(u.to_vec(), y.to_vec(), TS_S)?,
        &WelchOptions::default(),
    )?;
    let h4 = fourth.freq_response(&frf.frequency_hz)?;
    let h2 = second.freq_response(&frf.frequency_hz)?;
    cx.out.figure(
        "frf_bode",
        &crate::figure::bode_figure(
            "Frequency response of the sweep (Welch) and the identified models",
            &frf,
            &[("4th order", &h4), ("2nd order", &h2)],
        ),
    )?;
    let (m4, p4) = ipmc_ident::frf::bode(&h4);
    cx.out.csv(
        "frf_bode",
        &[
            ("frequency_hz", &frf.frequency_hz),
            ("magnitude", &frf.magnitude),
            ("phase_deg", &frf.phase_deg),
            ("coherence", &frf.coherence),
            ("model4_magnitude", &m4),
            ("model4_phase_deg", &p4),
        ],
    )?;
    // How far the 4th-order model is from the estimate where the estimate is trustworthy.
    let (mut worst_db, mut top_hz, mut count) = (0.0_f64, 0.0_f64, 0);
    for (((&f, &g2), &m), &model) in frf
        .frequency_hz
        .iter()
        .zip(&frf.coherence)
        .zip(&frf.magnitude)
        .zip(&m4)
    {
        if g2 >= 0.9 && f <= 20.0 {
            worst_db = worst_db.max((20.0 * (model / m).log10()).abs());
            top_hz = top_hz.max(f);
            count += 1;
        }
    }
    Ok(Row {
        quantity: "frequency response of the sweep (beyond the paper)".into(),
        paper: "—".into(),
        ours: format!(
            "Welch, {} averages of {} samples (Hann, 50 % overlap): the 4th-order model within {worst_db:.1} dB of it at the {count} frequencies with γ² ≥ 0.9 up to {top_hz:.1} Hz",
            frf.n_averages, frf.segment_len
        ),
        figure: Some("frf_bode".into()),
    })
}
