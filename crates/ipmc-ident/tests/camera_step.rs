//! The benchmark recording: a 20 s camera-like step (60 fps, 1 % of the frames lost,
//! 0.09 mm pixels, a slow drift) identifies the strip by the grey box, and the fitted model
//! predicts a fresh validation run as well as the true strip does.

#[path = "data/camera_recording.rs"]
mod camera_recording;

use camera_recording::{record, square, step, truth};
use ipmc_ident::dataset::Recording;
use ipmc_ident::greybox::{FitOptions, GreyBoxOptions, GreyBoxOptionsBuilder, fit_greybox};
use ipmc_ident::metrics::fit_percent;

fn options() -> GreyBoxOptionsBuilder {
    GreyBoxOptions::builder()
        .fit(FitOptions::builder().drift(true).build().unwrap())
        .quantum(Some(camera_recording::QUANTUM_MM))
}

#[test]
fn a_quantised_drifting_camera_step_identifies_the_strip() {
    let truth = truth();
    let (t, u, y) = record(&truth, step, 1);
    let lost = 1200 - t.len();
    assert!((5..=20).contains(&lost), "{lost} frames lost");
    let fit = fit_greybox(
        &Recording::new(t, u, y).unwrap(),
        &options().build().unwrap(),
    )
    .unwrap();
    eprintln!("{fit:?}");
    assert!(fit.beta.covers(truth.beta()), "β {:?}", fit.beta);
    // The noise under the pixels, recovered (0.02 mm).
    let sigma = fit.reading_noise_std.unwrap();
    assert!(
        (sigma / camera_recording::NOISE_MM - 1.0).abs() < 0.15,
        "σ {sigma}"
    );
    assert!(fit.tau_r_s.covers(truth.tau_r_s()), "τr {:?}", fit.tau_r_s);
    // A fresh run with another input: the fitted strip's simulation fits it within 0.1 % of
    // the true strip's.
    let (tv, uv, yv) = record(&truth, square, 2);
    let ours = fit_percent(&yv, &fit.response(&tv, &uv).unwrap()).unwrap();
    let best = fit_percent(
        &yv,
        &ipmc_ident::greybox::simulate(&truth, &tv, &uv).unwrap(),
    )
    .unwrap();
    eprintln!("validation fit: fitted {ours:.4} %, truth {best:.4} %");
    assert!(
        (ours - best).abs() <= 0.1,
        "fitted {ours} % vs truth {best} %"
    );
}

/// The intervals under pixels and drift, over 200 recordings: with the pixel size given
/// (`quantum`), the fit treats each reading as the interval it is. (Measured: K 94.5 %,
/// τ1 95.0 %, β 93.0 %, τr 94.0 %. Over 400 recordings β's falls to 92.8 %, K, τ1, τr stay
/// 94–96 %: β's interval is a little narrow on pixels, by a nonlinearity the normal
/// approximation misses; the observed information instead of the gradients' outer product
/// gives the same 92.8 %.) Without `quantum`, least squares on the readings as numbers is
/// biased by about one standard error in K and β, and covers 78 % (see the first test's
/// next test).
#[test]
fn intervals_cover_the_truth_on_quantised_recordings() {
    let truth = truth();
    let replicas = 200;
    let mut covered = [0usize; 4];
    for seed in 0..replicas {
        let (t, u, y) = record(&truth, step, 1000 + seed);
        let fit = fit_greybox(
            &Recording::new(t, u, y).unwrap(),
            &options().build().unwrap(),
        )
        .unwrap();
        for (c, ok) in covered.iter_mut().zip([
            fit.gain.covers(truth.gain()),
            fit.tau1_s.covers(truth.tau1_s()),
            fit.beta.covers(truth.beta()),
            fit.tau_r_s.covers(truth.tau_r_s()),
        ]) {
            *c += usize::from(ok);
        }
    }
    for (name, c) in ["K", "tau1", "beta", "tau_r"].iter().zip(covered) {
        let rate = c as f64 / replicas as f64;
        eprintln!(
            "{name}: covered in {:.1} % of {replicas} quantised recordings",
            100.0 * rate
        );
        assert!((0.93..=0.97).contains(&rate), "{name}: coverage {rate}");
    }
}

/// Least squares on the readings as numbers is biased by the pixels: K's and β's errors
/// average about one standard error, which the maximum likelihood over pixels removes.
#[test]
fn pixels_bias_least_squares_and_not_the_pixel_fit() {
    let truth = truth();
    let mean_z = |quantum: Option<f64>| {
        let o = options().quantum(quantum).build().unwrap();
        let mut z = [0.0; 2];
        let replicas = 60;
        for seed in 0..replicas {
            let (t, u, y) = record(&truth, step, 5000 + seed);
            let fit = fit_greybox(&Recording::new(t, u, y).unwrap(), &o).unwrap();
            z[0] += (fit.gain.value - truth.gain()) / fit.gain.std_err / replicas as f64;
            z[1] += (fit.beta.value - truth.beta()) / fit.beta.std_err / replicas as f64;
        }
        z
    };
    let plain = mean_z(None);
    let pixels = mean_z(Some(camera_recording::QUANTUM_MM));
    eprintln!("mean standardised error (K, β): least squares {plain:?}, over pixels {pixels:?}");
    // The mean of 60 standardised errors has a standard deviation of 0.13.
    assert!(plain[0] > 0.6 && plain[1] < -0.6, "{plain:?}");
    assert!(pixels[0].abs() < 0.4 && pixels[1].abs() < 0.4, "{pixels:?}");
}
