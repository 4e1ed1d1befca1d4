//! Strip geometry: the constant-curvature centreline of a clamped IPMC strip.
//!
//! [`StripGeometry`] holds the length and thickness of the strip and maps a signed curvature
//! to the shape of its centreline: the tip ([`StripGeometry::tip_for_curvature`], giving a
//! [`TipPosition`]), any point ([`StripGeometry::point_at`], giving a [`Point`]), a whole
//! polyline ([`StripGeometry::centreline_into`]) and the crossing with a line at a fixed axial
//! distance ([`StripGeometry::lateral_at_axial`], used by the laser sensor). The inverse,
//! curvature from tip displacement, is [`StripGeometry::curvature_for_tip`].
//!
//! # Coordinates
//! Strip-local, in millimetres: the clamp is at the origin, the strip at rest lies along
//! +axial, and it bends toward +lateral for a positive curvature κ (1/mm), toward −lateral for
//! a negative one. The centreline point at arc length `s` is
//! `axial = sin(κs)/κ`, `lateral = (1 − cos(κs))/κ`, and the tangent there makes the angle
//! `κs` with the axial direction (positive toward +lateral).
//!
//! ```
//! use ipmc_plant::geometry::StripGeometry;
//!
//! let strip = StripGeometry::default(); // 25 mm long, 0.25 mm thick
//! let kappa_per_mm = strip.curvature_for_tip(3.0)?;
//! let tip = strip.tip_for_curvature(kappa_per_mm);
//! assert!((tip.lateral_mm - 3.0).abs() < 1e-12);
//! assert!(tip.axial_mm < 25.0); // the bent strip is shorter along its rest axis
//! # Ok::<(), ipmc_plant::Error>(())
//! ```

use crate::InvalidParameter;
use crate::Result;

/// Default strip length in millimetres.
///
/// From the paper: "IPMC (Nafion/Li+) actuator strip of length 2.5 cm".
pub const DEFAULT_LENGTH_MM: f64 = 25.0;

/// Default strip thickness in millimetres.
///
/// Our assumption (the paper does not give it): 0.25 mm, a typical Nafion-based IPMC.
pub const DEFAULT_THICKNESS_MM: f64 = 0.25;

/// The bending angle θ = κL (rad) at which the tip's lateral displacement is largest.
///
/// Root of d/dθ[(1 − cos θ)/θ] = 0, i.e. θ sin θ = 1 − cos θ. Beyond it the tip curls back
/// toward the axis, so the tip displacement no longer determines the curvature uniquely.
pub const MAX_BEND_ANGLE_RAD: f64 = 2.331_122_370_414_422_6;

/// The largest tip lateral displacement of a constant-curvature strip, as a fraction of its
/// length: (1 − cos θ*)/θ* with θ* = [`MAX_BEND_ANGLE_RAD`].
pub const MAX_TIP_LATERAL_RATIO: f64 = 0.724_611_353_776_708_5;

/// Below this |κs| the trigonometric forms are replaced by Taylor series (no 0/0 at κ = 0).
const SERIES_THRESHOLD: f64 = 1e-4;

/// Below this |δ|/L the inverse series for θ is already exact to rounding (error ~ (δ/L)^6).
const INVERSE_SERIES_THRESHOLD: f64 = 1e-3;

/// Length and thickness of a clamped IPMC strip, both in millimetres.
///
/// Built by [`StripGeometry::new`], which validates the dimensions; [`Default`] is
/// [`DEFAULT_LENGTH_MM`] × [`DEFAULT_THICKNESS_MM`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StripGeometry {
    length_mm: f64,
    thickness_mm: f64,
}

/// Position and tangent angle of the free end of the strip (strip-local coordinates, mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipPosition {
    /// Displacement across the rest axis (mm), signed like the curvature.
    pub lateral_mm: f64,
    /// Distance along the rest axis from the clamp (mm).
    pub axial_mm: f64,
    /// Angle of the tip tangent from the axial direction (rad): κL.
    pub angle_rad: f64,
}

/// A point of the centreline in strip-local coordinates (mm).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Point {
    /// Distance along the rest axis from the clamp (mm).
    pub axial_mm: f64,
    /// Displacement across the rest axis (mm).
    pub lateral_mm: f64,
}

