//! Second moments of a point set and its major axis: the one principal-axis computation the
//! detector (edges, evidence cells) and route learning (swept pixels, tip positions) share.

/// Running sums of points (px) for their centroid and covariance.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Moments {
    n: f64,
    sx: f64,
    sy: f64,
    sxx: f64,
    sxy: f64,
    syy: f64,
}

impl Moments {
    /// Adds the point (x, y).
    #[inline]
    pub(crate) fn add(&mut self, x: f64, y: f64) {
        self.n += 1.0;
        self.sx += x;
        self.sy += y;
        self.sxx += x * x;
        self.sxy += x * y;
        self.syy += y * y;
    }

    /// Number of points added.
    pub(crate) fn count(&self) -> f64 {
        self.n
    }

    /// Unit major axis of the points' covariance (the sign is arbitrary); `[1, 0]` for none.
    pub(crate) fn major_axis(&self) -> [f64; 2] {
        let n = self.n.max(1.0);
        let (mx, my) = (self.sx / n, self.sy / n);
        let (cxx, cxy, cyy) = (
            self.sxx / n - mx * mx,
            self.sxy / n - mx * my,
            self.syy / n - my * my,
        );
        let angle = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
        [angle.cos(), angle.sin()]
    }

    /// The major axis signed to point along `direction`.
    pub(crate) fn major_axis_along(&self, direction: [f64; 2]) -> [f64; 2] {
        let a = self.major_axis();
        if a[0] * direction[0] + a[1] * direction[1] < 0.0 {
            [-a[0], -a[1]]
        } else {
            a
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn major_axis_of_a_tilted_line() {
        let mut m = Moments::default();
        for i in 0..20 {
            let t = f64::from(i);
            m.add(3.0 + 0.6 * t, -1.0 + 0.8 * t);
        }
        let a = m.major_axis_along([0.0, 1.0]);
        approx::assert_abs_diff_eq!(a[0], 0.6, epsilon = 1e-9);
        approx::assert_abs_diff_eq!(a[1], 0.8, epsilon = 1e-9);
        approx::assert_abs_diff_eq!(m.count(), 20.0);
    }
}
