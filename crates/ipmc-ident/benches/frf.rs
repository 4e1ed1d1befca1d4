//! Criterion benchmarks of the frequency-domain side of identification: the Welch frequency
//! response of 60 000 samples (1 min at 1 kHz; default segment 8192, 13 averages, and a
//! non-power-of-two 6000-sample segment through Bluestein), its fit, and the multisine
//! design (0.1–5 Hz, 60 s at 1 kHz, 295 lines, 200 clipping iterations).
//!
//! ```sh
//! cargo bench -p ipmc-ident --bench frf
//! ```

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ipmc_ident::ModelOrders;
use ipmc_ident::dataset::Dataset;
use ipmc_ident::design::{MultisineOptions, multisine, prbs_for_band};
use ipmc_ident::frf::{WelchOptions, welch_frf};
use ipmc_ident::frf_fit::{FrfFitOptions, fit_frf};
use ipmc_plant::{IpmcModel, Limit};

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("frf");
    group.sample_size(20);
    let plant = IpmcModel::builder()
        .gain(9.0)
        .beta(1.0 / 3.0)
        .tau_r_s(4.0)
        .resonance(8.0, 0.15)
        .build()
        .expect("model")
        .discretize(1e-3)
        .expect("discretised");
    let u = prbs_for_band((0.1, 20.0), 1e-3, &Limit::default())
        .expect("prbs")
        .signal
        .sample(1e-3, 60.0)
        .expect("samples");
    let y = plant.forced_response(&u).expect("response");
    let data = Dataset::new(u, y, 1e-3).expect("dataset");
    let default = WelchOptions::default();
    group.bench_function("welch_60000_samples/segment_8192", |b| {
        b.iter(|| black_box(welch_frf(black_box(&data), &default).expect("frf")))
    });
    let bluestein = WelchOptions::builder()
        .segment_len(Some(6000))
        .build()
        .expect("options");
    group.bench_function("welch_60000_samples/segment_6000_bluestein", |b| {
        b.iter(|| black_box(welch_frf(black_box(&data), &bluestein).expect("frf")))
    });
    let frf = welch_frf(&data, &default).expect("frf");
    let spec = ModelOrders::new(4).expect("order");
    let fit_options = FrfFitOptions::builder()
        .band_hz(Some((0.0, 20.0)))
        .build()
        .expect("options");
    group.bench_function("fit_frf_order_4", |b| {
        b.iter(|| black_box(fit_frf(black_box(&frf), &spec, &fit_options).expect("fit")))
    });
    let ms = MultisineOptions::default();
    group.bench_function("multisine_0.1-5Hz_60s_1kHz", |b| {
        b.iter(|| black_box(multisine((0.1, 5.0), 60.0, 1e-3, &ms).expect("design")))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