impl Default for StripGeometry {
    /// The paper's 25 mm strip with our assumed 0.25 mm thickness.
    fn default() -> Self {
        Self {
            length_mm: DEFAULT_LENGTH_MM,
            thickness_mm: DEFAULT_THICKNESS_MM,
        }
    }
}

impl StripGeometry {
    /// A strip of the given length and thickness (mm).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming `"length_mm"` unless
    /// the length is finite and > 0, or `"thickness_mm"` unless the thickness is finite, > 0
    /// and < the length.
    pub fn new(length_mm: f64, thickness_mm: f64) -> Result<Self> {
        InvalidParameter::check("length_mm", length_mm, "a finite value > 0", |l| l > 0.0)?;
        InvalidParameter::check(
            "thickness_mm",
            thickness_mm,
            "a finite value > 0 and < length_mm",
            |t| t > 0.0 && t < length_mm,
        )?;
        Ok(Self {
            length_mm,
            thickness_mm,
        })
    }

    /// Length of the strip from clamp to free end (mm).
    pub fn length_mm(&self) -> f64 {
        self.length_mm
    }

    /// Thickness of the strip (mm).
    pub fn thickness_mm(&self) -> f64 {
        self.thickness_mm
    }

    /// The largest tip lateral displacement any constant curvature gives (mm):
    /// [`MAX_TIP_LATERAL_RATIO`] × length.
    pub fn max_tip_lateral_mm(&self) -> f64 {
        MAX_TIP_LATERAL_RATIO * self.length_mm
    }

    /// Position and angle of the tip for the signed curvature `kappa_per_mm` (1/mm).
    ///
    /// A non-finite curvature gives non-finite coordinates.
    pub fn tip_for_curvature(&self, kappa_per_mm: f64) -> TipPosition {
        let p = self.point_at(kappa_per_mm, self.length_mm);
        TipPosition {
            lateral_mm: p.lateral_mm,
            axial_mm: p.axial_mm,
            angle_rad: kappa_per_mm * self.length_mm,
        }
    }

    /// The signed curvature (1/mm) whose tip lateral displacement is `tip_lateral_mm`.
    ///
    /// Solves L(1 − cos θ)/θ = |δ| for θ = κL on [0, [`MAX_BEND_ANGLE_RAD`]], where the map is
    /// monotone, and gives κ the sign of δ. Small |δ| use the inverse series
    /// θ = 2d + (2/3)d³ + (26/45)d⁵ (d = |δ|/L); otherwise a bracketed Newton iteration that
    /// falls back to bisection whenever a Newton step would leave the bracket, to ~1e-15
    /// relative.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming `"tip_lateral_mm"`
    /// if it is not finite or |δ| exceeds [`StripGeometry::max_tip_lateral_mm`] (no
    /// constant-curvature shape reaches it). A value within 1e-12 relative above the maximum is
    /// accepted as the maximum, so that a tip computed at θ* round-trips despite rounding.
    pub fn curvature_for_tip(&self, tip_lateral_mm: f64) -> Result<f64> {
        let max_mm = self.max_tip_lateral_mm();
        InvalidParameter::check(
            "tip_lateral_mm",
            tip_lateral_mm,
            "a finite value with |tip_lateral_mm| <= 0.7246 * length_mm",
            |d| d.abs() <= max_mm * (1.0 + 1e-12),
        )?;
        let d = (tip_lateral_mm.abs() / self.length_mm).min(MAX_TIP_LATERAL_RATIO);
        let theta = solve_bend_angle(d);
        let kappa = theta / self.length_mm;
        Ok(if tip_lateral_mm < 0.0 { -kappa } else { kappa })
    }

