//! Per-sample simulation: the [`DiscreteSystem`] trait.

/// A discrete-time single-input single-output system simulated one sample at a time.
///
/// # Contract
/// `step(u[n])` returns `y[n]` and advances the internal state from `x[n]` to `x[n+1]`.
/// For a *strictly proper* system (every IPMC plant in this crate) `y[n]` depends on
/// `u[0..n-1]` only, so [`DiscreteSystem::output`] gives `y[n]` before `u[n]` is known: a
/// feedback loop measures `y = sys.output()`, computes `u`, then calls `sys.step(u)`.
/// Implementations do no allocation in `step`.
pub trait DiscreteSystem {
    /// Applies `u` (the input at the current sample `n`), returns `y[n]` and advances one sample.
    fn step(&mut self, u: f64) -> f64;

    /// The part of `y[n]` that does not depend on `u[n]` (`C x[n]` in state-space terms).
    /// For a strictly proper system this is `y[n]` itself.
    fn output(&self) -> f64;

    /// Returns the state to zero (the system at rest).
    fn reset(&mut self);

    /// Runs `step` over `u`, writing `y[n]` for each `u[n]` into `y` (the shorter length wins).
    fn simulate_into(&mut self, u: &[f64], y: &mut [f64]) {
        for (yn, &un) in y.iter_mut().zip(u) {
            *yn = self.step(un);
        }
    }
}

/// A transfer function simulated in transposed direct form II: O(order) per sample, no
/// allocation after construction. Build it with [`crate::TransferFunction::simulator`].
///
/// `y[n] = b[0] u[n] + s[0]`, then each state `s[i] = s[i+1] + b[i+1] u[n] − a[i+1] y[n]`, in
/// scipy's `lfilter` order of operations (without FMA the two agree bit for bit; see
/// [`FixedFilter`] for the FMA build). Orders 1 to 4 run on
/// fixed-size, unrolled kernels; a strictly proper system skips the `b[0] u[n]` term, which
/// leaves one multiply and one add between consecutive outputs — the shortest dependency chain
/// a recursive filter can have.
///
/// Orders 1–4 share one zero-padded order-4 kernel, so [`DiscreteSystem::step`] has no
/// per-order dispatch (≈ 2 ns per call in a loop, see `BENCHMARKS.md`);
/// [`DiscreteSystem::simulate_into`] picks the exact-order kernel once per call. Where the
/// order is known at compile time, [`FixedFilter`] is a little faster still at order ≤ 3.
#[derive(Debug, Clone, PartialEq)]
pub struct Filter {
    kernel: Kernel,
    order: usize,
}

#[derive(Debug, Clone, PartialEq)]
enum Kernel {
    Static(f64),
    /// Orders 1–4, zero-padded to 4: the padding states stay exactly zero, so the outputs
    /// are those of the exact-order recursion, and `step` needs no per-order dispatch.
    Small(FixedFilter<4>),
    General(General),
}

/// A transfer function of order exactly `N` in transposed direct form II, as a concrete type.
///
/// [`Filter`] runs orders below 4 on a zero-padded order-4 kernel in `step`; `FixedFilter<N>`
/// does exactly `N` updates per sample and has no dispatch at all: in a caller's loop (e.g. a
/// closed-loop simulation generic over [`DiscreteSystem`]) the compiler keeps its states in
/// registers. Build it with [`crate::TransferFunction::fixed_simulator`].
///
/// When compiled with the `fma` target feature (e.g. `RUSTFLAGS="-C target-cpu=native"` on a
/// CPU that has it) each update is a fused multiply-add: one rounding instead of two, and the
/// shortest latency between outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct FixedFilter<const N: usize> {
    b0: f64,
    b: [f64; N],
    a: [f64; N],
    s: [f64; N],
}

impl<const N: usize> FixedFilter<N> {
    pub(crate) fn new(b: &[f64], a: &[f64]) -> Self {
        let mut k = Self {
            b0: b[0],
            b: [0.0; N],
            a: [0.0; N],
            s: [0.0; N],
        };
        k.b.copy_from_slice(&b[1..]);
        k.a.copy_from_slice(&a[1..]);
        k
    }

