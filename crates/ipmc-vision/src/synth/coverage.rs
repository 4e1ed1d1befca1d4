//! Strip-local coordinates of a point (offset from the centreline, arc parameter) and the
//! exact area of a square cell on one side of a straight edge.

use ipmc_plant::geometry::Point;

/// Below this |κ| (1/mm) the arc parameter is the axial coordinate (atan2(κa, ·)/κ would
/// divide by ~0).
pub(crate) const STRAIGHT_KAPPA_PER_MM: f64 = 1e-12;

/// Where a point lies relative to a strip's centreline of constant curvature: its signed
/// distance from the centreline and the arc length of its foot point.
///
/// Computed by [`strip_coordinates`]. The strip of thickness `h` and length `L` is the set
/// `|offset_mm| ≤ h/2`, `0 ≤ arc_mm ≤ L`; its end faces are the straight cuts perpendicular to
/// the centreline at `arc_mm = 0` and `arc_mm = L`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StripCoordinates {
    /// Signed distance from the centreline along its normal (mm), positive on the +lateral
    /// side (the side the normal rotated from the tangent toward +lateral points to).
    pub offset_mm: f64,
    /// Arc length from the clamp of the centreline point nearest the point (mm); negative
    /// behind the clamp.
    pub arc_mm: f64,
}

/// Offset and arc parameter of the strip-local `point` (mm) for the curvature `kappa_per_mm`.
///
/// `t = (2l − κ(a² + l²)) / (1 + √((κa)² + (1 − κl)²))` is the distance from the circle of
/// radius 1/κ written without the cancellation of `1/κ − ρ`, so it is exact as κ → 0 (where
/// it becomes `l`); `s = atan2(κa, 1 − κl)/κ`, or `a` when |κ| < 1e-12.
///
/// ```
/// use ipmc_plant::geometry::StripGeometry;
/// use ipmc_vision::synth::strip_coordinates;
///
/// let strip = StripGeometry::default();
/// let p = strip.point_at(0.04, 12.0); // on the centreline, 12 mm along it
/// let c = strip_coordinates(0.04, p);
/// assert!(c.offset_mm.abs() < 1e-12 && (c.arc_mm - 12.0).abs() < 1e-12);
/// ```
pub fn strip_coordinates(kappa_per_mm: f64, point: Point) -> StripCoordinates {
    let local = Local::new(kappa_per_mm, point.axial_mm, point.lateral_mm);
    StripCoordinates {
        offset_mm: local.t_mm,
        arc_mm: local.arc_mm(kappa_per_mm, point.axial_mm),
    }
}

/// The offset and the tangent angle's sine and cosine of a strip-local point.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Local {
    /// Signed offset from the centreline (mm).
    pub(crate) t_mm: f64,
    /// κa, the sine of the tangent angle ψ = κs times ρκ.
    ka: f64,
    /// 1 − κl, the cosine of ψ times ρκ.
    c1: f64,
    /// ρκ = √((κa)² + (1 − κl)²) (1 at κ = 0).
    rk: f64,
}

impl Local {
    #[inline(always)]
    pub(crate) fn new(kappa: f64, a: f64, l: f64) -> Self {
        let ka = kappa * a;
        let c1 = 1.0 - kappa * l;
        let rk = (ka * ka + c1 * c1).sqrt();
        let t_mm = (2.0 * l - kappa * (a * a + l * l)) / (1.0 + rk);
        Self { t_mm, ka, c1, rk }
    }

    /// The arc parameter s (mm).
    #[inline(always)]
    pub(crate) fn arc_mm(&self, kappa: f64, a: f64) -> f64 {
        if kappa.abs() < STRAIGHT_KAPPA_PER_MM {
            a
        } else {
            self.ka.atan2(self.c1) / kappa
        }
    }

    /// (sin ψ, cos ψ) of the tangent angle ψ = κs at the foot point.
    #[inline(always)]
    pub(crate) fn tangent_angle(&self) -> (f64, f64) {
        if self.rk > 0.0 {
            (self.ka / self.rk, self.c1 / self.rk)
        } else {
            (0.0, 1.0)
        }
    }
}

