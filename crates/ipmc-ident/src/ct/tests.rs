use super::*;
use crate::Error;
use crate::dataset::Recording;
use crate::uncertainty::Estimate;
use ipmc_plant::IpmcModel;
use ipmc_plant::sensors::GaussianNoise;

/// 20 s at 60 fps with 1 % of the frames dropped, a 1 V step from rest at 0.5 s.
fn camera_step() -> (Vec<f64>, Vec<f64>) {
    let t: Vec<f64> = (0..1200)
        .filter(|k| k % 100 != 37)
        .map(|k| k as f64 / 60.0)
        .collect();
    let u = t
        .iter()
        .map(|&t| if t >= 0.5 { 1.0 } else { 0.0 })
        .collect();
    (t, u)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// The real time constants and complex pairs of a fit, slowest first.
fn split(fit: &CtFit) -> (Vec<f64>, Vec<(f64, f64)>) {
    let mut real = Vec::new();
    let mut pairs = Vec::new();
    for p in &fit.poles {
        match p {
            PoleEstimate::Real { tau_s } => real.push(tau_s.value),
            PoleEstimate::Pair { wn_rad_s, zeta } => pairs.push((wn_rad_s.value, zeta.value)),
        }
    }
    real.sort_by(|a, b| b.total_cmp(a));
    (real, pairs)
}

#[test]
fn an_instantaneous_response_ends_in_a_refusal_not_a_hang() {
    // y = u (to 1e-9): the best one-pole fit has τ → 0, e^θ underflows and [A B]·dt goes
    // infinite. The exponential is refused there, the search steps back, and the fit ends.
    let t: Vec<f64> = (0..400).map(|k| k as f64 * 0.01).collect();
    let u: Vec<f64> = (0..400)
        .map(|k| if (k / 25) % 2 == 0 { 1.0 } else { -1.0 })
        .collect();
    let y: Vec<f64> = u
        .iter()
        .enumerate()
        .map(|(k, v)| v + 1e-9 * ((k * 7919) % 13) as f64)
        .collect();
    let rec = Recording::new(t, u, y).unwrap();
    // As the discrete fit's start asks for it (`oe`): no offset, a fixed zero delay.
    let fit = FitOptions::builder()
        .delay(Delay::Fixed { delay_s: 0.0 })
        .offset(false)
        .build()
        .unwrap();
    let options = CtOptions::builder(1, 0).fit(fit).build().unwrap();
    let fit = fit_ct(&rec, &options);
    assert!(
        matches!(fit, Err(Error::NotIdentifiable { .. })),
        "{:?}",
        fit.map(|f| f.poles)
    );
}

#[test]
fn simulation_matches_ipmc_plants_zoh_discretisation() {
    // The resonant 4-pole strip: our cascade and exponentials against ipmc-plant's
    // controllable-form ZOH transfer function, an independent path.
    let strip = IpmcModel::builder()
        .gain(0.006)
        .tau1_s(0.114)
        .beta(0.5)
        .tau_r_s(4.0)
        .resonance(8.0, 0.15)
        .build()
        .unwrap();
    let ours = CtModel::new(
        0.003,
        vec![
            Section::from_real_poles(4.0, 0.114).unwrap(),
            Section::Pair {
                wn_rad_s: 2.0 * std::f64::consts::PI * 8.0,
                zeta: 0.15,
            },
        ],
        vec![8.0],
        0.0,
    )
    .unwrap();
    // At 60 fps (at 1 kHz the plant's 4th-order z-polynomials, poles within 2.5e-4 of
    // z = 1, themselves round at the 1e-9 level).
    let ts = 1.0 / 60.0;
    let t: Vec<f64> = (0..1200).map(|k| k as f64 * ts).collect();
    let u: Vec<f64> = (0..1200).map(|k| ((k / 90) % 2) as f64).collect();
    let y = ours.simulate(&t, &u).unwrap();
    let reference = strip.discretize(ts).unwrap().forced_response(&u).unwrap();
    let scale = reference.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for (a, b) in y.iter().zip(&reference) {
        assert!((a - b).abs() < 1e-9 * scale, "{a} vs {b}");
    }
    // And our own conversion through ContinuousTf agrees with the plant's model.
    let h = ours.to_discrete(ts).unwrap();
    let again = h.forced_response(&u).unwrap();
    for (a, b) in again.iter().zip(&reference) {
        assert!((a - b).abs() < 1e-9 * scale, "{a} vs {b}");
    }
    // A delay of 7 samples: the shifted-breakpoint integration against z⁻⁷.
    let delayed = CtModel::new(0.003, ours.sections().to_vec(), vec![8.0], 7.0 * ts).unwrap();
    let y = delayed.simulate(&t, &u).unwrap();
    let reference = delayed
        .to_discrete(ts)
        .unwrap()
        .forced_response(&u)
        .unwrap();
    for (a, b) in y.iter().zip(&reference) {
        assert!((a - b).abs() < 1e-9 * scale, "{a} vs {b}");
    }
    assert!(delayed.to_discrete(2.0 * ts / 3.0).is_err());
}

#[test]
fn a_fractional_delay_splits_the_hold_exactly() {
    // A first-order lag, a unit step at t = 0 delayed by d: y = K (1 − e^(−(t − d)/τ)).
    let m = CtModel::new(1.5, vec![Section::Real { tau_s: 0.2 }], vec![], 0.03).unwrap();
    let t: Vec<f64> = (0..200)
        .map(|k| k as f64 / 60.0 + 1e-4 * ((k * 7) % 5) as f64)
        .collect();
    let u = vec![1.0; t.len()];
    let y = m.simulate(&t, &u).unwrap();
    for (tk, yk) in t.iter().zip(&y) {
        let exact = if *tk - t[0] > 0.03 {
            1.5 * (1.0 - (-(tk - t[0] - 0.03) / 0.2).exp())
        } else {
            0.0
        };
        assert!((yk - exact).abs() < 1e-12, "t {tk}: {yk} vs {exact}");
    }
}

#[test]
fn two_poles_and_a_zero_from_a_camera_step() {
    let (t, u) = camera_step();
    let truth = CtModel::new(
        0.006,
        vec![Section::from_real_poles(1.5, 0.114).unwrap()],
        vec![0.5],
        0.0,
    )
    .unwrap();
    let y: Vec<f64> = truth
        .simulate(&t, &u)
        .unwrap()
        .iter()
        .map(|y| y + 1e-4)
        .collect();
    let fit = fit_ct(
        &Recording::new(t, u, y).unwrap(),
        &CtOptions::builder(2, 1).build().unwrap(),
    )
    .unwrap();
    let (real, pairs) = split(&fit);
    assert!(pairs.is_empty(), "{fit:?}");
    assert!(rel(fit.gain.value, 0.006) < 1e-6, "{fit:?}");
    assert!(rel(real[0], 1.5) < 1e-6, "{fit:?}");
    assert!(rel(real[1], 0.114) < 1e-6, "{fit:?}");
    assert!(rel(fit.zeros_tau_s[0].value, 0.5) < 1e-6, "{fit:?}");
    assert!(
        rel(fit.nuisance.offset.unwrap().value, 1e-4) < 1e-6,
        "{fit:?}"
    );
    assert!(fit.quality.fit_percent > 99.99);
}

#[test]
fn the_resonant_strip_from_a_camera_step() {
    let (t, u) = camera_step();
    let strip = IpmcModel::builder()
        .gain(0.006)
        .tau1_s(0.114)
        .beta(0.5)
        .tau_r_s(4.0)
        .resonance(8.0, 0.15)
        .build()
        .unwrap();
    let truth = CtModel::new(
        0.003,
        vec![
            Section::from_real_poles(4.0, 0.114).unwrap(),
            Section::Pair {
                wn_rad_s: 2.0 * std::f64::consts::PI * 8.0,
                zeta: 0.15,
            },
        ],
        vec![8.0],
        0.0,
    )
    .unwrap();
    let y = truth.simulate(&t, &u).unwrap();
    // The truth is the plant's strip (checked on a uniform grid above): same DC gain.
    assert!(rel(strip.static_gain(), 0.003) < 1e-12);
    let fit = fit_ct(
        &Recording::new(t, u, y).unwrap(),
        &CtOptions::builder(4, 1).build().unwrap(),
    )
    .unwrap();
    let (real, pairs) = split(&fit);
    assert_eq!((real.len(), pairs.len()), (2, 1), "{fit:?}");
    assert!(rel(fit.gain.value, 0.003) < 1e-6, "{fit:?}");
    assert!(rel(real[0], 4.0) < 1e-5, "{fit:?}");
    assert!(rel(real[1], 0.114) < 1e-5, "{fit:?}");
    assert!(
        rel(pairs[0].0, 2.0 * std::f64::consts::PI * 8.0) < 1e-5,
        "{fit:?}"
    );
    assert!(rel(pairs[0].1, 0.15) < 1e-5, "{fit:?}");
    assert!(rel(fit.zeros_tau_s[0].value, 8.0) < 1e-5, "{fit:?}");
    let tf = fit.model.to_continuous_tf().unwrap();
    assert!(rel(tf.dc_gain().unwrap(), 0.003) < 1e-6);
}

#[test]
fn a_delay_of_30_ms_is_recovered() {
    let (t, u) = camera_step();
    let truth = CtModel::new(
        0.006,
        vec![Section::from_real_poles(0.8, 0.05).unwrap()],
        vec![],
        0.030,
    )
    .unwrap();
    let y = truth.simulate(&t, &u).unwrap();
    let fit = FitOptions::builder().delay(Delay::Fit).build().unwrap();
    let o = CtOptions::builder(2, 0).fit(fit).build().unwrap();
    let fit = fit_ct(&Recording::new(t, u, y).unwrap(), &o).unwrap();
    let d = fit.nuisance.delay_s.unwrap();
    assert!((d.value - 0.030).abs() < 1e-7, "{fit:?}");
    let (real, _) = split(&fit);
    assert!(
        rel(real[0], 0.8) < 1e-6 && rel(real[1], 0.05) < 1e-5,
        "{fit:?}"
    );
}

#[test]
fn jittered_time_stamps_work() {
    // Every interval different (±2 ms of jitter): one exponential per sample.
    let t: Vec<f64> = (0..600)
        .map(|k| k as f64 / 60.0 + 2e-3 * (((k * 7919) % 101) as f64 / 50.0 - 1.0))
        .collect();
    let u: Vec<f64> = t
        .iter()
        .map(|&t| if t >= 0.3 { 1.0 } else { 0.0 })
        .collect();
    let truth = CtModel::new(
        2.0,
        vec![Section::Pair {
            wn_rad_s: 12.0,
            zeta: 0.3,
        }],
        vec![],
        0.0,
    )
    .unwrap();
    let y = truth.simulate(&t, &u).unwrap();
    let fit = fit_ct(
        &Recording::new(t, u, y).unwrap(),
        &CtOptions::builder(2, 0).build().unwrap(),
    )
    .unwrap();
    let (_, pairs) = split(&fit);
    assert!(
        rel(pairs[0].0, 12.0) < 1e-6 && rel(pairs[0].1, 0.3) < 1e-6,
        "{fit:?}"
    );
    assert!(rel(fit.gain.value, 2.0) < 1e-6);
}

/// The intervals cover the truth 95 % of the time: 1000 noisy replicas of a first-order
/// step (K, τ only), each parameter's coverage within 93–97 %.
#[test]
fn intervals_cover_the_truth() {
    let t: Vec<f64> = (0..300)
        .filter(|k| k % 100 != 37)
        .map(|k| k as f64 / 60.0)
        .collect();
    let u: Vec<f64> = t
        .iter()
        .map(|&t| if t >= 0.5 { 1.0 } else { 0.0 })
        .collect();
    let truth = CtModel::new(0.006, vec![Section::Real { tau_s: 0.4 }], vec![], 0.0).unwrap();
    let clean = truth.simulate(&t, &u).unwrap();
    let mut noise = GaussianNoise::new(1e-4, 2027).unwrap();
    let fit = FitOptions::builder().offset(false).build().unwrap();
    let o = CtOptions::builder(1, 0).fit(fit).build().unwrap();
    let replicas = 1000;
    let mut covered = [0usize; 2];
    for _ in 0..replicas {
        let y: Vec<f64> = clean.iter().map(|c| c + noise.sample()).collect();
        let fit = fit_ct(&Recording::new(t.clone(), u.clone(), y).unwrap(), &o).unwrap();
        let PoleEstimate::Real { tau_s } = fit.poles[0] else {
            panic!("{fit:?}")
        };
        covered[0] += usize::from(fit.gain.covers(0.006));
        covered[1] += usize::from(tau_s.covers(0.4));
    }
    for (name, c) in ["K", "tau_s"].iter().zip(covered) {
        let rate = c as f64 / replicas as f64;
        eprintln!(
            "{name}: 95 % interval covered the truth in {:.1} % of {replicas}",
            100.0 * rate
        );
        assert!((0.93..=0.97).contains(&rate), "{name}: coverage {rate}");
    }
}

#[test]
fn the_noisy_resonant_strip_lands_within_its_intervals() {
    // σ = 0.03 mm on a 3 mm step: the start's Steiglitz–McBride poles find the resonance
    // (plain ARX, biased by the noise, does not), and every estimate is within 4 standard
    // errors of the truth.
    let (t, u) = camera_step();
    let truth = CtModel::new(
        0.003,
        vec![
            Section::from_real_poles(4.0, 0.114).unwrap(),
            Section::Pair {
                wn_rad_s: 2.0 * std::f64::consts::PI * 8.0,
                zeta: 0.15,
            },
        ],
        vec![8.0],
        0.0,
    )
    .unwrap();
    let mut noise = GaussianNoise::new(3e-5, 7).unwrap();
    let y: Vec<f64> = truth
        .simulate(&t, &u)
        .unwrap()
        .into_iter()
        .map(|y| y + noise.sample())
        .collect();
    let fit = fit_ct(
        &Recording::new(t, u, y).unwrap(),
        &CtOptions::builder(4, 1).build().unwrap(),
    )
    .unwrap();
    let near = |e: &Estimate, x: f64| (e.value - x).abs() < 4.0 * e.std_err;
    assert!(near(&fit.gain, 0.003), "{fit:?}");
    assert!(near(&fit.zeros_tau_s[0], 8.0), "{fit:?}");
    let mut taus = Vec::new();
    for p in &fit.poles {
        match p {
            PoleEstimate::Real { tau_s } => taus.push(*tau_s),
            PoleEstimate::Pair { wn_rad_s, zeta } => {
                assert!(near(wn_rad_s, 2.0 * std::f64::consts::PI * 8.0), "{fit:?}");
                assert!(near(zeta, 0.15), "{fit:?}");
            }
        }
    }
    taus.sort_by(|a, b| b.value.total_cmp(&a.value));
    assert_eq!(taus.len(), 2, "{fit:?}");
    assert!(near(&taus[0], 4.0) && near(&taus[1], 0.114), "{fit:?}");
}

#[test]
fn bad_requests_are_refused_naming_the_value() {
    let (t, u) = camera_step();
    let truth = CtModel::new(1.0, vec![Section::Real { tau_s: 0.3 }], vec![], 0.0).unwrap();
    let y = truth.simulate(&t, &u).unwrap();
    assert!(matches!(
        CtOptions::builder(2, 2).build(),
        Err(Error::InvalidOrder {
            name: "n_zeros",
            value: 2,
            ..
        })
    ));
    assert!(matches!(
        CtOptions::builder(MAX_POLES + 1, 0).build(),
        Err(Error::InvalidOrder {
            name: "n_poles",
            value: 9,
            ..
        })
    ));
    assert!(matches!(
        CtOptions::builder(0, 0).build(),
        Err(Error::InvalidOrder {
            name: "n_poles",
            ..
        })
    ));
    let o = FitOptions::builder()
        .delay(Delay::Fixed { delay_s: -0.01 })
        .build();
    assert!(matches!(o, Err(Error::InvalidParameter(p)) if p.name == "delay_s"));
    // Ten parameters (K, 4 poles, 3 zeros, offset, drift) from 10 samples.
    let short = Recording::new(t[..10].to_vec(), u[..10].to_vec(), y[..10].to_vec()).unwrap();
    let fit = FitOptions::builder().drift(true).build().unwrap();
    let o = CtOptions::builder(4, 3).fit(fit).build().unwrap();
    assert!(matches!(
        fit_ct(&short, &o),
        Err(Error::TooFewSamples {
            needed: 12,
            got: 10,
            ..
        })
    ));
    let zeros = vec![0.0; t.len()];
    let flat = Recording::new(t.clone(), zeros.clone(), y.clone()).unwrap();
    assert!(matches!(
        fit_ct(&flat, &CtOptions::builder(1, 0).build().unwrap()),
        Err(Error::NotPersistentlyExciting { rank: 0, .. })
    ));
    let mut bad = u.clone();
    bad[3] = f64::NAN;
    assert!(matches!(
        truth.simulate(&t, &bad),
        Err(Error::NonFiniteSample {
            column: "u",
            index: 3,
            ..
        })
    ));
    assert!(matches!(
        Recording::new(t.clone(), bad, y),
        Err(Error::NonFiniteSample {
            column: "u",
            index: 3,
            ..
        })
    ));
    assert!(matches!(
        CtModel::new(1.0, vec![Section::Real { tau_s: -1.0 }], vec![], 0.0),
        Err(Error::InvalidParameter(p)) if p.name == "tau_s"
    ));
}

#[test]
fn a_model_the_data_do_not_determine_is_refused() {
    // A first-order step fitted with three poles and two zeros: the extra pole–zero pairs
    // cancel and move freely without changing the response.
    let (t, u) = camera_step();
    let truth = CtModel::new(1.0, vec![Section::Real { tau_s: 0.3 }], vec![], 0.0).unwrap();
    let y = truth.simulate(&t, &u).unwrap();
    let rec = Recording::new(t, u, y).unwrap();
    let err = fit_ct(&rec, &CtOptions::builder(3, 2).build().unwrap()).unwrap_err();
    assert!(matches!(err, Error::NotIdentifiable { .. }), "{err:?}");
    eprintln!("{err}");
}