    /// One sample; `FEEDTHROUGH` is false for a strictly proper system (`b0 = 0`).
    #[inline(always)]
    fn step<const FEEDTHROUGH: bool>(&mut self, u: f64) -> f64 {
        let y = if FEEDTHROUGH {
            self.s[0] + self.b0 * u
        } else {
            self.s[0]
        };
        for i in 0..N - 1 {
            self.s[i] = update(self.s[i + 1], u, self.b[i], y, self.a[i]);
        }
        self.s[N - 1] = update(0.0, u, self.b[N - 1], y, self.a[N - 1]);
        y
    }

    #[inline(always)]
    fn step_any(&mut self, u: f64) -> f64 {
        if self.b0 == 0.0 {
            self.step::<false>(u)
        } else {
            self.step::<true>(u)
        }
    }

    fn run(&mut self, u: &[f64], y: &mut [f64]) {
        // Work on a local copy so the states stay in registers; decide feedthrough once.
        let mut k = self.clone();
        if k.b0 == 0.0 {
            for (yn, &un) in y.iter_mut().zip(u) {
                *yn = k.step::<false>(un);
            }
        } else {
            for (yn, &un) in y.iter_mut().zip(u) {
                *yn = k.step::<true>(un);
            }
        }
        self.s = k.s;
    }
}

/// `s + u·b − y·a`: scipy's order of operations, or two fused multiply-adds where the
/// target has FMA (chosen at compile time; no run-time dispatch, no `unsafe`).
#[inline(always)]
fn update(s: f64, u: f64, b: f64, y: f64, a: f64) -> f64 {
    #[cfg(target_feature = "fma")]
    {
        (-y).mul_add(a, u.mul_add(b, s))
    }
    #[cfg(not(target_feature = "fma"))]
    {
        s + u * b - y * a
    }
}

impl<const N: usize> DiscreteSystem for FixedFilter<N> {
    #[inline(always)]
    fn step(&mut self, u: f64) -> f64 {
        self.step_any(u)
    }

    #[inline(always)]
    fn output(&self) -> f64 {
        self.s[0]
    }

    fn reset(&mut self) {
        self.s.fill(0.0);
    }

    fn simulate_into(&mut self, u: &[f64], y: &mut [f64]) {
        self.run(u, y);
    }
}

/// Runs the first `M` coefficients and states of a zero-padded order-4 kernel as an
/// order-`M` kernel, then writes the states back.
fn run_exact<const M: usize>(k: &mut FixedFilter<4>, u: &[f64], y: &mut [f64]) {
    let mut exact = FixedFilter::<M> {
        b0: k.b0,
        b: [0.0; M],
        a: [0.0; M],
        s: [0.0; M],
    };
    exact.b.copy_from_slice(&k.b[..M]);
    exact.a.copy_from_slice(&k.a[..M]);
    exact.s.copy_from_slice(&k.s[..M]);
    exact.run(u, y);
    k.s[..M].copy_from_slice(&exact.s);
}

/// Any order above 4.
#[derive(Debug, Clone, PartialEq)]
struct General {
    b0: f64,
    b: Vec<f64>,
    a: Vec<f64>,
    s: Vec<f64>,
}

impl General {
    #[inline]
    fn step(&mut self, u: f64) -> f64 {
        let n = self.a.len();
        let y = self.s[0] + self.b0 * u;
        for i in 0..n - 1 {
            self.s[i] = update(self.s[i + 1], u, self.b[i], y, self.a[i]);
        }
        self.s[n - 1] = update(0.0, u, self.b[n - 1], y, self.a[n - 1]);
        y
    }
}

impl Filter {
    /// `b` and `a` of equal length, `a[0] = 1` (the caller normalises).
    pub(crate) fn new(b: &[f64], a: &[f64]) -> Self {
        debug_assert_eq!(b.len(), a.len());
        let kernel = match a.len() - 1 {
            0 => Kernel::Static(b[0]),
            n @ 1..=4 => {
                let mut bp = [0.0; 5];
                let mut ap = [0.0; 5];
                bp[..=n].copy_from_slice(b);
                ap[..=n].copy_from_slice(a);
                Kernel::Small(FixedFilter::new(&bp, &ap))
            }
            n => Kernel::General(General {
                b0: b[0],
                b: b[1..].to_vec(),
                a: a[1..].to_vec(),
                s: vec![0.0; n],
            }),
        };
        Self {
            kernel,
            order: a.len() - 1,
        }
    }

