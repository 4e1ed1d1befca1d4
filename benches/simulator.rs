//! Criterion benchmark of the per-sample simulators: orders 2 and 4, 10⁶ samples.
//!
//! ```sh
//! cargo bench --bench simulator
//! ```
//! Throughput is reported per sample (criterion's "elements"). The scipy `lfilter` peer on the
//! same models is `benches/peers/lfilter_peer.py`; both figures are in BENCHMARKS.md.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ipmc::plant::{DiscreteSystem, TransferFunction, model};

const N: usize = 1_000_000;

fn resonant_4th() -> TransferFunction {
    TransferFunction::new(
        vec![
            3.304260902581291e-05,
            9.832874649617906e-05,
            -9.869443071730544e-05,
            -3.2644084544175556e-05,
        ],
        vec![
            1.0,
            -3.973542810374769,
            5.9232947253736175,
            -3.9259384585264208,
            0.9761865490009488,
        ],
        1e-3,
    )
    .expect("valid reference model")
}

/// ±1 from a fixed-seed xorshift, like the peer's random binary input.
fn input() -> Vec<f64> {
    let mut state = 0x9E37_79B9_7F4A_7C15_u64;
    (0..N)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            if state & 1 == 0 { -1.0 } else { 1.0 }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let u = input();
    let mut y = vec![0.0; N];
    let models = [
        ("order2_paper_eq2", model::paper_model(1e-3).expect("valid")),
        ("order4_resonant", resonant_4th()),
    ];
    let mut group = c.benchmark_group("simulate_1e6");
    group.throughput(Throughput::Elements(N as u64));
    group.sample_size(20);
    for (name, h) in &models {
        let mut f = h.simulator();
        group.bench_function(format!("{name}/filter"), |b| {
            b.iter(|| {
                f.reset();
                f.simulate_into(black_box(&u), &mut y);
                black_box(y[N - 1])
            })
        });
        let mut f = h.simulator();
        group.bench_function(format!("{name}/step_loop"), |b| {
            b.iter(|| {
                f.reset();
                let mut acc = 0.0;
                for &un in black_box(&u) {
                    acc += f.step(un);
                }
                black_box(acc)
            })
        });
        let mut s = h.to_state_space().simulator();
        // A concrete FixedFilter<N> in a per-sample loop: what a closed-loop simulation sees.
        match h.order() {
            2 => bench_fixed(
                &mut group,
                name,
                h.fixed_simulator::<2>().expect("order 2"),
                &u,
            ),
            4 => bench_fixed(
                &mut group,
                name,
                h.fixed_simulator::<4>().expect("order 4"),
                &u,
            ),
            _ => {}
        }
        group.bench_function(format!("{name}/state_space"), |b| {
            b.iter(|| {
                s.reset();
                s.simulate_into(black_box(&u), &mut y);
                black_box(y[N - 1])
            })
        });
    }
    group.finish();
}

fn bench_fixed<const K: usize>(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    mut f: ipmc::plant::FixedFilter<K>,
    u: &[f64],
) {
    group.bench_function(format!("{name}/fixed_step_loop"), |b| {
        b.iter(|| {
            f.reset();
            let mut acc = 0.0;
            for &un in black_box(u) {
                acc += f.step(un);
            }
            black_box(acc)
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
