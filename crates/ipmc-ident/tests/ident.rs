//! ipmc-ident against the shared identification cases and their peers' results
//! (`tests/data/*.json`: SIPPY, scipy's Levenberg–Marquardt, numpy's ARX).

use approx::assert_relative_eq;
use ipmc_ident::dataset::{Columns, Dataset};
use ipmc_ident::oe::{OeOptions, TerminationReason, output_error};
use ipmc_ident::{ModelOrders, arx, metrics};
use serde_json::Value;

fn data(name: &str) -> (Dataset, Value) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");
    let d = Dataset::from_csv_path(format!("{dir}/{name}.csv"), &Columns::default()).unwrap();
    let text = std::fs::read_to_string(format!("{dir}/{name}.json")).unwrap();
    (d, serde_json::from_str(&text).unwrap())
}

fn vec_of(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn oe_prbs7_matches_scipy_levenberg_marquardt() {
    let (d, reference) = data("oe_prbs7");
    let fit = output_error(&d, &ModelOrders::new(2).unwrap(), &OeOptions::default()).unwrap();
    // The bar: scipy LM and SIPPY reach 93.866 %.
    assert!(fit.fit_percent >= 93.86, "fit {}", fit.fit_percent);
    // Same minimum as scipy's LM (its own convergence tolerance is ~1e-8).
    let peer = &reference["oe_scipy_lm_from_arx"];
    for (a, b) in fit.model.b.iter().zip(vec_of(&peer["b"])) {
        assert_relative_eq!(*a, b, max_relative = 1e-6);
    }
    for (a, b) in fit.model.f.iter().zip(vec_of(&peer["f"])) {
        assert_relative_eq!(*a, b, max_relative = 1e-6);
    }
    assert!(fit.fit_percent >= peer["fit_percent"].as_f64().unwrap() - 1e-6);
    assert!(matches!(
        fit.termination,
        TerminationReason::Converged | TerminationReason::StepTooSmall
    ));
    // The ARX start is numpy's ARX.
    let arx_ref = &reference["arx_numpy_lstsq"];
    assert_relative_eq!(
        fit.arx_fit_percent,
        arx_ref["fit_percent"].as_f64().unwrap(),
        max_relative = 1e-8
    );
}

#[test]
fn ipmc_sweep_step_reaches_the_true_models_fit() {
    let (d, reference) = data("ipmc_sweep_step");
    let fit = output_error(&d, &ModelOrders::new(4).unwrap(), &OeOptions::default()).unwrap();
    let truth = reference["truth"]["fit_percent"].as_f64().unwrap();
    // Goal: within 0.05 of the truth's 98.97 %, where SIPPY stops at 86.2 % and scipy at 78.5 %.
    assert!(
        fit.fit_percent >= truth - 0.05,
        "fit {} vs truth {truth}",
        fit.fit_percent
    );
    assert!(fit.tf.is_stable().unwrap());
    // The identified poles are the true ones (within the noise's reach).
    let true_tf = ipmc_ident::PolyModel {
        spec: ModelOrders::new(4).unwrap(),
        b: vec_of(&reference["truth"]["b"]),
        f: vec_of(&reference["truth"]["f"]),
    }
    .to_tf(d.ts_s())
    .unwrap();
    let slowest = |h: &ipmc_ident::ipmc_plant::TransferFunction| {
        h.poles()
            .unwrap()
            .iter()
            .map(|p| p.norm())
            .fold(0.0, f64::max)
    };
    assert_relative_eq!(slowest(&fit.tf), slowest(&true_tf), max_relative = 1e-5);
    // DC gain within 1 % of the truth's 6 mm/V.
    assert_relative_eq!(fit.tf.dc_gain().unwrap(), 6.0, max_relative = 1e-2);
    // Residuals of a correct model: its simulation error is the sensor noise (0.02 mm).
    let yhat = fit.tf.forced_response(d.u()).unwrap();
    let rms = metrics::mse(d.y(), &yhat).unwrap().sqrt();
    assert!((rms - 0.02).abs() < 0.002, "residual rms {rms}");
}

#[test]
fn arx_alone_is_biased_on_the_ipmc_case() {
    let (d, reference) = data("ipmc_sweep_step");
    let m = arx::arx(&d, &ModelOrders::new(4).unwrap()).unwrap();
    let yhat = m.to_tf(d.ts_s()).unwrap().forced_response(d.u()).unwrap();
    let fit = metrics::fit_percent(d.y(), &yhat).unwrap();
    // numpy's lstsq ARX on the same data: 75.32 %.
    let peer = reference["arx_numpy_lstsq"]["fit_percent"]
        .as_f64()
        .unwrap();
    assert_relative_eq!(fit, peer, max_relative = 1e-4);
}

/// The paper's pipeline end to end (as `examples/identify_ipmc.rs`): sweep + step into the
/// 4th-order resonant IPMC, sensor noise and camera quantisation, identify the 4th order,
/// reduce to the 2nd, validate both on a fresh low-frequency experiment and below 1 Hz.
#[test]
fn paper_pipeline_sweep_step_identify_reduce_validate() {
    use ipmc_ident::ipmc_plant::IpmcModel;
    use ipmc_ident::ipmc_plant::sensors::{GaussianNoise, Quantizer};
    use ipmc_ident::ipmc_plant::signals::Signal;
    use ipmc_ident::{modal, reduce};

    let ts = 1e-3;
    let truth = IpmcModel::builder()
        .gain(9.0)
        .tau1_s(0.114)
        .beta(1.0 / 3.0)
        .tau_r_s(4.0)
        .resonance(8.0, 0.15)
        .build()
        .unwrap()
        .discretize(ts)
        .unwrap();
    let measure = |u: &[f64], seed| {
        let mut noise = GaussianNoise::new(0.02, seed).unwrap();
        let q = Quantizer::new(0.09).unwrap();
        truth
            .forced_response(u)
            .unwrap()
            .iter()
            .map(|y| q.quantize(y + noise.sample()))
            .collect::<Vec<f64>>()
    };
    let u = Signal::concat(vec![
        (Signal::linear_sweep(0.05, 20.0, 10.0, 0.5).unwrap(), 10.0),
        (Signal::constant(0.5).unwrap(), 10.0),
    ])
    .unwrap()
    .sample(ts, 20.0)
    .unwrap();
    let y = measure(&u, 1);
    let data = Dataset::new(u, y, ts).unwrap();
    let fit = output_error(&data, &ModelOrders::new(4).unwrap(), &OeOptions::default()).unwrap();
    let truth_fit =
        metrics::fit_percent(data.y(), &truth.forced_response(data.u()).unwrap()).unwrap();
    assert!(
        fit.fit_percent >= truth_fit - 0.05,
        "{} vs truth {truth_fit}",
        fit.fit_percent
    );

    let reduced = modal::modal_reduction(&fit.tf, 2).unwrap();
    let truncated = reduce::balanced_truncation(&fit.tf, 2).unwrap();
    assert_eq!(reduced.model.order(), 2);

    // Validation: the paper's 0.1 Hz square drive, fresh noise.
    let uv = Signal::square(0.1, 0.5).unwrap().sample(ts, 20.0).unwrap();
    let yv = measure(&uv, 2);
    let score = |h: &ipmc_ident::ipmc_plant::TransferFunction| {
        metrics::fit_percent(&yv, &h.forced_response(&uv).unwrap()).unwrap()
    };
    let (v_truth, v4, v2, vbt) = (
        score(&truth),
        score(&fit.tf),
        score(&reduced.model),
        score(&truncated.model),
    );
    assert!(v4 >= v_truth - 0.05, "4th order {v4} vs truth {v_truth}");
    // The 2nd order keeps the slow dynamics: most of the fit at low frequency…
    assert!(v2 >= 95.0, "2nd order {v2}");
    // …where balanced truncation, which keeps the resonance, does much worse.
    assert!(vbt < v2 - 20.0, "balanced truncation {vbt} vs modal {v2}");

    // Below 1 Hz: the 4th order within 0.5 %, the 2nd within 6 % of the truth.
    let freqs: Vec<f64> = (0..=20)
        .map(|k| 10f64.powf(-2.0 + 0.1 * k as f64))
        .collect();
    let h_true = truth.freq_response(&freqs).unwrap();
    let worst = |h: &ipmc_ident::ipmc_plant::TransferFunction| {
        h.freq_response(&freqs)
            .unwrap()
            .iter()
            .zip(&h_true)
            .map(|(a, b)| (a - b).norm() / b.norm())
            .fold(0.0, f64::max)
    };
    assert!(
        worst(&fit.tf) < 0.005,
        "4th order FR error {}",
        worst(&fit.tf)
    );
    assert!(
        worst(&reduced.model) < 0.06,
        "2nd order FR error {}",
        worst(&reduced.model)
    );
}