    /// The order of the filter.
    pub fn order(&self) -> usize {
        self.order
    }
}

impl DiscreteSystem for Filter {
    #[inline]
    fn step(&mut self, u: f64) -> f64 {
        match &mut self.kernel {
            Kernel::Static(b0) => *b0 * u,
            Kernel::Small(k) => k.step_any(u),
            Kernel::General(g) => g.step(u),
        }
    }

    #[inline]
    fn output(&self) -> f64 {
        match &self.kernel {
            Kernel::Static(_) => 0.0,
            Kernel::Small(k) => k.s[0],
            Kernel::General(g) => g.s[0],
        }
    }

    fn reset(&mut self) {
        match &mut self.kernel {
            Kernel::Static(_) => {}
            Kernel::Small(k) => k.s.fill(0.0),
            Kernel::General(g) => g.s.fill(0.0),
        }
    }

    fn simulate_into(&mut self, u: &[f64], y: &mut [f64]) {
        match &mut self.kernel {
            Kernel::Static(b0) => {
                for (yn, &un) in y.iter_mut().zip(u) {
                    *yn = *b0 * un;
                }
            }
            // The exact-order kernel: same outputs as the padded one, less work per sample.
            Kernel::Small(k) => match self.order {
                1 => run_exact::<1>(k, u, y),
                2 => run_exact::<2>(k, u, y),
                3 => run_exact::<3>(k, u, y),
                _ => k.run(u, y),
            },
            Kernel::General(g) => {
                for (yn, &un) in y.iter_mut().zip(u) {
                    *yn = g.step(un);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// The textbook difference equation, as an independent check of every kernel.
    fn naive(b: &[f64], a: &[f64], u: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; u.len()];
        for n in 0..u.len() {
            let mut acc = 0.0;
            for (k, bk) in b.iter().enumerate() {
                if n >= k {
                    acc += bk * u[n - k];
                }
            }
            for (k, ak) in a.iter().enumerate().skip(1) {
                if n >= k {
                    acc -= ak * y[n - k];
                }
            }
            y[n] = acc;
        }
        y
    }

    #[test]
    fn every_order_and_path_agrees() {
        let u: Vec<f64> = (0..300).map(|k| ((k * 7919) % 13) as f64 - 6.0).collect();
        // Stable denominators of orders 1..=6 from poles 0.9, 0.5, −0.3, 0.7, 0.2, −0.6.
        let poles = [0.9, 0.5, -0.3, 0.7, 0.2, -0.6];
        for order in 1..=6 {
            let mut a = vec![1.0];
            for p in &poles[..order] {
                a = crate::poly::mul(&a, &[1.0, -p]);
            }
            for b0 in [0.0, 0.4] {
                let mut b: Vec<f64> = (0..=order).map(|k| 0.1 * (k as f64 + 1.0)).collect();
                b[0] = b0;
                let want = naive(&b, &a, &u);
                let mut f = Filter::new(&b, &a);
                let stepped: Vec<f64> = u.iter().map(|&x| f.step(x)).collect();
                f.reset();
                let mut batch = vec![0.0; u.len()];
                f.simulate_into(&u, &mut batch);
                assert_eq!(stepped, batch, "order {order}, b0 {b0}");
                for (got, w) in batch.iter().zip(&want) {
                    assert_relative_eq!(*got, *w, epsilon = 1e-12, max_relative = 1e-12);
                }
                assert_eq!(f.order(), order);
            }
        }
    }

    #[test]
    fn output_is_the_next_sample_of_a_strictly_proper_system() {
        let mut f = Filter::new(&[0.0, 0.5], &[1.0, -0.5]);
        f.step(2.0);
        let y_before = f.output();
        assert_relative_eq!(f.step(0.0), y_before);
        assert_relative_eq!(y_before, 1.0);
    }
}
