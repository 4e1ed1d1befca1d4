use super::*;
use crate::Error;
use crate::dataset::Recording;
use ipmc_plant::IpmcModel;
use ipmc_plant::sensors::GaussianNoise;

/// Each parameter's interval covered the truth in 93–97 % of the replicas.
fn assert_coverage(names: &[&str], covered: &[usize], replicas: usize) {
    for (name, &c) in names.iter().zip(covered) {
        let rate = c as f64 / replicas as f64;
        eprintln!(
            "{name}: 95 % interval covered the truth in {:.1} % of {replicas}",
            100.0 * rate
        );
        assert!((0.93..=0.97).contains(&rate), "{name}: coverage {rate}");
    }
}

fn strip() -> IpmcModel {
    IpmcModel::builder()
        .gain(0.006)
        .tau1_s(0.114)
        .beta(1.0)
        .tau_r_s(4.8)
        .build()
        .unwrap()
}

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

#[test]
fn uneven_mode_simulation_matches_the_discretised_model() {
    // On a uniform grid the two-mode ZOH simulation equals ipmc-plant's ZOH transfer
    // function, an independent discretisation (matrix exponential).
    let m = strip();
    let t: Vec<f64> = (0..2000).map(|k| k as f64 * 1e-3).collect();
    let u: Vec<f64> = (0..2000).map(|k| ((k / 300) % 2) as f64).collect();
    let ours = simulate(&m, &t, &u).unwrap();
    let tf = m.discretize(1e-3).unwrap();
    let theirs = tf.forced_response(&u).unwrap();
    let scale = theirs.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for (a, b) in ours.iter().zip(&theirs) {
        assert!((a - b).abs() < 1e-9 * scale, "{a} vs {b}");
    }
}

#[test]
fn a_camera_step_with_dropped_frames_identifies_the_strip() {
    let (t, u) = camera_step();
    let truth = strip();
    let y = simulate(&truth, &t, &u).unwrap();
    let fit = fit_greybox(
        &Recording::new(t, u, y).unwrap(),
        &GreyBoxOptions::default(),
    )
    .unwrap();
    assert!((fit.gain.value - 0.006).abs() < 1e-9, "{fit:?}");
    assert!((fit.tau1_s.value - 0.114).abs() < 1e-6, "{fit:?}");
    assert!((fit.beta.value - 1.0).abs() < 1e-6, "{fit:?}");
    assert!((fit.tau_r_s.value - 4.8).abs() < 1e-4, "{fit:?}");
    assert!(fit.quality.fit_percent > 99.99);
}

#[test]
fn drift_and_offset_are_separated_from_the_strip() {
    let (t, u) = camera_step();
    let truth = IpmcModel::builder()
        .gain(0.006)
        .tau1_s(0.114)
        .beta(0.5)
        .tau_r_s(4.0)
        .build()
        .unwrap();
    let mut y = simulate(&truth, &t, &u).unwrap();
    for (y, t) in y.iter_mut().zip(&t) {
        *y += 2e-4 + 1e-5 * t;
    }
    let fit = FitOptions::builder().drift(true).build().unwrap();
    let o = GreyBoxOptions::builder().fit(fit).build().unwrap();
    let fit = fit_greybox(&Recording::new(t, u, y).unwrap(), &o).unwrap();
    assert!((fit.beta.value - 0.5).abs() < 1e-5, "{fit:?}");
    assert!(
        (fit.nuisance.offset.unwrap().value - 2e-4).abs() < 1e-8,
        "{fit:?}"
    );
    assert!(
        (fit.nuisance.drift_per_s.unwrap().value - 1e-5).abs() < 1e-9,
        "{fit:?}"
    );
}

/// The intervals cover the truth 95 % of the time: 400 noisy replicas of the camera step
/// (σ = 0.03 mm of a 6 mm swing), each parameter's coverage within 93–97 %.
#[test]
fn intervals_cover_the_truth() {
    let (t, u) = camera_step();
    let truth = IpmcModel::builder()
        .gain(0.006)
        .tau1_s(0.114)
        .beta(0.5)
        .tau_r_s(4.0)
        .build()
        .unwrap();
    let clean = simulate(&truth, &t, &u).unwrap();
    let mut noise = GaussianNoise::new(3e-5, 2026).unwrap();
    let replicas = 400;
    let mut covered = [0usize; 5];
    for _ in 0..replicas {
        let y: Vec<f64> = clean.iter().map(|c| c + noise.sample()).collect();
        let fit = fit_greybox(
            &Recording::new(t.clone(), u.clone(), y).unwrap(),
            &GreyBoxOptions::default(),
        )
        .unwrap();
        let checks = [
            fit.gain.covers(0.006),
            fit.tau1_s.covers(0.114),
            fit.beta.covers(0.5),
            fit.tau_r_s.covers(4.0),
            fit.static_gain.covers(0.003),
        ];
        for (c, ok) in covered.iter_mut().zip(checks) {
            *c += usize::from(ok);
        }
    }
    assert_coverage(
        &["K", "tau1", "beta", "tau_r", "K(1-beta)"],
        &covered,
        replicas,
    );
}

