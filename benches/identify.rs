//! Criterion benchmark of the whole output-error identification on the shared
//! `ipmc_sweep_step` case (20 000 samples at 1 kHz, 4th order) and on `oe_prbs7`.
//!
//! ```sh
//! cargo bench --bench identify
//! ```
//! SIPPY's and scipy's figures on the same data are in BENCHMARKS.md.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ipmc::ident::dataset::{Columns, Dataset};
use ipmc::ident::oe::{OeOptions, output_error};
use ipmc::ident::{ModelSpec, arx};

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
        let spec = ModelSpec::new(order).expect("valid order");
        let options = OeOptions::default();
        group.bench_function(format!("{name}/output_error"), |b| {
            b.iter(|| black_box(output_error(black_box(&data), &spec, &options).expect("fit")))
        });
        group.bench_function(format!("{name}/arx"), |b| {
            b.iter(|| black_box(arx::arx(black_box(&data), &spec).expect("arx")))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