    /// The centreline point at arc length `s_mm` from the clamp for curvature `kappa_per_mm`.
    ///
    /// `s_mm` outside `[0, length]` extrapolates along the same circle (or line).
    pub fn point_at(&self, kappa_per_mm: f64, s_mm: f64) -> Point {
        let x = kappa_per_mm * s_mm;
        if x.abs() < SERIES_THRESHOLD {
            // sin x / x and (1 − cos x)/x without the 0/0 at κ = 0; next terms are ~x^6.
            let x2 = x * x;
            Point {
                axial_mm: s_mm * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0)),
                lateral_mm: 0.5 * x * s_mm * (1.0 - x2 / 12.0 * (1.0 - x2 / 30.0)),
            }
        } else {
            // 1 − cos x = 2 sin²(x/2) avoids the cancellation of the direct form.
            let half = (0.5 * x).sin();
            Point {
                axial_mm: x.sin() / kappa_per_mm,
                lateral_mm: 2.0 * half * half / kappa_per_mm,
            }
        }
    }

    /// Fills `points` with the centreline at curvature `kappa_per_mm`, sampled at equally
    /// spaced arc lengths from the clamp (s = 0) to the tip (s = length) inclusive.
    ///
    /// A single point is the clamp; an empty slice is left alone. Does not allocate.
    pub fn centreline_into(&self, kappa_per_mm: f64, points: &mut [Point]) {
        let n = points.len();
        if n == 1 {
            points[0] = self.point_at(kappa_per_mm, 0.0);
            return;
        }
        let last = (n.saturating_sub(1)) as f64;
        for (i, p) in points.iter_mut().enumerate() {
            // i / last rather than i * ds so that the last point is exactly the tip.
            let s_mm = self.length_mm * (i as f64 / last);
            *p = self.point_at(kappa_per_mm, s_mm);
        }
    }

    /// The lateral position (mm) where the centreline crosses the line at axial distance
    /// `axial_mm` from the clamp, or `None` if the strip does not reach that line.
    ///
    /// The crossing is the one nearest the clamp, at s = asin(κh)/κ. It exists when
    /// 0 ≤ h, |κh| ≤ 1 and that s lies on the strip: for |κL| ≤ π/2 this means h ≤ the tip's
    /// axial position; a strip curled beyond π/2 reaches out to h = 1/|κ| before turning
    /// back, and a line it crosses twice reports the first crossing. Non-finite inputs give
    /// `None`.
    pub fn lateral_at_axial(&self, kappa_per_mm: f64, axial_mm: f64) -> Option<f64> {
        if !(kappa_per_mm.is_finite() && axial_mm.is_finite() && axial_mm >= 0.0) {
            return None;
        }
        let kh = kappa_per_mm * axial_mm;
        if kh.abs() > 1.0 {
            return None;
        }
        let theta = kappa_per_mm * self.length_mm;
        if theta.abs() <= std::f64::consts::FRAC_PI_2
            && axial_mm > self.tip_for_curvature(kappa_per_mm).axial_mm
        {
            return None;
        }
        // (1 − cos(asin(κh)))/κ = κh²/(1 + √(1 − κ²h²)): exact, and no 0/0 at κ = 0.
        Some(kappa_per_mm * axial_mm * axial_mm / (1.0 + (1.0 - kh * kh).sqrt()))
    }
}

/// (1 − cos θ)/θ, cancellation-free, with its series near 0.
fn lateral_ratio(theta: f64) -> f64 {
    if theta.abs() < SERIES_THRESHOLD {
        let t2 = theta * theta;
        0.5 * theta * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0))
    } else {
        let half = (0.5 * theta).sin();
        2.0 * half * half / theta
    }
}

/// d/dθ[(1 − cos θ)/θ] = (θ sin θ − (1 − cos θ))/θ², with its series near 0.
fn lateral_ratio_slope(theta: f64) -> f64 {
    if theta.abs() < SERIES_THRESHOLD {
        0.5 - theta * theta / 8.0
    } else {
        let half = (0.5 * theta).sin();
        (theta * theta.sin() - 2.0 * half * half) / (theta * theta)
    }
}

