//! Order selection: fit every order in a range, score each on validation data and by
//! information criteria ([`select_order`], [`OrderScore`]).

use crate::dataset::Dataset;
use crate::metrics;
use crate::model::ModelOrders;
use crate::oe::{OeOptions, output_error};
use crate::{Error, Result};

/// The score of one candidate order.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct OrderScore {
    /// The order (`nb = nf = order`, delay 1).
    pub order: usize,
    /// Fit in percent on the estimation data.
    pub estimation_fit_percent: f64,
    /// Fit in percent on the validation data (simulation from rest).
    pub validation_fit_percent: f64,
    /// Akaike's criterion `N ln(MSE) + 2p` on the estimation data (lower is better).
    pub aic: f64,
    /// The Bayesian criterion `N ln(MSE) + p ln N` on the estimation data (lower is better).
    pub bic: f64,
}

/// Fits orders `min_order..=max_order` by [`output_error`] on `estimation` and scores each;
/// returns the scores in order and the index of the best by validation fit.
///
/// Validation fit is the primary criterion (it is what a lab will use the model for); AIC and
/// BIC are reported because they need no second experiment. Orders whose fit fails (e.g. an
/// input not exciting enough for that order) are skipped; if all fail, the first error is
/// returned.
///
/// # Errors
/// [`Error::InvalidOrder`] for an empty or invalid range; the first fit's error if none fits.
pub fn select_order(
    estimation: &Dataset,
    validation: &Dataset,
    min_order: usize,
    max_order: usize,
    options: &OeOptions,
) -> Result<(Vec<OrderScore>, usize)> {
    if min_order == 0 || min_order > max_order {
        return Err(Error::InvalidOrder {
            name: "min_order",
            value: min_order,
            reason: "expected 1 <= min_order <= max_order",
        });
    }
    let mut scores = Vec::new();
    let mut first_error = None;
    for order in min_order..=max_order {
        let spec = ModelOrders::new(order)?;
        match output_error(estimation, &spec, options) {
            Ok(fit) => {
                let yhat = fit.tf.forced_response(validation.u())?;
                let validation_fit_percent = metrics::fit_percent(validation.y(), &yhat)?;
                let n = estimation.len() as f64;
                let p = spec.parameters() as f64;
                let log_mse = fit.mse.max(f64::MIN_POSITIVE).ln();
                scores.push(OrderScore {
                    order,
                    estimation_fit_percent: fit.fit_percent,
                    validation_fit_percent,
                    aic: n * log_mse + 2.0 * p,
                    bic: n * log_mse + p * n.ln(),
                });
            }
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    let best = scores
        .iter()
        .enumerate()
        .max_by(|a, b| {
            a.1.validation_fit_percent
                .total_cmp(&b.1.validation_fit_percent)
        })
        .map(|(i, _)| i);
    match (best, first_error) {
        (Some(i), _) => Ok((scores, i)),
        (None, Some(e)) => Err(e),
        (None, None) => Err(Error::InvalidOrder {
            name: "max_order",
            value: max_order,
            reason: "no order was fitted",
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipmc_plant::TransferFunction;

    #[test]
    fn picks_the_true_order_of_a_second_order_system() {
        let truth = TransferFunction::new(vec![0.5, 0.3], vec![1.0, -1.5, 0.7], 1.0).unwrap();
        let mut noise = ipmc_plant::sensors::GaussianNoise::new(0.05, 7).unwrap();
        let make = |seed: u64| {
            let mut state = seed;
            let u: Vec<f64> = (0..600)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    if state & 1 == 0 { -1.0 } else { 1.0 }
                })
                .collect();
            let y = truth.forced_response(&u).unwrap();
            (u, y)
        };
        let (u, y) = make(11);
        let y: Vec<f64> = y.iter().map(|v| v + noise.sample()).collect();
        let est = Dataset::new(u, y, 1.0).unwrap();
        let (u, y) = make(99);
        let val = Dataset::new(u, y, 1.0).unwrap();
        let (scores, best) = select_order(&est, &val, 1, 3, &OeOptions::default()).unwrap();
        assert_eq!(scores.len(), 3);
        assert!(scores[best].order >= 2);
        // Order 1 is clearly worse than the true order 2.
        assert!(scores[0].validation_fit_percent < scores[1].validation_fit_percent - 5.0);
        // BIC prefers the true order over the over-parametrised one.
        assert!(scores[1].bic < scores[2].bic);
        assert!(matches!(
            select_order(&est, &val, 3, 2, &OeOptions::default()),
            Err(Error::InvalidOrder { .. })
        ));
    }
}
