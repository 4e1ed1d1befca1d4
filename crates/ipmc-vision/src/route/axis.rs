//! The strip's rest axis and principal axes.

use crate::detect::TipFit;
use crate::moments::Moments;

/// The rest axis (outward, from clamp to free end) from the fits, measured rather than
/// assumed square to the image.
///
/// A bent strip's tip axis turns by θ from the rest axis while its path turns by −2θ/3
/// (constant curvature), so the tip axis is perpendicular to the path exactly where the strip
/// is straight. In the frame of the path's principal axis `e` (≈ lateral) the path is fitted
/// as a parabola; the angle between tip axis and path normal, linear in the position along
/// `e`, gives the straight position by its root, and the tip axis there is the rest axis. This
/// holds for one-sided sweeps too. When the path is too short or too straight to place the
/// root (a microscope view sees 10⁻³ rad of turning), the fits' mean axis is the rest axis.
pub(super) fn rest_outward(fits: &[TipFit], probe: [f64; 2], width_px: f64) -> [f64; 2] {
    let (mut ax, mut ay) = (0.0, 0.0);
    for f in fits {
        ax += f.axis[0];
        ay += f.axis[1];
    }
    let n = ax.hypot(ay);
    let mean_axis = if n > 0.0 { [ax / n, ay / n] } else { probe };
    let pts: Vec<[f64; 2]> = fits.iter().map(|f| [f.x_px, f.y_px]).collect();
    let e = principal_axis(&pts);
    // v: the path's normal, pointing out along the strip.
    let mut v = [-e[1], e[0]];
    if v[0] * mean_axis[0] + v[1] * mean_axis[1] < 0.0 {
        v = [-v[0], -v[1]];
    }
    let e = [v[1], -v[0]];
    let u: Vec<f64> = pts.iter().map(|p| p[0] * e[0] + p[1] * e[1]).collect();
    let (lo, hi) = u
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
            (l.min(x), h.max(x))
        });
    if hi - lo < (2.0 * width_px).max(5.0) {
        return mean_axis;
    }
    let mid = 0.5 * (lo + hi);
    let half = 0.5 * (hi - lo);
    // Positions scaled to [−1, 1] keep the normal equations well conditioned.
    let z: Vec<f64> = u.iter().map(|x| (x - mid) / half).collect();
    let wv: Vec<f64> = pts.iter().map(|p| p[0] * v[0] + p[1] * v[1]).collect();
    let Some([_, c1, c2]) = crate::lsq::polynomial::<3>(&z, &wv) else {
        return mean_axis;
    };
    // Angles from the (e, v) frame: the tip axis's turn from v, the path tangent's from e.
    let alpha: Vec<f64> = fits
        .iter()
        .map(|f| {
            (-(f.axis[0] * e[0] + f.axis[1] * e[1])).atan2(f.axis[0] * v[0] + f.axis[1] * v[1])
        })
        .collect();
    let g: Vec<f64> = z
        .iter()
        .zip(&alpha)
        .map(|(&zi, &ai)| ai - ((c1 + 2.0 * c2 * zi) / half).atan())
        .collect();
    let (Some([g0, g1]), Some([a0, a1])) = (
        crate::lsq::polynomial::<2>(&z, &g),
        crate::lsq::polynomial::<2>(&z, &alpha),
    ) else {
        return mean_axis;
    };
    // The root must be resolved: g's change over the path well above its scatter.
    let resid = (g
        .iter()
        .zip(&z)
        .map(|(gi, zi)| (gi - g0 - g1 * zi).powi(2))
        .sum::<f64>()
        / g.len() as f64)
        .sqrt();
    let z0 = if g1.abs() > 3.0 * resid / (g.len() as f64).sqrt() && g1.abs() > 1e-9 {
        (-g0 / g1).clamp(-3.0, 3.0)
    } else {
        0.0
    };
    let phi = a0 + a1 * z0;
    let (sin, cos) = phi.sin_cos();
    [-sin * e[0] + cos * v[0], -sin * e[1] + cos * v[1]]
}
/// The major principal axis of a point set.
pub(super) fn principal_axis(pts: &[[f64; 2]]) -> [f64; 2] {
    let mut m = Moments::default();
    for p in pts {
        m.add(p[0], p[1]);
    }
    m.major_axis()
}
