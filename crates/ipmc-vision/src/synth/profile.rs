//! The blurred edge profile: the fraction of a pixel's response that a straight edge lets
//! through, for a pixel that integrates over its square and optics that blur by a Gaussian.

use super::coverage::halfplane_coverage;

/// Gaussian tails beyond this many σ are dropped (mass < 7e-6 of a pixel).
pub(crate) const TAIL_SIGMAS: f64 = 4.5;

/// Rows of the table in the ratio r = v/u of the pixel's projected widths.
const RATIO_STEPS: usize = 64;

/// Table steps per effective σ in the signed distance.
const STEPS_PER_SIGMA: f64 = 64.0;

/// The response of a pixel (a unit square) to a half-plane, after optical blur: the CDF at
/// the signed distance d of `U + V + G`, where U and V are uniform over the projections of the
/// pixel's sides onto the edge normal and G ~ N(0, σ²) is the blur.
///
/// Without blur this is the exact area ([`halfplane_coverage`]). With blur it is tabulated
/// from the closed form `σ²/(uv) Σ ±Ψ₂((d ± u/2 ± v/2)/σ)` (Ψ₂ the second antiderivative of
/// the normal CDF) on a grid of 1/64 of the effective σ in d and 64 steps in v/u, and
/// interpolated bilinearly (error < 1e-5).
#[derive(Debug, Clone)]
pub(crate) enum EdgeProfile {
    /// No blur.
    Box,
    /// Box ⊗ Gaussian.
    Blurred {
        /// Table covers d ∈ [−d_max, d_max].
        d_max: f64,
        inv_step: f64,
        n_d: usize,
        /// `(RATIO_STEPS + 1) × n_d`, row r for v/u = r/RATIO_STEPS.
        table: Vec<f32>,
    },
}

impl EdgeProfile {
    pub(crate) fn new(sigma_px: f64) -> Self {
        if sigma_px <= 0.0 {
            return Self::Box;
        }
        let sigma_eff = (sigma_px * sigma_px + 1.0 / 12.0).sqrt();
        let step = sigma_eff / STEPS_PER_SIGMA;
        let d_max = std::f64::consts::FRAC_1_SQRT_2 + 5.0 * sigma_px;
        let n_d = (2.0 * d_max / step).ceil() as usize + 1;
        let step = 2.0 * d_max / (n_d - 1) as f64;
        let mut table = Vec::with_capacity((RATIO_STEPS + 1) * n_d);
        for ir in 0..=RATIO_STEPS {
            let r = ir as f64 / RATIO_STEPS as f64;
            let u = 1.0 / (1.0 + r * r).sqrt();
            let v = r * u;
            // F(−d) = 1 − F(d) and the grid is symmetric about 0: compute half, mirror.
            let start = table.len();
            table.resize(start + n_d, 0.0);
            let row = &mut table[start..];
            for id in (n_d - 1) / 2..n_d {
                let d = -d_max + id as f64 * step;
                let f = blurred_halfplane(d, u, v, sigma_px);
                row[id] = f as f32;
                row[n_d - 1 - id] = (1.0 - f) as f32;
            }
        }
        Self::Blurred {
            d_max,
            inv_step: 1.0 / step,
            n_d,
            table,
        }
    }

    /// Response of the pixel whose centre is at signed distance `d` (px, positive inside) from
    /// an edge of unit normal `(ex, ey)`.
    #[inline]
    pub(crate) fn coverage(&self, d: f64, ex: f64, ey: f64) -> f64 {
        match self {
            Self::Box => halfplane_coverage(d, ex, ey, 1.0),
            Self::Blurred {
                d_max,
                inv_step,
                n_d,
                table,
            } => {
                let fd = (d + d_max) * inv_step;
                if fd <= 0.0 {
                    return 0.0;
                }
                let last = (n_d - 1) as f64;
                if fd >= last {
                    return 1.0;
                }
                let (p, q) = (ex.abs(), ey.abs());
                let r = if p >= q { q / p } else { p / q };
                let fr = r * RATIO_STEPS as f64;
                let ir = (fr as usize).min(RATIO_STEPS - 1);
                let wr = fr - ir as f64;
                let id = fd as usize;
                let wd = fd - id as f64;
                let row0 = ir * n_d + id;
                let row1 = row0 + n_d;
                let a = f64::from(table[row0]) * (1.0 - wd) + f64::from(table[row0 + 1]) * wd;
                let b = f64::from(table[row1]) * (1.0 - wd) + f64::from(table[row1 + 1]) * wd;
                a + (b - a) * wr
            }
        }
    }

