//! The MPC on the relaxing strip across sample periods: its hold, the bound's, QP failures
//! and time: `cargo run --release -p ipmc-control --example mpc_ts -- [r_mm] [band_%] [ts…]`.

use ipmc_control::bound::{HoldProblem, hold_bound};
use ipmc_control::closed_loop::{LoopOptions, simulate};
use ipmc_control::metrics::{Band, held_in_band_s};
use ipmc_control::mpc::Mpc;
use ipmc_plant::IpmcModel;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let r = args.first().copied().unwrap_or(5.0);
    let band = args.get(1).copied().unwrap_or(2.0);
    let ts_list = if args.len() > 2 {
        args[2..].to_vec()
    } else {
        vec![1.0 / 60.0, 0.01, 0.005, 0.002, 0.001]
    };
    for ts in ts_list {
        let plant = IpmcModel::default().discretize(ts)?;
        let delta = band / 100.0 * r;
        let bound = hold_bound(
            &HoldProblem::builder(plant.clone(), r)
                .band(Band::mm(delta)?)
                .build()?,
        )?;
        let t = bound.bound_s.unwrap_or(0.0);
        let mut mpc = Mpc::builder(plant.clone()).band(Band::mm(delta)?).build()?;
        let reference = vec![r; ((t + 3.0) / ts).ceil() as usize];
        let t0 = std::time::Instant::now();
        let trace = simulate(
            &mut plant.simulator(),
            &mut mpc,
            &reference,
            &LoopOptions::new(ts)?,
        )?;
        let dt = t0.elapsed().as_secs_f64();
        let hold = held_in_band_s(&trace, Band::mm(delta)?, 0.5);
        let stats = mpc.stats();
        println!(
            "ts {ts:.5}: bound {t:.4} s, MPC holds {hold:.4} s, QPs {:?} (solved, failed), {:.1} µs per sample; \
             QP {:?} (variables, rows), dense {} ({:.1} iterations each, at most {}), clarabel fallbacks {}",
            mpc.solve_counts(),
            1e6 * dt / reference.len() as f64,
            mpc.qp_size(),
            stats.dense,
            stats.dense_iterations as f64 / stats.dense.max(1) as f64,
            stats.dense_iterations_max,
            stats.fallbacks,
        );
    }
    Ok(())
}