fn resonant() -> IpmcModel {
    IpmcModel::builder()
        .gain(0.006)
        .tau1_s(0.114)
        .beta(0.5)
        .tau_r_s(4.0)
        .resonance(8.0, 0.15)
        .build()
        .unwrap()
}

#[test]
fn resonant_simulation_matches_the_discretised_model() {
    // The four-mode ZOH simulation (one complex pair) against ipmc-plant's matrix
    // exponential discretisation of the same continuous model.
    let m = resonant();
    let t: Vec<f64> = (0..3000).map(|k| k as f64 * 5e-3).collect();
    let u: Vec<f64> = (0..3000).map(|k| ((k / 270) % 2) as f64 - 0.3).collect();
    let ours = simulate(&m, &t, &u).unwrap();
    let theirs = m.discretize(5e-3).unwrap().forced_response(&u).unwrap();
    let scale = theirs.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for (a, b) in ours.iter().zip(&theirs) {
        assert!((a - b).abs() < 1e-9 * scale, "{a} vs {b}");
    }
}

#[test]
fn a_whole_frame_delay_is_the_shifted_input() {
    // Two frames of delay at a uniform 60 fps: ipmc-plant's discretised model driven by
    // the input two samples late.
    let m = resonant();
    let t: Vec<f64> = (0..1200).map(|k| k as f64 / 60.0).collect();
    let u: Vec<f64> = (0..1200).map(|k| ((k / 170) % 2) as f64 - 0.4).collect();
    let ours = simulate_delayed(&m, 2.0 / 60.0, &t, &u).unwrap();
    let late: Vec<f64> = (0..1200)
        .map(|k| if k < 2 { 0.0 } else { u[k - 2] })
        .collect();
    let theirs = m
        .discretize(1.0 / 60.0)
        .unwrap()
        .forced_response(&late)
        .unwrap();
    let scale = theirs.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for (a, b) in ours.iter().zip(&theirs) {
        assert!((a - b).abs() < 1e-9 * scale, "{a} vs {b}");
    }
}

#[test]
fn a_fractional_delay_matches_a_fine_grid() {
    // A delay of 1.42 frames at 60 fps with dropped frames, against the discretised strip
    // on a 1/6000 s grid (which holds the sample times and the delayed breakpoints) whose
    // input is the held, delayed input.
    let m = IpmcModel::builder()
        .gain(0.006)
        .tau1_s(0.114)
        .beta(0.5)
        .tau_r_s(4.0)
        .build()
        .unwrap();
    let delay = 142.0 / 6000.0;
    let (t, u) = camera_step();
    let ours = simulate_delayed(&m, delay, &t, &u).unwrap();
    let fine_ts = 1.0 / 6000.0;
    let steps = (t[t.len() - 1] / fine_ts).round() as usize + 1;
    let held = |time: f64| {
        // The input of the last sample at or before `time − delay` (0 before the first).
        let s = time - delay;
        match t.iter().rposition(|&tk| tk <= s + 1e-9) {
            Some(j) => u[j],
            None => 0.0,
        }
    };
    let fine_u: Vec<f64> = (0..steps).map(|k| held(k as f64 * fine_ts)).collect();
    let fine = m
        .discretize(fine_ts)
        .unwrap()
        .forced_response(&fine_u)
        .unwrap();
    let scale = fine.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for (k, &tk) in t.iter().enumerate() {
        let i = (tk / fine_ts).round() as usize;
        assert!(
            (ours[k] - fine[i]).abs() < 1e-9 * scale,
            "t {tk}: {} vs {}",
            ours[k],
            fine[i]
        );
    }
    assert!(simulate_delayed(&m, -1e-3, &t, &u).is_err());
}

#[test]
fn a_camera_step_identifies_the_resonance_and_the_delay() {
    let (t, u) = camera_step();
    let truth = resonant();
    let y = simulate_delayed(&truth, 0.03, &t, &u).unwrap();
    let o = GreyBoxOptions::builder()
        .resonance(true)
        .fit(FitOptions::builder().delay(Delay::Fit).build().unwrap())
        .build()
        .unwrap();
    let fit = fit_greybox(&Recording::new(t.clone(), u.clone(), y).unwrap(), &o).unwrap();
    let r = fit.resonance_hz.unwrap();
    let z = fit.damping.unwrap();
    let d = fit.nuisance.delay_s.unwrap();
    assert!((fit.gain.value - 0.006).abs() < 1e-8, "{fit:?}");
    assert!((fit.tau1_s.value - 0.114).abs() < 1e-5, "{fit:?}");
    assert!((fit.beta.value - 0.5).abs() < 1e-5, "{fit:?}");
    assert!((fit.tau_r_s.value - 4.0).abs() < 1e-3, "{fit:?}");
    assert!((r.value - 8.0).abs() < 1e-4, "{fit:?}");
    assert!((z.value - 0.15).abs() < 1e-5, "{fit:?}");
    assert!((d.value - 0.03).abs() < 1e-6, "{fit:?}");
    // The response with the delay is the truth's.
    let again = fit.response(&t, &u).unwrap();
    let truth_y = simulate_delayed(&truth, 0.03, &t, &u).unwrap();
    for (a, b) in again.iter().zip(&truth_y) {
        assert!((a - b).abs() < 1e-7, "{a} vs {b}");
    }
}

