//! Criterion benchmark of the closed loop: the paper's PID on the 2nd-order plant, 20 s at
//! 1 kHz (20 000 steps), recorded.
//!
//! ```sh
//! cargo bench --bench control
//! ```

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ipmc::control::closed_loop::{LoopConfig, simulate};
use ipmc::control::pid::Pid;
use ipmc::plant::{IpmcModel, model};

fn bench(c: &mut Criterion) {
    let ts = 1e-3;
    let r = vec![5.0; 20_000];
    let config = LoopConfig::new(ts).expect("valid");
    let mut group = c.benchmark_group("closed_loop_20s");
    group.throughput(Throughput::Elements(r.len() as u64));
    let paper = model::paper_model(ts).expect("valid");
    let relaxing = IpmcModel::default().discretize(ts).expect("valid");
    for (name, h) in [("paper_eq2", &paper), ("relaxing", &relaxing)] {
        group.bench_function(format!("pid/{name}/fixed_filter"), |b| {
            b.iter(|| {
                let mut plant = h.fixed_simulator::<2>().expect("order 2");
                let mut pid = Pid::paper(0.5, 20.0, 0.0, ts).expect("valid");
                black_box(simulate(&mut plant, &mut pid, black_box(&r), &config).expect("runs"))
            })
        });
        group.bench_function(format!("pid/{name}/dyn_plant"), |b| {
            b.iter(|| {
                let mut plant: Box<dyn ipmc::plant::DiscreteSystem> = Box::new(h.simulator());
                let mut pid = Pid::paper(0.5, 20.0, 0.0, ts).expect("valid");
                black_box(simulate(plant.as_mut(), &mut pid, black_box(&r), &config).expect("runs"))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
