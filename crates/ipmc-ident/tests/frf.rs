//! The Welch frequency response against scipy (`tests/data/frf_welch.json`, written by
//! `tests/data/gen_frf_reference.py`), against known models, its fit, and the input design.

// Parallel arrays (frequency, magnitude, coherence, the model) are read by index.
#![allow(clippy::needless_range_loop)]

use ipmc_ident::dataset::Dataset;
use ipmc_ident::design::{MultisineOptions, multisine, prbs_for_band};
use ipmc_ident::frf::{Detrend, WelchOptions, bode, welch_frf};
use ipmc_ident::frf_fit::{FrfFitOptions, fit_frf};
use ipmc_ident::{Error, ModelOrders};
use ipmc_plant::sensors::GaussianNoise;
use ipmc_plant::{Complex64, IpmcModel, Limit, TransferFunction};
use serde_json::Value;

fn reference() -> Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/frf_welch.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn vec_of(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// The largest deviation relative to the reference array's largest magnitude.
fn max_dev(got: &[f64], want: &[f64]) -> f64 {
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    got.iter()
        .zip(want)
        .map(|(a, b)| (a - b).abs() / scale)
        .fold(0.0, f64::max)
}

#[test]
fn welch_matches_scipy_welch_csd_and_coherence() {
    let r = reference();
    let data = Dataset::new(
        vec_of(&r["u"]),
        vec_of(&r["y"]),
        r["ts_s"].as_f64().unwrap(),
    )
    .unwrap();
    for case in r["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let detrend = match case["detrend"].as_str().unwrap() {
            "constant" => Detrend::Constant,
            "linear" => Detrend::Linear,
            other => panic!("{other}"),
        };
        let len = case["segment_len"].as_u64().unwrap() as usize;
        let o = WelchOptions::builder()
            .segment_len(Some(len))
            .detrend(detrend)
            .build()
            .unwrap();
        let frf = welch_frf(&data, &o).unwrap();
        assert_eq!(frf.n_averages, (3000 - len / 2) / (len / 2), "{name}");
        let re: Vec<f64> = frf.puy.iter().map(|c| c.re).collect();
        let im: Vec<f64> = frf.puy.iter().map(|c| c.im).collect();
        let h_re: Vec<f64> = frf.response.iter().map(|c| c.re).collect();
        let h_im: Vec<f64> = frf.response.iter().map(|c| c.im).collect();
        let devs = [
            (
                "frequency_hz",
                max_dev(&frf.frequency_hz, &vec_of(&case["frequency_hz"])),
            ),
            ("puu", max_dev(&frf.puu, &vec_of(&case["puu"]))),
            ("pyy", max_dev(&frf.pyy, &vec_of(&case["pyy"]))),
            ("puy_re", max_dev(&re, &vec_of(&case["puy_re"]))),
            ("puy_im", max_dev(&im, &vec_of(&case["puy_im"]))),
            (
                "coherence",
                max_dev(&frf.coherence, &vec_of(&case["coherence"])),
            ),
            ("h_re", max_dev(&h_re, &vec_of(&case["h_re"]))),
            ("h_im", max_dev(&h_im, &vec_of(&case["h_im"]))),
        ];
        eprintln!("{name}: {devs:?}");
        for (what, d) in devs {
            assert!(d < 1e-10, "{name}/{what}: {d:e}");
        }
        // Element by element too: the coherence and H relative to each value.
        for (k, (g, w)) in frf
            .coherence
            .iter()
            .zip(vec_of(&case["coherence"]))
            .enumerate()
        {
            assert!(
                (g - w).abs() <= 1e-10 * w.abs() + 1e-14,
                "{name}: coherence[{k}]"
            );
        }
    }
}

fn noise(sigma: f64, seed: u64, n: usize) -> Vec<f64> {
    let mut g = GaussianNoise::new(sigma, seed).unwrap();
    (0..n).map(|_| g.sample()).collect()
}

/// A lightly damped resonance at 2 Hz behind a fast lag, ZOH-discretised at 100 Hz.
fn resonant() -> TransferFunction {
    let wn = 2.0 * std::f64::consts::PI * 2.0;
    let den = ipmc_plant::poly::mul(&[1.0, 2.0 * 0.2 * wn, wn * wn], &[0.02, 1.0]);
    ipmc_plant::ContinuousTf::new(vec![wn * wn], den)
        .unwrap()
        .discretize(0.01, ipmc_plant::Discretization::ZeroOrderHold)
        .unwrap()
}

