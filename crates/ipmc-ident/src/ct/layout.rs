//! The search's and the physical coordinates of a continuous-time fit, and the maps between
//! them and the model.

use super::model::{CtModel, Section};
use super::propagate::Params;
use crate::fit::Delay;

/// The layout of the search and physical coordinates.
#[derive(Debug, Clone)]
pub(super) struct Layout {
    /// Per section: its order (1 or 2).
    pub(super) orders: Vec<usize>,
    pub(super) n_zeros: usize,
    pub(super) delay: Delay,
    pub(super) offset: bool,
    pub(super) drift: bool,
}

impl Layout {
    pub(super) fn len(&self) -> usize {
        1 + self.orders.iter().sum::<usize>()
            + self.n_zeros
            + usize::from(self.delay == Delay::Fit)
            + usize::from(self.offset)
            + usize::from(self.drift)
    }

    /// Names of the physical coordinates, for errors.
    pub(super) fn names(&self) -> Vec<String> {
        let mut v = vec!["K".to_string()];
        for (i, &o) in self.orders.iter().enumerate() {
            if o == 1 {
                v.push(format!("tau_s[{i}]"));
            } else {
                v.push(format!("wn_rad_s[{i}]"));
                v.push(format!("zeta[{i}]"));
            }
        }
        for i in 0..self.n_zeros {
            v.push(format!("zero_tau_s[{i}]"));
        }
        if self.delay == Delay::Fit {
            v.push("delay_s".into());
        }
        if self.offset {
            v.push("offset".into());
        }
        if self.drift {
            v.push("drift_per_s".into());
        }
        v
    }

    /// Physical coordinates: K, τ or (ωn, ζ), τz, delay, offset, drift.
    pub(super) fn to_phys(&self, p: &Params) -> Vec<f64> {
        let mut v = vec![p.model.gain];
        for s in &p.model.sections {
            match *s {
                Section::Real { tau_s } => v.push(tau_s),
                Section::Pair { wn_rad_s, zeta } => {
                    v.push(wn_rad_s);
                    v.push(zeta);
                }
            }
        }
        v.extend_from_slice(&p.model.zeros_tau_s);
        if self.delay == Delay::Fit {
            v.push(p.model.delay_s);
        }
        if self.offset {
            v.push(p.offset);
        }
        if self.drift {
            v.push(p.drift);
        }
        v
    }

    /// Which physical coordinates are searched in logarithms.
    pub(super) fn is_log(&self) -> Vec<bool> {
        let mut v = vec![false];
        for &o in &self.orders {
            v.extend(std::iter::repeat_n(true, o));
        }
        v.resize(self.len(), false);
        v
    }

    pub(super) fn to_theta(&self, p: &Params) -> Vec<f64> {
        self.to_phys(p)
            .into_iter()
            .zip(self.is_log())
            .map(|(x, l)| if l { x.ln() } else { x })
            .collect()
    }

    pub(super) fn params_of_phys(&self, v: &[f64], fixed_delay_s: f64) -> Params {
        let mut it = v.iter().copied();
        let mut next = || it.next().unwrap_or(0.0);
        let gain = next();
        let sections = self
            .orders
            .iter()
            .map(|&o| {
                if o == 1 {
                    Section::Real { tau_s: next() }
                } else {
                    let w = next();
                    Section::Pair {
                        wn_rad_s: w,
                        zeta: next(),
                    }
                }
            })
            .collect();
        let zeros_tau_s = (0..self.n_zeros).map(|_| next()).collect();
        let delay_s = if self.delay == Delay::Fit {
            next().max(0.0)
        } else {
            fixed_delay_s
        };
        let offset = if self.offset { next() } else { 0.0 };
        let drift = if self.drift { next() } else { 0.0 };
        Params {
            model: CtModel {
                gain,
                sections,
                zeros_tau_s,
                delay_s,
            },
            offset,
            drift,
        }
    }

    pub(super) fn params_of_theta(&self, th: &[f64], fixed_delay_s: f64) -> Params {
        let v: Vec<f64> = th
            .iter()
            .zip(self.is_log())
            .map(|(&x, l)| if l { x.exp() } else { x })
            .collect();
        self.params_of_phys(&v, fixed_delay_s)
    }
}