/// Fraction of an axis-aligned square cell of side `size` lying on the inner side of a
/// straight edge, exactly.
///
/// `d` is the signed distance from the cell centre to the edge (positive: centre inside), and
/// `(ex, ey)` is the edge's unit normal. The projection of a uniform point of the square onto
/// the normal is the sum of two uniforms of widths `u = |ex|·size` and `v = |ey|·size`, whose
/// CDF is linear in the middle and quadratic in the two ends; that CDF at `d` is the area.
#[inline(always)]
pub(crate) fn halfplane_coverage(d: f64, ex: f64, ey: f64, size: f64) -> f64 {
    let (p, q) = (ex.abs() * size, ey.abs() * size);
    let (u, v) = if p >= q { (p, q) } else { (q, p) };
    let half = 0.5 * (u + v);
    if d >= half {
        return 1.0;
    }
    if d <= -half {
        return 0.0;
    }
    let linear = 0.5 * (u - v);
    if d.abs() <= linear {
        return 0.5 + d / u;
    }
    // In the quadratic ends v > 0 (else `linear` = `half` and we returned above).
    let gap = half - d.abs();
    let corner = gap * gap / (2.0 * u * v);
    if d > 0.0 { 1.0 - corner } else { corner }
}

/// Fraction of a square cell (side `size`) inside the slab `|q| ≤ half_width` whose edges have
/// the unit normal `(ex, ey)`; `q` is the cell centre's signed coordinate across the slab.
/// Exact for two parallel straight edges: the area below the upper edge minus the area below
/// the lower one.
#[inline(always)]
pub(crate) fn slab_coverage(q: f64, half_width: f64, ex: f64, ey: f64, size: f64) -> f64 {
    (halfplane_coverage(half_width - q, ex, ey, size)
        + halfplane_coverage(half_width + q, ex, ey, size)
        - 1.0)
        .max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;
    use ipmc_plant::geometry::StripGeometry;

    #[test]
    fn centreline_points_have_zero_offset_and_their_arc_length() {
        let g = StripGeometry::default();
        for kappa in [-0.09, -0.02, -1e-7, -1e-13, 0.0, 1e-13, 1e-7, 0.03, 0.093] {
            for s in [0.0, 0.5, 7.0, 12.5, 24.0, 25.0] {
                let c = strip_coordinates(kappa, g.point_at(kappa, s));
                assert_abs_diff_eq!(c.offset_mm, 0.0, epsilon = 1e-12);
                assert_abs_diff_eq!(c.arc_mm, s, epsilon = 1e-12);
            }
        }
    }

    #[test]
    fn points_along_the_normal_have_that_offset() {
        let g = StripGeometry::default();
        for kappa in [-0.05, 0.0, 1e-9, 0.02, 0.09] {
            for s in [1.0, 13.0, 25.0] {
                let p = g.point_at(kappa, s);
                let psi = kappa * s;
                for t in [-0.4, -0.125, 0.1, 0.3] {
                    // The normal rotated from the tangent (cos ψ, sin ψ) toward +lateral.
                    let q = Point {
                        axial_mm: p.axial_mm - t * psi.sin(),
                        lateral_mm: p.lateral_mm + t * psi.cos(),
                    };
                    let c = strip_coordinates(kappa, q);
                    assert_abs_diff_eq!(c.offset_mm, t, epsilon = 1e-12);
                    assert_abs_diff_eq!(c.arc_mm, s, epsilon = 1e-11);
                }
            }
        }
    }

    #[test]
    fn halfplane_coverage_is_the_exact_area() {
        // Axis-aligned: linear.
        assert_abs_diff_eq!(halfplane_coverage(0.2, 1.0, 0.0, 1.0), 0.7, epsilon = 1e-15);
        assert_abs_diff_eq!(
            halfplane_coverage(-0.2, 0.0, -1.0, 1.0),
            0.3,
            epsilon = 1e-15
        );
        // 45°: the triangle cut off a corner.
        let r = std::f64::consts::FRAC_1_SQRT_2;
        let d = -0.5 * std::f64::consts::SQRT_2 + 0.25; // the edge 0.25 inside the corner
        assert_abs_diff_eq!(
            halfplane_coverage(d, r, r, 1.0),
            0.25 * 0.25 / 2.0 * 2.0,
            epsilon = 1e-12
        );
        // Against brute force at an odd angle.
        let (ex, ey) = (0.3_f64.cos(), 0.3_f64.sin());
        for d in [-0.7, -0.5, -0.3, -0.05, 0.0, 0.1, 0.4, 0.6] {
            let n = 400;
            let mut inside = 0;
            for i in 0..n {
                for j in 0..n {
                    let x = (i as f64 + 0.5) / n as f64 - 0.5;
                    let y = (j as f64 + 0.5) / n as f64 - 0.5;
                    inside += usize::from(x * ex + y * ey <= d);
                }
            }
            let brute = inside as f64 / (n * n) as f64;
            assert_abs_diff_eq!(halfplane_coverage(d, ex, ey, 1.0), brute, epsilon = 2e-3);
        }
        assert_abs_diff_eq!(
            slab_coverage(0.0, 0.25, 1.0, 0.0, 1.0),
            0.5,
            epsilon = 1e-15
        );
    }
}
