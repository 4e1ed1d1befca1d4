//! Weighted linear least squares by the normal equations, solved with nalgebra.
//!
//! Every small fit of the crate (the detector's background surface and centreline, the plane
//! past the end, a wide strip's flank line, the route's polynomials) accumulates its normal
//! equations here, one observation at a time and without allocating, and solves them once.

use nalgebra::{Const, DimMin, SMatrix, SVector};

/// The normal equations `AᵀWA c = AᵀWy` of a fit with `N` coefficients, accumulated one
/// weighted observation at a time, with `Σ w y²` and `Σ w` for the residual.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct NormalEquations<const N: usize> {
    /// `AᵀWA`, upper triangle only until [`NormalEquations::matrix`] mirrors it.
    ata: [[f64; N]; N],
    /// `AᵀWy`.
    atb: [f64; N],
    /// `Σ w y²`.
    yy: f64,
    /// `Σ w`.
    weight: f64,
}

impl<const N: usize> Default for NormalEquations<N> {
    fn default() -> Self {
        Self {
            ata: [[0.0; N]; N],
            atb: [0.0; N],
            yy: 0.0,
            weight: 0.0,
        }
    }
}

impl<const N: usize> NormalEquations<N>
where
    Const<N>: DimMin<Const<N>, Output = Const<N>>,
{
    /// Empty equations.
    pub(crate) fn new() -> Self {
        Self::default()
    }

    /// Adds the observation `y ≈ row · c` with weight `w`.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // index loops mirror the normal equations
    pub(crate) fn add(&mut self, row: [f64; N], y: f64, w: f64) {
        for i in 0..N {
            let wi = w * row[i];
            for j in i..N {
                self.ata[i][j] += wi * row[j];
            }
            self.atb[i] += wi * y;
        }
        self.yy += w * y * y;
        self.weight += w;
    }

    /// `Σ w` over the observations added.
    pub(crate) fn weight(&self) -> f64 {
        self.weight
    }

    /// `AᵀWA`, symmetric.
    #[allow(clippy::needless_range_loop)]
    pub(crate) fn matrix(&self) -> [[f64; N]; N] {
        let mut a = self.ata;
        for i in 0..N {
            for j in 0..i {
                a[i][j] = a[j][i];
            }
        }
        a
    }

    /// The weighted residual sum of squares of the solution `c`: `Σ w y² − cᵀAᵀWy` (≥ 0).
    pub(crate) fn residual_ss(&self, c: &[f64; N]) -> f64 {
        let fitted: f64 = c.iter().zip(&self.atb).map(|(ci, bi)| ci * bi).sum();
        (self.yy - fitted).max(0.0)
    }

    /// The least-squares coefficients; `None` when the equations are singular (a pivot at or
    /// below 10⁻¹³ of the largest entry).
    pub(crate) fn solve(&self) -> Option<[f64; N]> {
        solve(self.matrix(), self.atb)
    }

    /// The fit with only the first `K` ≤ `N` coefficients (the leading block of the same
    /// equations), e.g. a line from a parabola's sums.
    pub(crate) fn solve_leading<const K: usize>(&self) -> Option<[f64; K]>
    where
        Const<K>: DimMin<Const<K>, Output = Const<K>>,
    {
        let full = self.matrix();
        let a: [[f64; K]; K] = std::array::from_fn(|i| std::array::from_fn(|j| full[i][j]));
        solve(a, std::array::from_fn(|i| self.atb[i]))
    }
}

/// Solves the N×N system `a x = b` by LU with partial pivoting (nalgebra); `None` when a pivot
/// is at or below 10⁻¹³ of the largest entry of `a`, or `a` is zero or not finite.
pub(crate) fn solve<const N: usize>(a: [[f64; N]; N], b: [f64; N]) -> Option<[f64; N]>
where
    Const<N>: DimMin<Const<N>, Output = Const<N>>,
{
    let scale = a.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    let m = SMatrix::<f64, N, N>::from_fn(|i, j| a[i][j]);
    let lu = m.lu();
    if lu.u().diagonal().iter().any(|d| d.abs() <= 1e-13 * scale) {
        return None;
    }
    let x = lu.solve(&SVector::<f64, N>::from_column_slice(&b))?;
    Some(std::array::from_fn(|i| x[i]))
}

/// The least-squares polynomial `y ≈ Σ c_k x^k` (k < N); `None` if singular.
pub(crate) fn polynomial<const N: usize>(x: &[f64], y: &[f64]) -> Option<[f64; N]>
where
    Const<N>: DimMin<Const<N>, Output = Const<N>>,
{
    let mut eq = NormalEquations::<N>::new();
    for (&xi, &yi) in x.iter().zip(y) {
        let mut row = [1.0f64; N];
        for k in 1..N {
            row[k] = row[k - 1] * xi;
        }
        eq.add(row, yi, 1.0);
    }
    eq.solve()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_and_a_parabola_are_recovered() {
        let x: Vec<f64> = (0..20).map(|k| k as f64 * 0.5 - 3.0).collect();
        let y: Vec<f64> = x.iter().map(|&x| 1.5 - 0.25 * x + 0.125 * x * x).collect();
        let [a, b, c] = polynomial::<3>(&x, &y).unwrap();
        assert!((a - 1.5).abs() < 1e-12 && (b + 0.25).abs() < 1e-12 && (c - 0.125).abs() < 1e-12);
        let mut eq = NormalEquations::<3>::new();
        for (&x, &y) in x.iter().zip(&y) {
            eq.add([1.0, x, x * x], y, 2.0);
        }
        let c3 = eq.solve().unwrap();
        assert!(eq.residual_ss(&c3) < 1e-9);
        assert!((eq.weight() - 40.0).abs() < 1e-12);
        let [_, slope] = eq.solve_leading::<2>().unwrap();
        assert!(slope.is_finite());
    }

    #[test]
    fn singular_equations_are_refused() {
        assert!(solve([[1.0, 2.0], [2.0, 4.0]], [1.0, 2.0]).is_none());
        assert!(solve([[0.0; 2]; 2], [1.0, 2.0]).is_none());
        assert!(polynomial::<2>(&[1.0, 1.0, 1.0], &[0.0, 1.0, 2.0]).is_none());
    }
}
