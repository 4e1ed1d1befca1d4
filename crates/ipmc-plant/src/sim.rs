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
/// [`DiscreteSystem::simulate_into`] dispatches once per call (≈ 1.7–2.7 ns per sample, see
/// `BENCHMARKS.md`); [`DiscreteSystem::step`] dispatches on every call and keeps its states in
/// memory (≈ 4–9 ns). In a hot per-sample loop use [`FixedFilter`] instead.
#[derive(Debug, Clone, PartialEq)]
pub struct Filter {
    kernel: Kernel,
}

#[derive(Debug, Clone, PartialEq)]
enum Kernel {
    Static(f64),
    O1(FixedFilter<1>),
    O2(FixedFilter<2>),
    O3(FixedFilter<3>),
    O4(FixedFilter<4>),
    General(General),
}

/// A transfer function of order exactly `N` in transposed direct form II, as a concrete type.
///
/// [`Filter`] chooses its kernel at run time, so a loop calling [`Filter::step`] goes through
/// a `match` and keeps its states in memory. `FixedFilter<N>` has no such dispatch: in a
/// caller's loop (e.g. a closed-loop simulation generic over [`DiscreteSystem`]) the compiler
/// keeps the states in registers. Build it with [`crate::TransferFunction::fixed_simulator`].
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
            1 => Kernel::O1(FixedFilter::new(b, a)),
            2 => Kernel::O2(FixedFilter::new(b, a)),
            3 => Kernel::O3(FixedFilter::new(b, a)),
            4 => Kernel::O4(FixedFilter::new(b, a)),
            n => Kernel::General(General {
                b0: b[0],
                b: b[1..].to_vec(),
                a: a[1..].to_vec(),
                s: vec![0.0; n],
            }),
        };
        Self { kernel }
    }

    /// The order of the filter.
    pub fn order(&self) -> usize {
        match &self.kernel {
            Kernel::Static(_) => 0,
            Kernel::O1(_) => 1,
            Kernel::O2(_) => 2,
            Kernel::O3(_) => 3,
            Kernel::O4(_) => 4,
            Kernel::General(g) => g.a.len(),
        }
    }
}

impl DiscreteSystem for Filter {
    #[inline]
    fn step(&mut self, u: f64) -> f64 {
        match &mut self.kernel {
            Kernel::Static(b0) => *b0 * u,
            Kernel::O1(k) => k.step_any(u),
            Kernel::O2(k) => k.step_any(u),
            Kernel::O3(k) => k.step_any(u),
            Kernel::O4(k) => k.step_any(u),
            Kernel::General(g) => g.step(u),
        }
    }

    #[inline]
    fn output(&self) -> f64 {
        match &self.kernel {
            Kernel::Static(_) => 0.0,
            Kernel::O1(k) => k.s[0],
            Kernel::O2(k) => k.s[0],
            Kernel::O3(k) => k.s[0],
            Kernel::O4(k) => k.s[0],
            Kernel::General(g) => g.s[0],
        }
    }

    fn reset(&mut self) {
        match &mut self.kernel {
            Kernel::Static(_) => {}
            Kernel::O1(k) => k.s.fill(0.0),
            Kernel::O2(k) => k.s.fill(0.0),
            Kernel::O3(k) => k.s.fill(0.0),
            Kernel::O4(k) => k.s.fill(0.0),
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
            Kernel::O1(k) => k.run(u, y),
            Kernel::O2(k) => k.run(u, y),
            Kernel::O3(k) => k.run(u, y),
            Kernel::O4(k) => k.run(u, y),
            Kernel::General(g) => {
                for (yn, &un) in y.iter_mut().zip(u) {
                    *yn = g.step(un);
                }
            }
        }
    }
}
