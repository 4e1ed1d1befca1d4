//! The hold-time bound of the relaxing strip across sample periods, with its evidence and
//! timing: `cargo run --release -p ipmc-control --example hold_bound_ts -- [r_mm] [band_%] [ts…]`.

use ipmc_control::bound::{HoldProblem, hold_bound};
use ipmc_control::metrics::Band;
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
        vec![0.05, 0.02, 0.01, 0.005, 0.002, 0.001]
    };
    for ts in ts_list {
        let plant = IpmcModel::default().discretize(ts)?;
        let p = HoldProblem::builder(plant, r)
            .band(Band::percent(band)?)
            .build()?;
        let t0 = std::time::Instant::now();
        let b = hold_bound(&p)?;
        let dt = t0.elapsed().as_secs_f64();
        println!(
            "ts {ts:>7}: K* {:>7} bound {:>9?} s  peak {:.6} V  excursion {:.3e} mm (tol {:.1e})  cert {:?} V  {} LPs  {:.3} s",
            b.samples,
            b.bound_s,
            b.witness_peak_v,
            b.witness_excursion_mm,
            b.witness_tolerance_mm,
            b.certificate.as_ref().map(|c| c.peak_lower_bound_v),
            b.solves,
            dt
        );
    }
    Ok(())
}