/// Compares the estimate with the model at the excitation's lines (`line(k)` for bin `k`)
/// where the coherence is at least 0.95, up to 10 Hz, in segments of two periods. Without
/// noise the estimate there is the model's response; with noise, the fraction within 3σ.
fn compare_at_lines(
    name: &str,
    plant: &TransferFunction,
    u: Vec<f64>,
    period: usize,
    line: impl Fn(usize) -> bool,
) {
    let ts = plant.ts_s();
    let segment = 2 * period;
    // In periodic steady state, as a periodic experiment is analysed: one period is run
    // first and dropped.
    let mut run_in = u[..period].to_vec();
    run_in.extend_from_slice(&u);
    let clean = plant.forced_response(&run_in).unwrap()[period..].to_vec();
    let o = WelchOptions::builder()
        .segment_len(Some(segment))
        .build()
        .unwrap();
    let exact = welch_frf(&Dataset::new(u.clone(), clean.clone(), ts).unwrap(), &o).unwrap();
    let model = plant.freq_response(&exact.frequency_hz).unwrap();
    let mut worst_exact = 0.0_f64;
    for k in 0..exact.len() {
        let bin = (exact.frequency_hz[k] * segment as f64 * ts).round() as usize;
        if line(bin) && exact.frequency_hz[k] <= 10.0 {
            worst_exact = worst_exact.max((exact.response[k] - model[k]).norm() / model[k].norm());
        }
    }
    let y: Vec<f64> = clean
        .iter()
        .zip(noise(0.05, 7, u.len()))
        .map(|(a, b)| a + b)
        .collect();
    let frf = welch_frf(&Dataset::new(u, y, ts).unwrap(), &o).unwrap();
    let model = plant.freq_response(&frf.frequency_hz).unwrap();
    let (mag, phase) = bode(&model);
    let (mut checked, mut mag_in, mut phase_in) = (0, 0, 0);
    for k in 0..frf.len() {
        let f = frf.frequency_hz[k];
        let bin = (f * segment as f64 * ts).round() as usize;
        if !line(bin) || frf.coherence[k] < 0.95 || f > 10.0 {
            continue;
        }
        checked += 1;
        // The phase's σ is σ(|H|)/|H| rad (Bendat & Piersol).
        let sigma = frf.magnitude_std[k];
        if (frf.magnitude[k] - mag[k]).abs() <= 3.0 * sigma {
            mag_in += 1;
        }
        let dphi = frf.phase_deg[k] - phase[k];
        let dphi = dphi - 360.0 * (dphi / 360.0).round();
        if dphi.abs().to_radians() <= 3.0 * sigma / mag[k] {
            phase_in += 1;
        }
    }
    eprintln!(
        "{name}: noise-free, worst |ΔH|/|H| {worst_exact:.2e} at the lines; with noise {checked} lines with γ² ≥ 0.95 up to 10 Hz, {} averages: {mag_in} magnitudes and {phase_in} phases within 3σ",
        frf.n_averages
    );
    assert!(worst_exact < 1e-9, "{name}: {worst_exact}");
    assert!(checked >= 50, "{name}: {checked}");
    // ~99.7 % for a Gaussian with known σ; σ here comes from the estimated coherence of 13
    // averages, whose tails are heavier.
    assert!(mag_in as f64 >= 0.97 * checked as f64, "{name}: {mag_in}");
    assert!(
        phase_in as f64 >= 0.97 * checked as f64,
        "{name}: {phase_in}"
    );
}