    /// Response to the slab `|q| ≤ half_width` (edges of normal `(ex, ey)`).
    #[inline]
    pub(crate) fn slab(&self, q: f64, half_width: f64, ex: f64, ey: f64) -> f64 {
        (self.coverage(half_width - q, ex, ey) + self.coverage(half_width + q, ex, ey) - 1.0)
            .max(0.0)
    }
}

/// Distance (px) from an edge beyond which a pixel's response is 0 or 1 to < 1e-5: half the
/// pixel's diagonal, a margin for the edge's curvature within it, and the blur's tail.
pub(crate) fn reach_px(sigma_px: f64) -> f64 {
    0.75 + TAIL_SIGMAS * sigma_px
}

/// P(U + V + G ≤ d), U ~ U(±u/2), V ~ U(±v/2), G ~ N(0, σ²), u ≥ v ≥ 0, u > 0, σ > 0.
pub(crate) fn blurred_halfplane(d: f64, u: f64, v: f64, sigma: f64) -> f64 {
    let x = |c: f64| c / sigma;
    if v < 1e-6 {
        // One uniform: (σ/u)[Ψ₁((d + u/2)/σ) − Ψ₁((d − u/2)/σ)].
        return sigma / u * (psi1(x(d + 0.5 * u)) - psi1(x(d - 0.5 * u)));
    }
    let (hu, hv) = (0.5 * u, 0.5 * v);
    sigma * sigma / (u * v)
        * (psi2(x(d + hu + hv)) - psi2(x(d + hu - hv)) - psi2(x(d - hu + hv))
            + psi2(x(d - hu - hv)))
}

/// ∫ over one sub-cell `[a, b]` (px from a pixel's centre) of the pixel's 1-D response
/// `p(x) = Φ((x + ½)/σ) − Φ((x − ½)/σ)` (box ⊗ Gaussian); the box's overlap without blur.
pub(crate) fn psf_cell_weight(a: f64, b: f64, sigma: f64) -> f64 {
    if sigma <= 0.0 {
        return (b.min(0.5) - a.max(-0.5)).max(0.0);
    }
    let w = |c: f64| sigma * psi1(c / sigma);
    (w(b + 0.5) - w(a + 0.5)) - (w(b - 0.5) - w(a - 0.5))
}

/// Standard normal density.
fn pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp() * 0.398_942_280_401_432_7
}

/// Standard normal CDF.
pub(crate) fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x * std::f64::consts::FRAC_1_SQRT_2)
}

/// Ψ₁(x) = ∫Φ = xΦ(x) + φ(x).
fn psi1(x: f64) -> f64 {
    x * normal_cdf(x) + pdf(x)
}

/// Ψ₂(x) = ∫Ψ₁ = ½(x² + 1)Φ(x) + ½xφ(x).
fn psi2(x: f64) -> f64 {
    0.5 * ((x * x + 1.0) * normal_cdf(x) + x * pdf(x))
}

