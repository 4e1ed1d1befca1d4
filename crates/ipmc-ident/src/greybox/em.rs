//! A fit to readings rounded to pixels: maximum likelihood by EM on the unrounded values.

use super::coords::to_theta;
use super::options::GreyBoxOptions;
use super::simulate::Params;
use super::start::levenberg_marquardt;
use crate::Result;
use crate::censored;
use crate::dataset::Recording;
use crate::fit::FitOptions;
use crate::search::Search;

/// The most EM iterations of a fit to pixels.
const MAX_EM_ITERATIONS: usize = 200;

/// Levenberg–Marquardt iterations per EM iteration: a partial M-step (generalised EM) that
/// still increases the likelihood, at a fraction of a full search's cost.
const EM_INNER_ITERATIONS: usize = 3;

/// Maximum likelihood of readings rounded to `q` by EM: the unrounded values' conditional
/// means given the model and the noise σ (see [`crate::censored`]) are fitted by least squares
/// (warm-started), σ² is updated from their conditional second moments, until both settle.
/// The search at the end, the noise σ, and the Levenberg–Marquardt iterations it took.
pub(super) fn dequantised(
    rec: &Recording,
    o: &GreyBoxOptions,
    q: f64,
    mut lm: Search<Params>,
) -> Result<(Search<Params>, f64, usize)> {
    let n = rec.len() as f64;
    // The readings' scatter less the rounding's own q²/12, at least a tenth of a pixel.
    let mut sigma2 = (lm.cost / n - q * q / 12.0).max(0.01 * q * q);
    // The unrounded values' conditional means, rewritten in place each iteration.
    let mut star = rec.clone();
    let mut variance = vec![0.0; rec.len()];
    let mut iterations = 0;
    let inner = GreyBoxOptions {
        fit: FitOptions {
            max_iterations: EM_INNER_ITERATIONS,
            ..o.fit
        },
        ..*o
    };
    for _ in 0..MAX_EM_ITERATIONS {
        let sigma = sigma2.sqrt();
        for (k, (&y, &m)) in rec.y().iter().zip(&lm.simulated).enumerate() {
            let (mean, var) = censored::moments(y, q, m, sigma);
            star.y_mut()[k] = m + mean;
            variance[k] = var;
        }
        star.check_y()?;
        let next = levenberg_marquardt(&star, &inner, lm.params)?;
        iterations += next.iterations;
        let next_sigma2 = star
            .y()
            .iter()
            .zip(&next.simulated)
            .zip(&variance)
            .map(|((z, m), v)| (z - m).powi(2) + v)
            .sum::<f64>()
            / n;
        // Settled: σ² and every search coordinate still within a part in 10⁸.
        let moved = to_theta(&lm.params, o)
            .iter()
            .zip(to_theta(&next.params, o))
            .map(|(a, b)| (a - b).abs() / a.abs().max(1e-3))
            .fold(0.0, f64::max);
        let settled = (next_sigma2 / sigma2 - 1.0).abs() < 1e-8 && moved < 1e-8;
        lm = next;
        sigma2 = next_sigma2.max(1e-6 * q * q);
        if settled {
            break;
        }
    }
    Ok((lm, sigma2.sqrt(), iterations))
}