/// Coverage with the resonance and the delay fitted too: 200 noisy replicas, each
/// parameter's 95 % interval within 93–97 %.
#[test]
fn resonance_and_delay_intervals_cover_the_truth() {
    let (t, u) = camera_step();
    let truth = resonant();
    let clean = simulate_delayed(&truth, 0.03, &t, &u).unwrap();
    let mut noise = GaussianNoise::new(3e-5, 7).unwrap();
    let o = GreyBoxOptions::builder()
        .resonance(true)
        .fit(FitOptions::builder().delay(Delay::Fit).build().unwrap())
        .build()
        .unwrap();
    let replicas = 200;
    let mut covered = [0usize; 7];
    for _ in 0..replicas {
        let y: Vec<f64> = clean.iter().map(|c| c + noise.sample()).collect();
        let fit = fit_greybox(&Recording::new(t.clone(), u.clone(), y).unwrap(), &o).unwrap();
        let checks = [
            fit.gain.covers(0.006),
            fit.tau1_s.covers(0.114),
            fit.beta.covers(0.5),
            fit.tau_r_s.covers(4.0),
            fit.resonance_hz.unwrap().covers(8.0),
            fit.damping.unwrap().covers(0.15),
            fit.nuisance.delay_s.unwrap().covers(0.03),
        ];
        for (c, ok) in covered.iter_mut().zip(checks) {
            *c += usize::from(ok);
        }
    }
    assert_coverage(
        &["K", "tau1", "beta", "tau_r", "f_n", "zeta", "delay"],
        &covered,
        replicas,
    );
}

#[test]
fn a_resonance_the_recording_cannot_resolve_is_refused() {
    // No resonance in the strip, a 60 fps step: the resonance the fit would need lies
    // above 30 Hz, where the recording says nothing.
    let (t, u) = camera_step();
    let y = simulate(&strip(), &t, &u).unwrap();
    let mut noise = GaussianNoise::new(3e-5, 3).unwrap();
    let y: Vec<f64> = y.iter().map(|y| y + noise.sample()).collect();
    let o = GreyBoxOptions::builder().resonance(true).build().unwrap();
    match fit_greybox(&Recording::new(t, u, y).unwrap(), &o) {
        Err(Error::Unresolved { parameter, .. }) => assert_eq!(parameter, "resonance_hz"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn fitting_a_delay_that_is_not_there_lands_on_the_same_strip() {
    // A scan whose every non-zero candidate lies beyond the record keeps 0, where √delay
    // has no slope (a zero Jacobian column): the search must still move the strip's
    // coordinates to the optimum the fit without a delay finds.
    let (t, u) = camera_step();
    let truth = IpmcModel::builder()
        .gain(0.006)
        .tau1_s(0.114)
        .beta(0.5)
        .tau_r_s(4.0)
        .build()
        .unwrap();
    let mut noise = GaussianNoise::new(3e-5, 11).unwrap();
    let y: Vec<f64> = simulate(&truth, &t, &u)
        .unwrap()
        .iter()
        .map(|y| y + noise.sample())
        .collect();
    let rec = Recording::new(t, u, y).unwrap();
    let plain = fit_greybox(&rec, &GreyBoxOptions::default()).unwrap();
    let delayed = fit_greybox(
        &rec,
        &GreyBoxOptions::builder()
            .fit(FitOptions::builder().delay(Delay::Fit).build().unwrap())
            .max_delay_s(Some(1e6))
            .build()
            .unwrap(),
    )
    .unwrap();
    let d = delayed.nuisance.delay_s.unwrap();
    assert!(d.covers(0.0), "{d:?}");
    for (a, b) in [
        (plain.gain, delayed.gain),
        (plain.tau1_s, delayed.tau1_s),
        (plain.beta, delayed.beta),
        (plain.tau_r_s, delayed.tau_r_s),
    ] {
        assert!(
            (a.value - b.value).abs() < 0.05 * a.std_err,
            "{a:?} vs {b:?}"
        );
    }
}

#[test]
fn bad_recordings_are_refused() {
    let (t, _) = camera_step();
    let zeros = vec![0.0; t.len()];
    let r = Recording::new(t.clone(), zeros.clone(), zeros.clone()).unwrap();
    assert!(matches!(
        fit_greybox(&r, &GreyBoxOptions::default()),
        Err(Error::NotPersistentlyExciting { .. })
    ));
    // A simulation at times that go back is refused too, not silently skipped.
    assert!(matches!(
        simulate(&strip(), &[0.0, 0.1, 0.05], &[1.0; 3]),
        Err(Error::NonUniformSampling { index: 2, .. })
    ));
    let mut back = t.clone();
    back[5] = back[4];
    assert!(matches!(
        Recording::new(back, zeros.clone(), zeros),
        Err(Error::NonUniformSampling { index: 5, .. })
    ));
}
