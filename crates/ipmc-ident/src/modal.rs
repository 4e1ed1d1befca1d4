//! Modal reduction for a frequency band: keep the modes of lowest natural frequency, drop the
//! rest, and adjust the kept residues so the DC gain is unchanged ([`modal_reduction`]).
//!
//! This is the paper's reduction read literally — "comparison of poles with zeros,
//! approximations of equal values, and adjustment of residual terms", aimed at "the frequency
//! range of interest … below 1 Hz" so as "to operate independently of frequency resonance".
//! Balanced truncation keeps the modes with the largest Hankel singular values instead, and on
//! an IPMC those include the lightly damped bending resonance: it is the better reduction for
//! the whole band, the worse one below 1 Hz (see `examples/identify_ipmc.rs`).

use ipmc_plant::{Complex64, TransferFunction, poly};

use crate::reduce::{Reduction, ReductionMethod, hankel_singular_values};
use crate::{Error, Result};

/// Two poles closer than this (relative) count as repeated: their residues are undefined, and
/// near it they are ill-conditioned. A double root comes out of a root finder split by about
/// √ε ≈ 1.5e-8, well inside this.
const REPEATED_POLE_TOLERANCE: f64 = 1e-6;

/// Keeps the `order` poles of lowest natural frequency `|ln p| / ts` (a complex pair counts
/// as two and is kept or dropped whole), with their partial-fraction residues, then scales the
/// result so its DC gain equals the full model's (when the full model has one). The reduced
/// model is strictly proper.
///
/// # Errors
/// [`Error::InvalidOrder`] for 0 or ≥ the model's order, or when `order` would split a
/// complex pair; [`Error::Unreducible`] for repeated poles (residues undefined) or a pole at
/// the origin (no natural frequency).
pub fn modal_reduction(tf: &TransferFunction, order: usize) -> Result<Reduction> {
    let n = tf.order();
    if order == 0 || order >= n {
        return Err(Error::InvalidOrder {
            name: "reduced order",
            value: order,
            reason: "expected 1 <= order < the model's order",
        });
    }
    let poles = tf.poles()?;
    for (i, p) in poles.iter().enumerate() {
        if p.norm() == 0.0 {
            return Err(Error::Unreducible {
                reason: "a pole at z = 0 has no natural frequency".into(),
            });
        }
        if poles[i + 1..]
            .iter()
            .any(|q| (p - q).norm() <= REPEATED_POLE_TOLERANCE * p.norm().max(1.0))
        {
            return Err(Error::Unreducible {
                reason: format!("repeated pole {p}: modal residues are undefined"),
            });
        }
    }
    // Modes: a real pole, or the upper member of a complex pair (size 2).
    let mut modes: Vec<(f64, Vec<Complex64>)> = poles
        .iter()
        .filter(|p| p.im >= 0.0)
        .map(|&p| {
            let members = if p.im > 0.0 {
                vec![p, p.conj()]
            } else {
                vec![p]
            };
            (p.ln().norm() / tf.ts_s(), members)
        })
        .collect();
    modes.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut kept = Vec::with_capacity(order);
    for (_, members) in &modes {
        if kept.len() + members.len() <= order {
            kept.extend_from_slice(members);
        }
        if kept.len() == order {
            break;
        }
    }
    if kept.len() != order {
        return Err(Error::InvalidOrder {
            name: "reduced order",
            value: order,
            reason: "it would split a complex pole pair",
        });
    }
    // Residues r_i = num(p_i) / den'(p_i) of the kept poles.
    let den = tf.den();
    let dden: Vec<f64> = den[..den.len() - 1]
        .iter()
        .enumerate()
        .map(|(i, c)| c * (den.len() - 1 - i) as f64)
        .collect();
    let mut num = vec![Complex64::new(0.0, 0.0); order];
    for (i, &p) in kept.iter().enumerate() {
        let r = poly::eval_complex(tf.num(), p) / poly::eval_complex(&dden, p);
        // r_i Π_{j≠i} (z − p_j), accumulated in complex arithmetic.
        let others: Vec<Complex64> = kept
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != i)
            .map(|(_, &q)| q)
            .collect();
        let mut term = vec![r];
        for q in others {
            let mut next = vec![Complex64::new(0.0, 0.0); term.len() + 1];
            for (k, &c) in term.iter().enumerate() {
                next[k] += c;
                next[k + 1] -= c * q;
            }
            term = next;
        }
        let offset = order - term.len();
        for (k, c) in term.into_iter().enumerate() {
            num[offset + k] += c;
        }
    }
    let mut num: Vec<f64> = num.into_iter().map(|c| c.re).collect();
    let den_r = poly::from_roots(&kept);
    let reduced = TransferFunction::new(num.clone(), den_r.clone(), tf.ts_s())?;
    if let (Some(full), Some(part)) = (tf.dc_gain(), reduced.dc_gain())
        && part != 0.0
    {
        let k = full / part;
        num.iter_mut().for_each(|c| *c *= k);
    }
    let model = TransferFunction::new(num, den_r, tf.ts_s())?;
    // Hankel singular values are reported when the full model is stable (else empty).
    let hankel_singular_values = hankel_singular_values(tf).unwrap_or_default();
    Ok(Reduction {
        model,
        hankel_singular_values,
        // No a-priori bound for modal truncation.
        error_bound: f64::NAN,
        method: ReductionMethod::Modal,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use ipmc_plant::IpmcModel;

    #[test]
    fn drops_the_resonance_and_keeps_the_slow_strip() {
        let with = IpmcModel::builder()
            .gain(9.0)
            .beta(1.0 / 3.0)
            .tau_r_s(4.0)
            .resonance(8.0, 0.15)
            .build()
            .unwrap()
            .discretize(1e-3)
            .unwrap();
        let without = IpmcModel::builder()
            .gain(9.0)
            .beta(1.0 / 3.0)
            .tau_r_s(4.0)
            .build()
            .unwrap()
            .discretize(1e-3)
            .unwrap();
        let r = modal_reduction(&with, 2).unwrap();
        assert_relative_eq!(
            r.model.dc_gain().unwrap(),
            with.dc_gain().unwrap(),
            max_relative = 1e-9
        );
        // Below 1 Hz the reduced model is the strip without its resonance, to a few percent.
        for f in [0.01, 0.1, 0.5, 1.0] {
            let a = r.model.freq_response_at(f).unwrap();
            let b = without.freq_response_at(f).unwrap();
            assert!((a - b).norm() <= 0.05 * b.norm(), "{f} Hz: {a} vs {b}");
        }
        assert!(r.model.is_strictly_proper());
    }

    #[test]
    fn rejects_bad_orders() {
        let h = TransferFunction::new(vec![1.0], vec![1.0, -1.0, 0.5], 1.0).unwrap();
        assert!(matches!(
            modal_reduction(&h, 0),
            Err(Error::InvalidOrder { .. })
        ));
        assert!(matches!(
            modal_reduction(&h, 2),
            Err(Error::InvalidOrder { .. })
        ));
        // A complex pair cannot be split to order 1.
        assert!(matches!(
            modal_reduction(&h, 1),
            Err(Error::InvalidOrder { .. })
        ));
        let repeated = TransferFunction::new(vec![1.0], vec![1.0, -1.0, 0.25], 1.0).unwrap();
        let with_third = repeated
            .series(&TransferFunction::new(vec![1.0], vec![1.0, -0.1], 1.0).unwrap())
            .unwrap();
        assert!(matches!(
            modal_reduction(&with_third, 1),
            Err(Error::Unreducible { .. })
        ));
    }
}