/// θ ∈ [0, θ*] with (1 − cos θ)/θ = d, for d ∈ [0, MAX_TIP_LATERAL_RATIO].
fn solve_bend_angle(d: f64) -> f64 {
    let d2 = d * d;
    // Series inverse of θ/2 − θ³/24 + θ⁵/720: exact to rounding for small d, a good start
    // otherwise.
    let series = 2.0 * d * (1.0 + d2 / 3.0 * (1.0 + d2 * 13.0 / 15.0));
    if d < INVERSE_SERIES_THRESHOLD {
        return series;
    }
    let (mut lo, mut hi) = (0.0_f64, MAX_BEND_ANGLE_RAD);
    let mut theta = series.clamp(lo, hi);
    for _ in 0..200 {
        let residual = lateral_ratio(theta) - d;
        if residual < 0.0 {
            lo = theta;
        } else if residual > 0.0 {
            hi = theta;
        } else {
            return theta;
        }
        let slope = lateral_ratio_slope(theta);
        let newton = theta - residual / slope;
        // Near θ* the slope vanishes and Newton overshoots; bisect then.
        let next = if slope > 0.0 && newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        let converged = (next - theta).abs() <= 1e-15 * next || hi - lo <= 1e-15 * hi;
        theta = next;
        if converged {
            break;
        }
    }
    theta
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Error;
    use approx::{assert_abs_diff_eq, assert_relative_eq};

    fn strip() -> StripGeometry {
        StripGeometry::default()
    }

    #[test]
    fn default_is_papers_strip() {
        let g = strip();
        assert_abs_diff_eq!(g.length_mm(), 25.0);
        assert_abs_diff_eq!(g.thickness_mm(), 0.25);
        assert_eq!(StripGeometry::new(25.0, 0.25), Ok(g));
    }

    #[test]
    fn constants_satisfy_their_definitions() {
        let t = MAX_BEND_ANGLE_RAD;
        assert_abs_diff_eq!(t * t.sin(), 1.0 - t.cos(), epsilon = 1e-15);
        assert_abs_diff_eq!(lateral_ratio_slope(t), 0.0, epsilon = 1e-15);
        assert_relative_eq!(
            lateral_ratio(t),
            MAX_TIP_LATERAL_RATIO,
            max_relative = 1e-15
        );
    }

    #[test]
    fn zero_length_is_rejected() {
        assert!(matches!(
            StripGeometry::new(0.0, 0.25),
            Err(Error::InvalidParameter(crate::InvalidParameter {
                name: "length_mm",
                ..
            }))
        ));
    }

    #[test]
    fn negative_length_is_rejected() {
        assert!(matches!(
            StripGeometry::new(-25.0, 0.25),
            Err(Error::InvalidParameter(crate::InvalidParameter {
                name: "length_mm",
                ..
            }))
        ));
    }

    #[test]
    fn nan_and_infinite_length_are_rejected() {
        for l in [f64::NAN, f64::INFINITY] {
            assert!(matches!(
                StripGeometry::new(l, 0.25),
                Err(Error::InvalidParameter(crate::InvalidParameter {
                    name: "length_mm",
                    ..
                }))
            ));
        }
    }

    #[test]
    fn thickness_not_below_length_is_rejected() {
        for t in [25.0, 30.0] {
            assert!(matches!(
                StripGeometry::new(25.0, t),
                Err(Error::InvalidParameter(crate::InvalidParameter {
                    name: "thickness_mm",
                    ..
                }))
            ));
        }
    }

    #[test]
    fn non_positive_or_nan_thickness_is_rejected() {
        for t in [0.0, -0.1, f64::NAN] {
            assert!(matches!(
                StripGeometry::new(25.0, t),
                Err(Error::InvalidParameter(crate::InvalidParameter {
                    name: "thickness_mm",
                    ..
                }))
            ));
        }
    }

    #[test]
    fn straight_strip_tip() {
        let tip = strip().tip_for_curvature(0.0);
        assert_abs_diff_eq!(tip.axial_mm, 25.0);
        assert_abs_diff_eq!(tip.lateral_mm, 0.0);
        assert_abs_diff_eq!(tip.angle_rad, 0.0);
    }

    #[test]
    fn quarter_circle_tip() {
        let g = strip();
        let r = 25.0 / std::f64::consts::FRAC_PI_2;
        let tip = g.tip_for_curvature(1.0 / r);
        assert_relative_eq!(tip.axial_mm, r, max_relative = 1e-14);
        assert_relative_eq!(tip.lateral_mm, r, max_relative = 1e-14);
        assert_relative_eq!(
            tip.angle_rad,
            std::f64::consts::FRAC_PI_2,
            max_relative = 1e-15
        );
        let down = g.tip_for_curvature(-1.0 / r);
        assert_relative_eq!(down.lateral_mm, -r, max_relative = 1e-14);
        assert_relative_eq!(down.axial_mm, r, max_relative = 1e-14);
    }

    #[test]
    fn series_and_trigonometric_forms_agree_at_threshold() {
        let g = strip();
        let s = 10.0;
        let below = g.point_at(SERIES_THRESHOLD * (1.0 - 1e-9) / s, s);
        let above = g.point_at(SERIES_THRESHOLD * (1.0 + 1e-9) / s, s);
        assert_relative_eq!(below.axial_mm, above.axial_mm, max_relative = 1e-14);
        assert_relative_eq!(below.lateral_mm, above.lateral_mm, max_relative = 1e-8);
    }

    #[test]
    fn small_curvature_is_parabolic() {
        let tip = strip().tip_for_curvature(1e-9);
        assert_relative_eq!(tip.lateral_mm, 0.5e-9 * 625.0, max_relative = 1e-15);
    }

    #[test]
    fn tip_curvature_round_trip() {
        let g = strip();
        for i in -100..=100 {
            let theta = MAX_BEND_ANGLE_RAD * f64::from(i) / 100.0 * 0.999;
            let kappa = theta / 25.0;
            let tip = g.tip_for_curvature(kappa);
            let back = g.curvature_for_tip(tip.lateral_mm).unwrap();
            assert_relative_eq!(back, kappa, max_relative = 1e-12, epsilon = 1e-300);
        }
        for kappa in [1e-12, 1e-8, 1e-6, 3.9e-5, 4.1e-5, 1e-3] {
            let back = g
                .curvature_for_tip(g.tip_for_curvature(kappa).lateral_mm)
                .unwrap();
            assert_relative_eq!(back, kappa, max_relative = 1e-12);
        }
    }

    #[test]
    fn curvature_tip_round_trip() {
        let g = StripGeometry::new(40.0, 1.0).unwrap();
        for i in -50..=50 {
            let delta = g.max_tip_lateral_mm() * f64::from(i) / 50.0 * 0.99;
            let kappa = g.curvature_for_tip(delta).unwrap();
            assert_abs_diff_eq!(
                g.tip_for_curvature(kappa).lateral_mm,
                delta,
                epsilon = 1e-12
            );
        }
    }

    #[test]
    fn maximum_tip_is_reached_at_max_angle() {
        let g = strip();
        let kappa = g.curvature_for_tip(g.max_tip_lateral_mm()).unwrap();
        // The maximum is flat, so θ is only determined to ~√ε there.
        assert_relative_eq!(kappa * 25.0, MAX_BEND_ANGLE_RAD, max_relative = 1e-7);
        let tip = g.tip_for_curvature(MAX_BEND_ANGLE_RAD / 25.0);
        assert!(g.curvature_for_tip(tip.lateral_mm).is_ok());
        assert!(g.curvature_for_tip(-tip.lateral_mm).unwrap() < 0.0);
    }

    #[test]
    fn unreachable_tip_is_rejected() {
        let g = strip();
        for d in [0.7247 * 25.0, -0.7247 * 25.0, 30.0] {
            assert!(matches!(
                g.curvature_for_tip(d),
                Err(Error::InvalidParameter(crate::InvalidParameter {
                    name: "tip_lateral_mm",
                    ..
                }))
            ));
        }
    }

    #[test]
    fn non_finite_tip_is_rejected() {
        for d in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(matches!(
                strip().curvature_for_tip(d),
                Err(Error::InvalidParameter(crate::InvalidParameter {
                    name: "tip_lateral_mm",
                    ..
                }))
            ));
        }
    }

    #[test]
    fn centreline_ends_at_clamp_and_tip() {
        let g = strip();
        let kappa = 0.05;
        let mut pts = [Point::default(); 11];
        g.centreline_into(kappa, &mut pts);
        assert_abs_diff_eq!(pts[0].axial_mm, 0.0);
        assert_abs_diff_eq!(pts[0].lateral_mm, 0.0);
        let tip = g.tip_for_curvature(kappa);
        assert_abs_diff_eq!(pts[10].axial_mm, tip.axial_mm);
        assert_abs_diff_eq!(pts[10].lateral_mm, tip.lateral_mm);
        // Every point lies on the circle of radius 1/κ centred at (0, 1/κ).
        let r = 1.0 / kappa;
        for (i, p) in pts.iter().enumerate() {
            let dist = p.axial_mm.hypot(p.lateral_mm - r);
            assert_relative_eq!(dist, r, max_relative = 1e-14);
            let q = g.point_at(kappa, 2.5 * i as f64);
            assert_relative_eq!(p.axial_mm, q.axial_mm, max_relative = 1e-14);
            assert_relative_eq!(p.lateral_mm, q.lateral_mm, max_relative = 1e-14);
        }
        // Equal chords between successive points: equally spaced in arc length.
        let chord =
            |a: Point, b: Point| (b.axial_mm - a.axial_mm).hypot(b.lateral_mm - a.lateral_mm);
        for w in pts.windows(3) {
            assert_relative_eq!(chord(w[0], w[1]), chord(w[1], w[2]), max_relative = 1e-12);
        }
    }

    #[test]
    fn centreline_short_buffers() {
        let g = strip();
        g.centreline_into(0.1, &mut []);
        let mut one = [Point {
            axial_mm: 7.0,
            lateral_mm: 7.0,
        }];
        g.centreline_into(0.1, &mut one);
        assert_abs_diff_eq!(one[0].axial_mm, 0.0);
        let mut two = [Point::default(); 2];
        g.centreline_into(0.0, &mut two);
        assert_abs_diff_eq!(two[1].axial_mm, 25.0);
    }

    #[test]
    fn lateral_at_axial_matches_point_on_strip() {
        let g = strip();
        for kappa in [-0.05, -1e-7, 0.0, 1e-7, 0.02, 0.05] {
            for s in [0.0, 3.0, 12.5, 20.0] {
                let p = g.point_at(kappa, s);
                let lat = g.lateral_at_axial(kappa, p.axial_mm).unwrap();
                assert_abs_diff_eq!(lat, p.lateral_mm, epsilon = 1e-12);
            }
        }
        // At the tip itself (h equal to the tip's axial reach).
        let tip = g.tip_for_curvature(0.03);
        assert_relative_eq!(
            g.lateral_at_axial(0.03, tip.axial_mm).unwrap(),
            tip.lateral_mm,
            max_relative = 1e-12
        );
    }

    #[test]
    fn lateral_at_axial_out_of_reach() {
        let g = strip();
        assert_eq!(g.lateral_at_axial(0.0, 25.0 + 1e-9), None);
        assert_eq!(g.lateral_at_axial(0.0, -1.0), None);
        let tip = g.tip_for_curvature(0.04);
        assert_eq!(g.lateral_at_axial(0.04, tip.axial_mm + 1e-6), None);
        assert_eq!(g.lateral_at_axial(0.04, f64::NAN), None);
        assert_eq!(g.lateral_at_axial(f64::NAN, 1.0), None);
        // |κh| > 1: beyond the circle's axial extent.
        assert_eq!(g.lateral_at_axial(0.1, 10.5), None);
    }

    #[test]
    fn lateral_at_axial_curled_strip_reports_first_crossing() {
        let g = strip();
        let kappa = 2.0 / 25.0; // θ = 2 rad > π/2: the tip has turned back.
        let tip = g.tip_for_curvature(kappa);
        let h = 0.5 * (tip.axial_mm + 1.0 / kappa); // crossed twice, beyond the tip's reach
        let s = (kappa * h).asin() / kappa;
        let lat = g.lateral_at_axial(kappa, h).unwrap();
        assert_relative_eq!(lat, g.point_at(kappa, s).lateral_mm, max_relative = 1e-12);
        assert!(lat < tip.lateral_mm);
        assert_eq!(g.lateral_at_axial(kappa, 1.0 / kappa + 1e-6), None);
    }
}