/// The complementary error function to ~1e-15: the Maclaurin series of erf below 2.5, the
/// continued fraction of erfc (Laplace) above; only used to build tables.
fn erfc(x: f64) -> f64 {
    if x < 0.0 {
        return 2.0 - erfc(-x);
    }
    if x < 2.5 {
        // erf x = 2/√π Σ (−1)ⁿ x^(2n+1) / (n!(2n+1)); terms peak near e^{x²} ≈ 500 at 2.5,
        // so about 13 digits survive.
        let x2 = x * x;
        let mut term = x;
        let mut sum = x;
        let mut n = 0.0;
        while term.abs() > 1e-17 * sum.abs() {
            n += 1.0;
            term *= -x2 / n;
            sum += term / (2.0 * n + 1.0);
        }
        return 1.0 - sum * std::f64::consts::FRAC_2_SQRT_PI;
    }
    // erfc x = e^{−x²}/√π · 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + …)))), evaluated backwards.
    let mut f = x;
    for k in (1..=60).rev() {
        f = x + 0.5 * f64::from(k) / f;
    }
    (-x * x).exp() / (f * std::f64::consts::PI.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn normal_cdf_matches_known_values() {
        assert_abs_diff_eq!(normal_cdf(0.0), 0.5, epsilon = 1e-15);
        assert_abs_diff_eq!(normal_cdf(1.0), 0.841_344_746_068_542_9, epsilon = 1e-14);
        assert_abs_diff_eq!(normal_cdf(-2.0), 0.022_750_131_948_179_2, epsilon = 1e-14);
        assert_abs_diff_eq!(normal_cdf(3.5), 0.999_767_370_920_964, epsilon = 1e-14);
        assert_abs_diff_eq!(normal_cdf(-5.0), 2.866_515_718_791_939e-7, epsilon = 1e-17);
        // Continuity where the two methods meet (x/√2 = 2.5).
        let t = 2.5 * std::f64::consts::SQRT_2;
        assert_abs_diff_eq!(
            normal_cdf(t - 1e-12),
            normal_cdf(t + 1e-12),
            epsilon = 1e-13
        );
    }

    #[test]
    fn blurred_profile_matches_brute_force_and_limits() {
        let sigma = 0.6;
        let (u, v) = (0.3_f64.cos(), 0.3_f64.sin());
        for d in [-2.0, -0.8, -0.3, 0.0, 0.25, 0.9, 1.7] {
            // Monte-Carlo-free brute force: a fine midpoint rule over U, V and G.
            let n = 60;
            let ng = 400;
            let mut acc = 0.0;
            let mut wsum = 0.0;
            for k in 0..ng {
                let g = -6.0 * sigma + 12.0 * sigma * (k as f64 + 0.5) / ng as f64;
                let wg = (-0.5 * (g / sigma).powi(2)).exp();
                let mut inside = 0.0;
                for i in 0..n {
                    for j in 0..n {
                        let a = u * ((i as f64 + 0.5) / n as f64 - 0.5);
                        let b = v * ((j as f64 + 0.5) / n as f64 - 0.5);
                        inside += f64::from(u8::from(a + b + g <= d));
                    }
                }
                acc += wg * inside / (n * n) as f64;
                wsum += wg;
            }
            assert_abs_diff_eq!(
                blurred_halfplane(d, u, v, sigma),
                acc / wsum,
                epsilon = 2e-3
            );
            // The table agrees with the closed form.
            let profile = EdgeProfile::new(sigma);
            assert_abs_diff_eq!(
                profile.coverage(d, u, v),
                blurred_halfplane(d, u, v, sigma),
                epsilon = 2e-5
            );
        }
        // Symmetry, limits and the v → 0 branch.
        assert_abs_diff_eq!(blurred_halfplane(0.0, 0.8, 0.6, 0.6), 0.5, epsilon = 1e-12);
        assert_abs_diff_eq!(
            blurred_halfplane(0.4, 0.8, 0.6, 0.6) + blurred_halfplane(-0.4, 0.8, 0.6, 0.6),
            1.0,
            epsilon = 1e-12
        );
        assert_abs_diff_eq!(
            blurred_halfplane(0.3, 1.0, 2e-6, 0.6),
            blurred_halfplane(0.3, 1.0, 0.0, 0.6),
            epsilon = 1e-9
        );
        assert_abs_diff_eq!(blurred_halfplane(5.0, 1.0, 0.0, 0.6), 1.0, epsilon = 1e-12);
        // Tiny blur: the box coverage.
        assert_abs_diff_eq!(blurred_halfplane(0.2, 1.0, 0.0, 1e-4), 0.7, epsilon = 1e-6);
    }

    #[test]
    fn psf_cell_weights_sum_to_one() {
        for sigma in [0.0, 0.3, 0.6, 2.0] {
            let reach = 0.5 + TAIL_SIGMAS * sigma + 1.0;
            let n = 400;
            let total: f64 = (0..n)
                .map(|k| {
                    let a = -reach + 2.0 * reach * k as f64 / n as f64;
                    psf_cell_weight(a, a + 2.0 * reach / n as f64, sigma)
                })
                .sum();
            assert_abs_diff_eq!(total, 1.0, epsilon = 1e-5);
        }
    }
}
