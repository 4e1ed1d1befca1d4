//! A state-space realisation of a slow discrete plant that stays conditioned at any sample
//! period: the delta operator `δ = (z − 1)/ts`, with scaled states.
//!
//! The controllable canonical form in `z` ([`ipmc_plant::StateSpace::from_tf`]) of a plant
//! whose poles sit within `ts/τ` of `z = 1` has states that are delayed copies of one another,
//! each about `τ/ts` times larger than the output they differ into: at 1 ms the relaxing
//! strip's output is the difference of two states ~5 000 times its size, at 0.1 ms ~50 000
//! times. Any solver working to a relative tolerance on those states loses the output. In `δ`
//! the same plant has the continuous-time companion form's states (the output and its
//! integrals), whose sizes do not depend on `ts`.
//!
//! The coefficients come from the exact (double-double) Taylor shift of the transfer
//! function's polynomials to `w = z − 1` ([`ipmc_plant::poly::taylor_shift_to_one`]), each
//! rounded once, then divided by powers of `ts`: the information that tells the poles near
//! `z = 1` apart is in their leading digits, not below the rounding of `z`'s coefficients.
//! The update is `x[k+1] = x[k] + E x[k] + B u[k]` with `E = ts·A_δ` kept apart from the
//! identity. Each state is then scaled by the largest value it takes in a unit step response
//! over the horizon, so all are of order one.

use ipmc_plant::TransferFunction;
use ipmc_plant::poly::taylor_shift_to_one;

use crate::{Error, Result};

/// `x[k+1] = x[k] + E x[k] + B u[k]`, `y[k] = C x[k]` (the plant's output unit, mm for a strip), scaled states.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct DeltaRealization {
    /// Order n.
    pub n: usize,
    /// `E = A − I`, row-major n×n.
    pub e: Vec<f64>,
    /// `B`.
    pub b: Vec<f64>,
    /// `C`.
    pub c: Vec<f64>,
}

