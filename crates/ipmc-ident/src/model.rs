//! The identified model structure: [`ModelOrders`] (orders and delay) and [`PolyModel`]
//! (`y = B(q⁻¹)/F(q⁻¹) u`).

use ipmc_plant::TransferFunction;

use crate::{Error, Result};

/// The highest order accepted: beyond it the z-polynomial coefficients of a slow plant cannot
/// be represented in double precision (and no IPMC model needs it).
pub const MAX_ORDER: usize = 20;

/// Orders and delay of `y[n] = B(q⁻¹)/F(q⁻¹) u[n]` with
/// `B = b₁ q^{-nk} + … + b_nb q^{-(nk+nb−1)}`, `F = 1 + f₁ q⁻¹ + … + f_nf q^{-nf}`
/// (the convention of the shared reference files, MATLAB's `oe` and SIPPY).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct ModelOrders {
    nb: usize,
    nf: usize,
    nk: usize,
}

impl ModelOrders {
    /// `nb = nf = order`, delay `nk = 1` (a strictly proper plant, as the IPMC).
    ///
    /// # Errors
    /// [`Error::InvalidOrder`] for 0 or above [`MAX_ORDER`].
    pub fn new(order: usize) -> Result<Self> {
        if order == 0 || order > MAX_ORDER {
            return Err(Error::InvalidOrder {
                name: "order",
                value: order,
                reason: "expected 1 ..= 20 (MAX_ORDER)",
            });
        }
        Self::with_orders(order, order, 1)
    }

    /// Explicit orders: `nb ≥ 1` numerator coefficients, `nf ≥ 1` poles, delay `nk ≥ 1` samples.
    ///
    /// # Errors
    /// [`Error::InvalidOrder`] naming the first bad value.
    pub fn with_orders(nb: usize, nf: usize, nk: usize) -> Result<Self> {
        let check = |name, value: usize, max: usize| {
            if value == 0 || value > max {
                Err(Error::InvalidOrder {
                    name,
                    value,
                    reason: "expected 1 ..= 20 (MAX_ORDER) coefficients or samples",
                })
            } else {
                Ok(())
            }
        };
        check("nf", nf, MAX_ORDER)?;
        check("nb", nb, MAX_ORDER)?;
        check("delay", nk, MAX_ORDER)?;
        Ok(Self { nb, nf, nk })
    }

    /// Numerator coefficients.
    pub fn nb(&self) -> usize {
        self.nb
    }
    /// Denominator order (number of poles).
    pub fn nf(&self) -> usize {
        self.nf
    }
    /// Input delay in samples.
    pub fn nk(&self) -> usize {
        self.nk
    }
    /// The number of parameters, `nb + nf`.
    pub fn parameters(&self) -> usize {
        self.nb + self.nf
    }
    /// The longest lag in the model: samples lost at the start of a regression.
    pub fn max_lag(&self) -> usize {
        self.nf.max(self.nk + self.nb - 1)
    }
}

/// An identified model `B(q⁻¹)/F(q⁻¹)` in the [`ModelOrders`] convention.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct PolyModel {
    /// The structure.
    pub spec: ModelOrders,
    /// `b₁ … b_nb`.
    pub b: Vec<f64>,
    /// `f₁ … f_nf` (the leading 1 omitted).
    pub f: Vec<f64>,
}

impl PolyModel {
    /// The model as a discrete transfer function in descending powers of `z`, sampled every
    /// `ts_s` seconds.
    ///
    /// # Errors
    /// As [`TransferFunction::new`] (a non-finite coefficient, `ts_s ≤ 0`).
    pub fn to_tf(&self, ts_s: f64) -> Result<TransferFunction> {
        let n = self.spec.max_lag();
        let mut num = vec![0.0; n + 1];
        for (k, &bk) in self.b.iter().enumerate() {
            num[self.spec.nk + k] = bk;
        }
        let mut den = vec![0.0; n + 1];
        den[0] = 1.0;
        den[1..=self.spec.nf].copy_from_slice(&self.f);
        Ok(TransferFunction::new(num, den, ts_s)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orders_are_checked() {
        assert!(matches!(
            ModelOrders::new(0),
            Err(Error::InvalidOrder {
                name: "order",
                value: 0,
                ..
            })
        ));
        assert!(matches!(
            ModelOrders::with_orders(2, 0, 1),
            Err(Error::InvalidOrder { name: "nf", .. })
        ));
        assert!(ModelOrders::new(21).is_err());
        assert!(ModelOrders::with_orders(2, 2, 0).is_err());
        assert_eq!(ModelOrders::with_orders(2, 3, 2).unwrap().max_lag(), 3);
    }

    #[test]
    fn converts_to_a_transfer_function() {
        let m = PolyModel {
            spec: ModelOrders::with_orders(2, 2, 1).unwrap(),
            b: vec![0.5, 0.3],
            f: vec![-1.5, 0.7],
        };
        let h = m.to_tf(1.0).unwrap();
        assert_eq!(h.num(), &[0.5, 0.3]);
        assert_eq!(h.den(), &[1.0, -1.5, 0.7]);
        let delayed = PolyModel {
            spec: ModelOrders::with_orders(1, 1, 3).unwrap(),
            b: vec![2.0],
            f: vec![-0.5],
        };
        let h = delayed.to_tf(1.0).unwrap();
        assert_eq!(h.relative_degree(), 3);
    }
}