/// Periodic excitation analysed in segments of two periods: the periodic Hann window leaks a
/// line only into the adjacent bins, which hold no line, so the estimate at each line is the
/// plant's (between lines it is their average; `ipmc_ident::frf`'s docs say so).
#[test]
fn frf_of_a_known_model_driven_by_prbs_and_multisine_agrees_with_it() {
    let plant = resonant();
    let ts = 0.01;
    let prbs = prbs_for_band((0.05, 10.0), ts, &Limit::default()).unwrap();
    let period = prbs.samples_per_bit * ((1 << prbs.bits) - 1);
    let u = prbs.signal.sample(ts, 300.0).unwrap();
    compare_at_lines("prbs", &plant, u, period, |bin| bin % 2 == 0);
    let o = MultisineOptions::builder()
        .period_samples(Some(2048))
        .build()
        .unwrap();
    let ms = multisine((0.05, 10.0), 300.0, ts, &o).unwrap();
    let lines: Vec<usize> = ms
        .frequency_hz
        .iter()
        .map(|f| (f * 2048.0 * ts).round() as usize)
        .collect();
    compare_at_lines("multisine", &plant, ms.u, 2048, |bin| {
        bin % 2 == 0 && lines.binary_search(&(bin / 2)).is_ok()
    });
}

#[test]
fn the_grey_box_model_response_is_its_discretisation_below_nyquist() {
    // The continuous strip and its ZOH discretisation agree where ZOH's half-sample delay is
    // small: the model response over an FRF's grid from either is the same there.
    let strip = IpmcModel::builder()
        .gain(0.006)
        .tau_r_s(4.8)
        .build()
        .unwrap();
    let freqs: Vec<f64> = (1..100).map(|k| 0.01 * k as f64).collect();
    let hc = strip.freq_response(&freqs).unwrap();
    let hd = strip
        .discretize(1e-3)
        .unwrap()
        .freq_response(&freqs)
        .unwrap();
    for (k, (a, b)) in hc.iter().zip(&hd).enumerate() {
        // ZOH: H_d(e^{jωT}) ≈ G(jω) e^{−jωT/2}; at 1 Hz and 1 ms, 0.3 % of a radian.
        let delay = Complex64::from_polar(1.0, -std::f64::consts::PI * freqs[k] * 1e-3);
        assert!((a * delay - b).norm() <= 1e-4 * a.norm(), "{k}");
    }
}

/// The Welch estimate of `resonant()` driven by white noise (60 000 samples), output noise σ.
fn white_noise_frf(sigma: f64) -> ipmc_ident::frf::Frf {
    let plant = resonant();
    let u = noise(1.0, 3, 60_000);
    let mut y = plant.forced_response(&u).unwrap();
    if sigma > 0.0 {
        for (v, e) in y.iter_mut().zip(noise(sigma, 11, u.len())) {
            *v += e;
        }
    }
    welch_frf(&Dataset::new(u, y, 0.01).unwrap(), &WelchOptions::default()).unwrap()
}

#[test]
fn frequency_fit_recovers_a_known_model_from_its_noisy_frf() {
    let plant = resonant();
    let spec = ModelOrders::with_orders(3, 3, 1).unwrap();
    // Noise-free: the model itself (the Welch estimate's leakage is ~1e-6 here).
    let exact = fit_frf(&white_noise_frf(0.0), &spec, &FrfFitOptions::default()).unwrap();
    for (a, b) in exact.tf.poles().unwrap().iter().zip(plant.poles().unwrap()) {
        assert!((a - b).norm() < 1e-4, "{a} vs {b}");
    }
    // Output noise σ = 0.01 (SNR ~ 40 dB at the resonance, ~0 dB at 15 Hz).
    let frf = white_noise_frf(0.01);
    let fit = fit_frf(&frf, &spec, &FrfFitOptions::default()).unwrap();
    eprintln!(
        "fit: poles {:?} (true {:?}), χ²/frequency {:.3} over {}, {:.2} %, SK {}, GN {}",
        fit.tf.poles().unwrap(),
        plant.poles().unwrap(),
        fit.chi2_per_frequency,
        fit.frequency_hz.len(),
        fit.fit_percent,
        fit.sk_iterations,
        fit.gauss_newton_steps
    );
    assert!(fit.stable);
    // The model explains the estimate to within its scatter (χ² per frequency ≈ 1; the
    // overlap's correlation and the noisy coherence raise it a little).
    assert!(fit.chi2_per_frequency < 1.6, "{}", fit.chi2_per_frequency);
    for (a, b) in fit.tf.poles().unwrap().iter().zip(plant.poles().unwrap()) {
        assert!((a - b).norm() < 2e-3, "{a} vs {b}");
    }
    let fh = fit.tf.freq_response(&frf.frequency_hz).unwrap();
    let th = plant.freq_response(&frf.frequency_hz).unwrap();
    for (k, (a, b)) in fh.iter().zip(&th).enumerate() {
        if frf.frequency_hz[k] <= 10.0 {
            assert!(
                (a - b).norm() < 0.01 * b.norm(),
                "f = {}",
                frf.frequency_hz[k]
            );
        }
    }
    // Gauss–Newton after SK does not make the weighted error worse than SK alone, nor SK
    // than Levy's linearisation.
    let sk_only = FrfFitOptions::builder()
        .gauss_newton_steps(0)
        .build()
        .unwrap();
    let sk_only = fit_frf(&frf, &spec, &sk_only).unwrap();
    assert!(fit.weighted_error <= sk_only.weighted_error * (1.0 + 1e-12));
    let levy = FrfFitOptions::builder()
        .sk_iterations(0)
        .gauss_newton_steps(0)
        .build()
        .unwrap();
    let levy = fit_frf(&frf, &spec, &levy).unwrap();
    eprintln!(
        "weighted error: Levy {:.1}, SK {:.1}, SK + GN {:.1}",
        levy.weighted_error, sk_only.weighted_error, fit.weighted_error
    );
    assert!(sk_only.weighted_error <= levy.weighted_error);
}