impl DeltaRealization {
    /// The delta-operator controllable canonical form of the strictly proper `tf`, its states
    /// scaled by their peaks in a unit step response of `scale_samples` samples.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `plant` if it has order 0 or a direct feedthrough,
    /// or if a coefficient is not finite after the shift (an order too high for the sample
    /// period's powers).
    pub fn from_tf(tf: &TransferFunction, scale_samples: usize) -> Result<Self> {
        let n = tf.order();
        let den = tf.den();
        let num = tf.num_padded();
        if n == 0 || num[0] != 0.0 {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "plant",
                value: num[0],
                expected: "a strictly proper plant of order ≥ 1",
            }));
        }
        let ts = tf.ts_s();
        let dt = taylor_shift_to_one(den);
        let nt = taylor_shift_to_one(&num);
        let lead = dt[0];
        let mut e = vec![0.0; n * n];
        let mut b = vec![0.0; n];
        let mut c = vec![0.0; n];
        let mut ts_pow = 1.0;
        for i in 1..=n {
            ts_pow *= ts;
            // δ-coefficients a_i = d̃_i/ts^i, c_i = ñ_i/ts^i (monic in δ); E = ts·A_δ.
            e[i - 1] = -ts * (dt[i] / lead / ts_pow);
            c[i - 1] = nt[i] / lead / ts_pow;
        }
        for i in 1..n {
            e[i * n + i - 1] = ts;
        }
        b[0] = ts;
        let mut r = Self { n, e, b, c };
        if r.e.iter().chain(&r.c).any(|v| !v.is_finite()) {
            return Err(Error::InvalidParameter(ipmc_plant::InvalidParameter {
                name: "plant",
                value: f64::NAN,
                expected: "a plant whose delta-operator coefficients are finite",
            }));
        }
        r.scale(scale_samples.clamp(1, 1 << 22));
        Ok(r)
    }

    /// Scales each state by its peak |x_i| in a unit step response of `samples` samples.
    fn scale(&mut self, samples: usize) {
        let n = self.n;
        let mut x = vec![0.0; n];
        let mut tmp = vec![0.0; n];
        let mut peak = vec![0.0f64; n];
        for _ in 0..samples {
            self.step(&mut x, &mut tmp, 1.0);
            for (p, v) in peak.iter_mut().zip(&x) {
                *p = p.max(v.abs());
            }
        }
        let s: Vec<f64> = peak
            .iter()
            .map(|&p| if p.is_finite() && p > 0.0 { p } else { 1.0 })
            .collect();
        for i in 0..n {
            for j in 0..n {
                self.e[i * n + j] *= s[j] / s[i];
            }
            self.b[i] /= s[i];
            self.c[i] *= s[i];
        }
    }

    /// The same plant seen every `m` samples with its input held over each block of `m`
    /// (exact for such inputs): `E_m = A^m − I` and `B_m = Σ_{i<m} A^i B`, accumulated with
    /// the identity kept apart (`(I + E)(I + F) = I + E + F + EF`).
    pub fn blocked(&self, m: usize) -> Self {
        let n = self.n;
        let mul = |a: &[f64], b: &[f64]| -> Vec<f64> {
            let mut out = vec![0.0; n * n];
            for i in 0..n {
                for k in 0..n {
                    let aik = a[i * n + k];
                    for j in 0..n {
                        out[i * n + j] += aik * b[k * n + j];
                    }
                }
            }
            out
        };
        // e_k = A^k − I, s_k = Σ_{i<k} A^i B.
        let mut e_k = vec![0.0; n * n];
        let mut s_k = vec![0.0; n];
        for _ in 0..m {
            // s_{k+1} = B + A s_k = B + s_k + E s_k.
            let es: Vec<f64> = (0..n)
                .map(|i| (0..n).map(|j| self.e[i * n + j] * s_k[j]).sum::<f64>())
                .collect();
            for i in 0..n {
                s_k[i] += self.b[i] + es[i];
            }
            // A^{k+1} − I = E + e_k + E e_k.
            let ee = mul(&self.e, &e_k);
            for i in 0..n * n {
                e_k[i] += self.e[i] + ee[i];
            }
        }
        Self {
            n,
            e: e_k,
            b: s_k,
            c: self.c.clone(),
        }
    }

    /// One update of `x` (by `E x + B u`); `tmp` is scratch of length n.
    pub fn step(&self, x: &mut [f64], tmp: &mut [f64], u: f64) {
        let n = self.n;
        for ((t, row), b) in tmp.iter_mut().zip(self.e.chunks_exact(n)).zip(&self.b) {
            *t = row.iter().zip(x.iter()).map(|(a, v)| a * v).sum::<f64>() + b * u;
        }
        for (v, d) in x.iter_mut().zip(tmp.iter()) {
            *v += d;
        }
    }

    /// `C x`.
    pub fn output(&self, x: &[f64]) -> f64 {
        self.c.iter().zip(x).map(|(c, v)| c * v).sum()
    }

    /// The response `y[0..=u.len()]` to `u` from rest.
    #[cfg(test)]
    pub fn simulate(&self, u: &[f64]) -> Vec<f64> {
        let mut x = vec![0.0; self.n];
        let mut tmp = vec![0.0; self.n];
        let mut y = Vec::with_capacity(u.len() + 1);
        for &v in u {
            y.push(self.output(&x));
            self.step(&mut x, &mut tmp, v);
        }
        y.push(self.output(&x));
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipmc_plant::{DiscreteSystem, IpmcModel, model};

    /// The realisation is the same system as the transfer function's own simulator, at every
    /// sample period (to the simulators' rounding), and its states stay of order one. The
    /// order-2 strips agree to 1e-11 of the output even at 0.1 ms; the order-4 strip with a
    /// resonance to 1e-13 at 10 ms but only 3e-7 at 0.1 ms (four poles within 0.01 of z = 1:
    /// the transposed direct form's rounding is amplified by ~1/∏(1 − p)), so it is checked
    /// to 1 ms.
    #[test]
    fn matches_the_plant_simulator_at_every_sample_period() {
        let resonant = |ts: f64| {
            IpmcModel::builder()
                .resonance(20.0, 0.05)
                .build()
                .unwrap()
                .discretize(ts)
                .unwrap()
        };
        let mut cases = Vec::new();
        for ts in [5e-2, 1e-2, 1e-3, 1e-4] {
            cases.push((ts, IpmcModel::default().discretize(ts).unwrap(), 1e-10));
            cases.push((ts, model::paper_model(ts).unwrap(), 1e-10));
        }
        for ts in [5e-2, 1e-2, 1e-3] {
            cases.push((ts, resonant(ts), 1e-9));
        }
        for (ts, tf, tol) in cases {
            {
                let k = (3.0 / ts) as usize;
                let r = DeltaRealization::from_tf(&tf, k).unwrap();
                let u: Vec<f64> = (0..k).map(|i| (i as f64 * ts * 2.0).sin() * 3.0).collect();
                let y = r.simulate(&u);
                let mut sim = tf.simulator();
                let mut worst = 0.0f64;
                let mut scale = 0.0f64;
                for (i, &v) in u.iter().enumerate() {
                    let yf = sim.output();
                    worst = worst.max((yf - y[i]).abs());
                    scale = scale.max(yf.abs());
                    sim.step(v);
                }
                assert!(worst <= tol * scale, "ts {ts}: {worst} vs {scale}");
                let mut x = vec![0.0; r.n];
                let mut tmp = vec![0.0; r.n];
                for _ in 0..k {
                    r.step(&mut x, &mut tmp, 1.0);
                    assert!(x.iter().all(|v| v.abs() <= 1.0 + 1e-12), "{x:?}");
                }
            }
        }
    }

    #[test]
    fn improper_or_static_plants_are_refused() {
        let tf = TransferFunction::new(vec![1.0, 0.5], vec![1.0, -0.5], 0.01).unwrap();
        assert!(DeltaRealization::from_tf(&tf, 10).is_err());
    }
}
