//! Criterion benchmark of the whole output-error identification on the shared
//! `ipmc_sweep_step` case (20 000 samples at 1 kHz, 4th order) and on `oe_prbs7`.
//!
//! ```sh
//! cargo bench --bench identify
//! ```
//! SIPPY's and scipy's figures on the same data are in BENCHMARKS.md.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};

#[path = "../crates/ipmc-ident/tests/data/camera_recording.rs"]
mod camera_recording;
use ipmc::ident::dataset::{Columns, Dataset, Recording};
use ipmc::ident::oe::{OeOptions, output_error};
use ipmc::ident::{ModelOrders, arx};
use ipmc::ident::{ct, greybox};

fn load(name: &str) -> Dataset {
    let path = format!(
        "{}/crates/ipmc-ident/tests/data/{name}.csv",
        env!("CARGO_MANIFEST_DIR")
    );
    Dataset::from_csv_path(&path, &Columns::default()).expect("reference data")
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("identify");
    group.sample_size(20);
    for (name, order) in [("ipmc_sweep_step", 4), ("oe_prbs7", 2)] {
        let data = load(name);
        let spec = ModelOrders::new(order).expect("valid order");
        let options = OeOptions::default();
        group.bench_function(format!("{name}/output_error"), |b| {
            b.iter(|| black_box(output_error(black_box(&data), &spec, &options).expect("fit")))
        });
        group.bench_function(format!("{name}/arx"), |b| {
            b.iter(|| black_box(arx::arx(black_box(&data), &spec).expect("arx")))
        });
    }
    // The grey-box strip from a camera-like step: 20 s at 60 fps, 1 % of frames dropped,
    // σ = 0.03 mm (issue 15: ≤ 50 ms a fit).
    let truth = ipmc::plant::IpmcModel::builder()
        .gain(0.006)
        .tau1_s(0.114)
        .beta(0.5)
        .tau_r_s(4.0)
        .build()
        .expect("valid strip");
    let t: Vec<f64> = (0..1200)
        .filter(|k| k % 100 != 37)
        .map(|k| k as f64 / 60.0)
        .collect();
    let u: Vec<f64> = t
        .iter()
        .map(|&t| if t >= 0.5 { 1.0 } else { 0.0 })
        .collect();
    let mut noise = ipmc::plant::sensors::GaussianNoise::new(3e-5, 7).expect("sigma");
    let y: Vec<f64> = greybox::simulate(&truth, &t, &u)
        .expect("simulate")
        .into_iter()
        .map(|y| y + noise.sample())
        .collect();
    let rec = Recording::new(t, u, y).expect("recording");
    let options = greybox::GreyBoxOptions::default();
    group.bench_function("greybox_camera_step_1188", |b| {
        b.iter(|| black_box(greybox::fit_greybox(black_box(&rec), &options).expect("fit")))
    });
    // The same recording as a continuous-time transfer function: 2 poles, 1 zero, an offset
    // (the strip is K(1 − β)(τr/(1 − β) s + 1)/((τ1 s + 1)(τr s + 1))).
    let options = ct::CtOptions::builder(2, 1).build().expect("options");
    group.bench_function("ct_2p1z_camera_step_1188", |b| {
        b.iter(|| black_box(ct::fit_ct(black_box(&rec), &options).expect("fit")))
    });
    // The resonant strip (8 Hz, ζ = 0.15) from the same kind of step: 4 poles, 1 zero.
    let resonant = ipmc::plant::IpmcModel::builder()
        .gain(0.006)
        .tau1_s(0.114)
        .beta(0.5)
        .tau_r_s(4.0)
        .resonance(8.0, 0.15)
        .build()
        .expect("valid strip");
    let model = ct::CtModel::new(
        resonant.static_gain(),
        vec![
            ct::Section::from_real_poles(4.0, 0.114).expect("taus"),
            ct::Section::Pair {
                wn_rad_s: 2.0 * std::f64::consts::PI * 8.0,
                zeta: 0.15,
            },
        ],
        vec![8.0],
        0.0,
    )
    .expect("model");
    let y: Vec<f64> = model
        .simulate(rec.t_s(), rec.u())
        .expect("simulate")
        .into_iter()
        .map(|y| y + noise.sample())
        .collect();
    let rec = Recording::new(rec.t_s().to_vec(), rec.u().to_vec(), y).expect("recording");
    let options = ct::CtOptions::builder(4, 1).build().expect("options");
    group.bench_function("ct_4p1z_resonant_camera_step_1188", |b| {
        b.iter(|| black_box(ct::fit_ct(black_box(&rec), &options).expect("fit")))
    });
    // The issue's recording: 60 fps, 1 % lost, 0.09 mm pixels, a drift; least squares and the
    // fit over pixels (EM), then with a resonance and a delay fitted too.
    let truth = camera_recording::truth();
    let (t, u, y) = camera_recording::record(&truth, camera_recording::step, 1);
    let rec = Recording::new(t, u, y).expect("recording");
    let drift = greybox::FitOptions::builder().drift(true);
    let plain = greybox::GreyBoxOptions::builder().fit(drift.build().expect("options"));
    let pixels = plain.quantum(Some(camera_recording::QUANTUM_MM));
    let everything = pixels
        .resonance(true)
        .fit(drift.delay(greybox::Delay::Fit).build().expect("options"))
        .build()
        .expect("options");
    let (plain, pixels) = (
        plain.build().expect("options"),
        pixels.build().expect("options"),
    );
    for (name, o) in [
        ("greybox_pixels_drift_least_squares", plain),
        ("greybox_pixels_drift_em", pixels),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| black_box(greybox::fit_greybox(black_box(&rec), &o).expect("fit")))
        });
    }
    // The same camera on a resonant strip (8 Hz, ζ = 0.15), a resonance and a delay fitted.
    let resonant = ipmc::plant::IpmcModel::builder()
        .gain(6.0)
        .tau1_s(0.114)
        .beta(0.5)
        .tau_r_s(4.0)
        .resonance(8.0, 0.15)
        .build()
        .expect("valid strip");
    let (t, u, y) = camera_recording::record(&resonant, camera_recording::step, 1);
    let rec = Recording::new(t, u, y).expect("recording");
    group.bench_function("greybox_pixels_drift_em_resonance_delay", |b| {
        b.iter(|| black_box(greybox::fit_greybox(black_box(&rec), &everything).expect("fit")))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