#[test]
fn bad_records_and_settings_are_refused_by_name() {
    let u: Vec<f64> = (0..1000).map(|k| ((k * 7919) % 13) as f64 - 6.0).collect();
    let data = Dataset::new(u.clone(), u.clone(), 0.01).unwrap();
    let seg = |len| {
        WelchOptions::builder()
            .segment_len(Some(len))
            .build()
            .unwrap()
    };
    assert!(matches!(
        welch_frf(&data, &seg(1001)),
        Err(Error::SegmentLength {
            segment_len: 1001,
            samples: 1000,
            ..
        })
    ));
    assert!(matches!(
        WelchOptions::builder().segment_len(Some(8)).build(),
        Err(Error::SegmentLength { segment_len: 8, .. })
    ));
    let e = WelchOptions::builder().overlap(0.99).build().unwrap_err();
    assert!(e.to_string().contains("overlap"), "{e}");
    let short = Dataset::new(u[..50].to_vec(), u[..50].to_vec(), 0.01).unwrap();
    assert!(matches!(
        welch_frf(&short, &WelchOptions::default()),
        Err(Error::TooFewSamples { got: 50, .. })
    ));
    let flat = Dataset::new(vec![2.0; 1000], u.clone(), 0.01).unwrap();
    let e = welch_frf(&flat, &WelchOptions::default()).unwrap_err();
    assert!(matches!(e, Error::NoInputPower { .. }), "{e}");
    // Non-finite data never reach the estimate: the dataset names the sample.
    let mut nan = u.clone();
    nan[17] = f64::NAN;
    assert!(matches!(
        Dataset::new(nan, u.clone(), 0.01),
        Err(Error::NonFiniteSample {
            column: "u",
            index: 17,
            ..
        })
    ));
    // The fit: a band upside down, an impossible coherence threshold.
    assert!(matches!(
        FrfFitOptions::builder().band_hz(Some((5.0, 1.0))).build(),
        Err(Error::InvalidBand { .. })
    ));
    assert!(FrfFitOptions::builder().min_coherence(1.0).build().is_err());
}

