//! Criterion benchmark of the closed loop: the paper's PID on the 2nd-order plant, 20 s at
//! 1 kHz (20 000 steps), recorded; the Taguchi tune; the hold-time bound; one MPC step at the
//! camera rate and at the laser's 1 kHz.
//!
//! ```sh
//! cargo bench --bench control
//! ```

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ipmc::control::closed_loop::{LoopOptions, simulate};
use ipmc::control::metrics::Band;
use ipmc::control::pid::Pid;
use ipmc::control::taguchi::TaguchiSearch;
use ipmc::control::tune::{Cost, default_pid_factors, tune_pid};
use ipmc::plant::{IpmcModel, model};

fn bench(c: &mut Criterion) {
    let ts = 1e-3;
    let r = vec![5.0; 20_000];
    let config = LoopOptions::new(ts).expect("valid");
    let mut group = c.benchmark_group("closed_loop_20s");
    group.throughput(Throughput::Elements(r.len() as u64));
    let paper = model::paper_model_mm(ts).expect("valid");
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

    // A full Taguchi tune of the paper's PID: L9, 8 refinement rounds, 20 s runs at 1 kHz.
    let mut group = c.benchmark_group("tune_pid_20s");
    group.sample_size(10);
    let factors = default_pid_factors();
    let search = TaguchiSearch::builder()
        .iterations(8)
        .build()
        .expect("valid");
    for (name, h) in [("paper_eq2", &paper), ("relaxing", &relaxing)] {
        group.bench_function(format!("{name}/hold_cost"), |b| {
            b.iter(|| {
                black_box(tune_pid(h, &r, &config, &factors, Cost::Hold, &search).expect("tunes"))
            })
        });
    }
    group.finish();
}

/// The hold-time bound (a few LPs) and one MPC step at the camera rate.
fn bench_bound_and_mpc(c: &mut Criterion) {
    use ipmc::control::Controller;
    use ipmc::control::bound::{HoldProblem, hold_bound};
    use ipmc::control::mpc::Mpc;
    let mut group = c.benchmark_group("hold_bound");
    group.sample_size(10);
    let strip = IpmcModel::default();
    let plant_10ms = strip.discretize(0.01).expect("valid");
    for (name, band) in [("r5_2pct_ts10ms", 0.1), ("r5_vanishing_ts10ms", 1e-4)] {
        let problem = HoldProblem::builder(plant_10ms.clone(), 5.0)
            .band(Band::mm(band).expect("valid"))
            .build()
            .expect("valid");
        group.bench_function(name, |b| {
            b.iter(|| black_box(hold_bound(&problem).expect("solves")))
        });
    }
    // Issue 12: the same bound at finer sample periods (1 ms: 14 414 samples), certified.
    for (name, ts) in [
        ("r5_2pct_ts5ms", 0.005),
        ("r5_2pct_ts2ms", 0.002),
        ("r5_2pct_ts1ms", 0.001),
    ] {
        let problem = HoldProblem::builder(strip.discretize(ts).expect("valid"), 5.0)
            .band(Band::mm(0.1).expect("valid"))
            .build()
            .expect("valid");
        group.bench_function(name, |b| {
            b.iter(|| black_box(hold_bound(&problem).expect("solves")))
        });
    }
    group.finish();
    let mut group = c.benchmark_group("mpc_60hz");
    let plant = strip.discretize(1.0 / 60.0).expect("valid");
    let mut sim = plant.simulator();
    let mut mpc = Mpc::builder(plant.clone())
        .band(Band::mm(0.1).expect("valid"))
        .build()
        .expect("valid");
    let mut k = 0usize;
    // One control step per iteration along a real closed loop (restarted every 10 s, before
    // the hold ends), so the QP sees the states it meets in use.
    group.bench_function("step_horizon_4s_20_blocks", |b| {
        b.iter(|| {
            if k.is_multiple_of(600) {
                mpc.reset();
                ipmc::plant::DiscreteSystem::reset(&mut sim);
            }
            k += 1;
            let y = ipmc::plant::DiscreteSystem::output(&sim);
            let u = mpc.update(5.0, y);
            ipmc::plant::DiscreteSystem::step(&mut sim, u);
            black_box(u)
        })
    });
    group.finish();
    // The same controller at the laser's 1 kHz (1 ms sample, default horizon 4 s and 20
    // blocks), one step per iteration along a closed loop restarted every 10 s.
    let mut group = c.benchmark_group("mpc_1khz");
    group.sample_size(20);
    let plant = strip.discretize(1e-3).expect("valid");
    let mut sim = plant.simulator();
    let mut mpc = Mpc::builder(plant.clone())
        .band(Band::mm(0.1).expect("valid"))
        .build()
        .expect("valid");
    let mut k = 0usize;
    group.bench_function("step_horizon_4s_20_blocks", |b| {
        b.iter(|| {
            if k.is_multiple_of(10_000) {
                mpc.reset();
                ipmc::plant::DiscreteSystem::reset(&mut sim);
            }
            k += 1;
            let y = ipmc::plant::DiscreteSystem::output(&sim);
            let u = mpc.update(5.0, y);
            ipmc::plant::DiscreteSystem::step(&mut sim, u);
            black_box(u)
        })
    });
    group.finish();
}

criterion_group!(benches, bench, bench_bound_and_mpc);
criterion_main!(benches);