#[test]
fn multisine_is_flat_in_band_within_the_limit_and_below_schroeders_crest() {
    let ts = 1e-3;
    let limit = Limit::symmetric(2.5).unwrap();
    let o = MultisineOptions::builder()
        .period_samples(Some(10_000))
        .limit(limit)
        .build()
        .unwrap();
    let m = multisine((0.2, 5.0), 30.0, ts, &o).unwrap();
    assert_eq!(m.u.len(), 30_000);
    assert_eq!(m.frequency_hz.len(), 49); // 0.2, 0.3, …, 5.0 Hz
    let max = m.u.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    assert!(max <= 2.5, "{max}");
    assert!(max >= 2.5 * (1.0 - 1e-12));
    eprintln!(
        "crest factor {:.4} (Schroeder {:.4}) over {} lines",
        m.crest_factor,
        m.schroeder_crest_factor,
        m.frequency_hz.len()
    );
    assert!(m.crest_factor < m.schroeder_crest_factor);
    assert!(m.crest_factor < 1.6);
    // The period repeats.
    assert!((0..10_000).all(|k| (m.u[k] - m.u[k + 20_000]).abs() < 1e-15));
    // Its spectrum by a plain DFT of one period: flat within 1 dB on the lines, and the
    // lines' amplitude as reported; nothing at the bins between (below −100 dB).
    let p = 10_000;
    let amp = |k: usize| {
        let (mut re, mut im) = (0.0, 0.0);
        for (n, u) in m.u[..p].iter().enumerate() {
            let a = -2.0 * std::f64::consts::PI * ((n * k) % p) as f64 / p as f64;
            re += u * a.cos();
            im += u * a.sin();
        }
        2.0 * (re * re + im * im).sqrt() / p as f64
    };
    let line_amps: Vec<f64> = (2..=50).map(amp).collect();
    let (lo, hi) = line_amps
        .iter()
        .fold((f64::INFINITY, 0.0_f64), |(a, b), &v| (a.min(v), b.max(v)));
    assert!(20.0 * (hi / lo).log10() < 1.0, "{lo} .. {hi}");
    assert!((hi - m.line_amplitude_v).abs() < 1e-6 * hi);
    for k in [1, 51, 60, 300] {
        assert!(amp(k) < 1e-5 * lo, "bin {k}: {}", amp(k));
    }
    // Refusals: an empty or inverted band, above Nyquist, a period longer than the record.
    for band in [(5.0, 1.0), (0.0, 1.0), (1.0, 600.0), (f64::NAN, 1.0)] {
        assert!(matches!(
            multisine(band, 30.0, ts, &o),
            Err(Error::InvalidBand { .. })
        ));
    }
    assert!(matches!(
        multisine((0.21, 0.29), 30.0, ts, &o),
        Err(Error::InvalidBand { .. })
    ));
    let long = MultisineOptions::builder()
        .period_samples(Some(40_000))
        .limit(limit)
        .build()
        .unwrap();
    assert!(matches!(
        multisine((0.2, 5.0), 30.0, ts, &long),
        Err(Error::SegmentLength { .. })
    ));
    let unlimited = MultisineOptions::builder()
        .period_samples(Some(10_000))
        .limit(Limit::none())
        .build();
    assert!(unlimited.is_err());
}

#[test]
fn prbs_bit_period_and_register_follow_the_band() {
    let d = prbs_for_band((0.1, 5.0), 1e-3, &Limit::default()).unwrap();
    // Tb = floor(0.443/(5 Hz · 1 ms)) = 88 samples; (2ⁿ − 1)·88 ms ≥ 10 s → n = 7.
    assert_eq!(d.samples_per_bit, 88);
    assert!((d.bit_period_s - 0.088).abs() < 1e-12);
    assert_eq!(d.bits, 7);
    assert!(d.half_power_hz >= 5.0 && d.period_s >= 10.0);
    let u = d.signal.sample(1e-3, 1.0).unwrap();
    assert!(u.iter().all(|v| (v.abs() - 3.0).abs() < 1e-15));
    // Its spectrum: within 3 dB of the low-frequency level up to f_hi (the sinc² rule).
    let u = d.signal.sample(1e-3, 120.0).unwrap();
    let frf = welch_frf(
        &Dataset::new(u.clone(), u, 1e-3).unwrap(),
        &WelchOptions::builder()
            .segment_len(Some(16_384))
            .build()
            .unwrap(),
    )
    .unwrap();
    let low = frf.puu[..20].iter().sum::<f64>() / 20.0;
    for (f, p) in frf.frequency_hz.iter().zip(&frf.puu) {
        if (0.5..=5.0).contains(f) {
            assert!(*p > 0.5 * low * 0.8, "{f} Hz: {p} vs {low}");
        }
    }
    assert!(matches!(
        prbs_for_band((0.1, 450.0), 1e-3, &Limit::default()),
        Err(Error::InvalidBand { .. })
    ));
    assert!(matches!(
        prbs_for_band((1e-12, 1.0), 1e-3, &Limit::default()),
        Err(Error::InvalidBand { .. })
    ));
}
